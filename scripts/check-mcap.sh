#!/usr/bin/env bash
# An independent reader for datamule's MCAP: a short run of the geographic
# test network is recorded by a recorder started before the run (as a
# user does: `datamule run ... &` then `probe record`), exported to MCAP,
# and read back with the `mcap` Python package (in a venv under target/),
# which checks every message against its channel's JSON Schema
# (`jsonschema` package) and every foxglove.* message against Foxglove's
# own published schema (npm @foxglove/schemas, under target/), the
# per-topic counts against the exporter's, every log time against the
# run's wall interval, and the Foxglove map topics. Outside `cargo test`
# (it needs PyPI and npm); .ci/run runs it.
#   scripts/check-mcap.sh [path/to/datamule]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/debug/datamule}
venv=target/py-mcap
if [ ! -x "$venv/bin/python" ]; then python3 -m venv "$venv"; fi
"$venv/bin/pip" install --quiet mcap zstandard lz4 jsonschema
# Node.js and npm: the machine's, or Debian's if it has none.
if ! command -v npm >/dev/null 2>&1; then
    sudo=""; [ "$(id -u)" -eq 0 ] || sudo=sudo
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq nodejs npm >/dev/null
fi
npm_dir=target/npm-foxglove
if [ ! -d "$npm_dir/node_modules/@foxglove/schemas" ]; then
    mkdir -p "$npm_dir"
    npm install --silent --no-audit --no-fund --prefix "$npm_dir" @foxglove/schemas@2.1.0 >/dev/null
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
node scripts/foxglove_schemas.js "$npm_dir/node_modules" >"$work/foxglove.json"
# The recorder first: it waits for the run to be set up and to start.
"$bin" probe record "$work/rec" --run-dir "$work/run" >"$work/record.log" 2>&1 &
recorder=$!
"$bin" run tests/fixtures/small-geo.toml --duration 6s --quiet --run-dir "$work/run" >"$work/run.log" 2>&1
end_ns=$(date +%s%N)
wait "$recorder" || { echo "check-mcap: the recorder failed:" >&2; cat "$work/record.log" >&2; exit 1; }
start_ns=$("$venv/bin/python" -c 'import json,sys; print(json.load(open(sys.argv[1]))["epoch_wall_ns"])' "$work/run/run.json")
"$bin" probe export "$work/rec" "$work/run.mcap" --json >"$work/export.json"
"$venv/bin/python" -c 'import json,sys; print(json.dumps(json.load(open(sys.argv[1]))["topics"]))' "$work/export.json" >"$work/counts.json"
"$venv/bin/python" scripts/check_mcap.py "$work/run.mcap" --expect-geo --counts "$work/counts.json" \
    --foxglove-schemas "$work/foxglove.json" --within "$start_ns" "$end_ns"
