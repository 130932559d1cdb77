#!/usr/bin/env bash
# An independent reader for datamule's MCAP: a short run of the geographic
# test network is recorded, exported to MCAP, and read back with the `mcap`
# Python package (in a venv under target/), which checks every message
# against its channel's JSON Schema (`jsonschema` package), the per-topic
# counts against the exporter's, and the Foxglove map topics. Outside
# `cargo test` (it needs PyPI); .ci/run runs it.
#   scripts/check-mcap.sh [path/to/datamule]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/debug/datamule}
venv=target/py-mcap
if [ ! -x "$venv/bin/python" ]; then python3 -m venv "$venv"; fi
"$venv/bin/pip" install --quiet mcap jsonschema
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$bin" run tests/fixtures/small-geo.toml --duration 6s --quiet --run-dir "$work/run" >"$work/run.log" 2>&1 &
run=$!
# Wait (bounded) for the run to start: run.json with its epoch set.
for _ in $(seq 300); do
    grep -q '"epoch_ns": [1-9]' "$work/run/run.json" 2>/dev/null && break
    sleep 0.1
done
"$bin" probe record "$work/rec" --seconds 4 --run-dir "$work/run" >/dev/null
wait "$run"
"$bin" probe export "$work/rec" "$work/run.mcap" --json >"$work/export.json"
"$venv/bin/python" -c 'import json,sys; print(json.dumps(json.load(open(sys.argv[1]))["topics"]))' "$work/export.json" >"$work/counts.json"
"$venv/bin/python" scripts/check_mcap.py "$work/run.mcap" --expect-geo --counts "$work/counts.json"
