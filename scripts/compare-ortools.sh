#!/usr/bin/env bash
# Compare `datamule plan --solver search` with Google OR-Tools' routing
# solver on the instances of compare_ortools.py. Installs OR-Tools into a
# venv (target/ortools-venv) on first use; needs python3 and PyPI access.
#
# Usage: scripts/compare-ortools.sh [--ortools-seconds S] [--only NAME,...]
# Writes target/compare-ortools/results.json and prints a Markdown table.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="${ORTOOLS_VENV:-$root/target/ortools-venv}"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c 'import ortools' 2>/dev/null; then
    echo "installing OR-Tools into $venv" >&2
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet 'ortools>=9.10'
fi
cargo build --release --quiet --manifest-path "$root/Cargo.toml"
exec "$venv/bin/python" "$root/scripts/compare_ortools.py" "$root/target/release/datamule" "$@"
