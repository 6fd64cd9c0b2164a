#!/usr/bin/env bash
# Set up a fresh virtual environment with every extra and run the whole test suite.
# torch is pinned to the CPU build through constraints.txt, so no CUDA wheels are downloaded.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -c constraints.txt torch==2.13.0
"$VENV/bin/python" -m pip install -q -c constraints.txt -e ".[rl,dev]"
MPLBACKEND=Agg "$VENV/bin/python" -m pytest -q "$@"
