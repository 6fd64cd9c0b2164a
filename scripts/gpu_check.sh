#!/usr/bin/env bash
# One short GPU check for the torch engine (issue 9); run it whenever a CUDA machine is available:
#   bash scripts/gpu_check.sh            # uses $PYTHON (default: .venv/bin/python, else python3)
# 1. the CUDA equivalence tests against the numpy engine (float64 to 1e-12, float32 to 2e-3);
# 2. the engine benchmark on CUDA from N = 2^12 up to N = 2^22, float32 and float64, eager and compiled
#    (writes outputs/gpu/engines.{json,md}); about 5 minutes in all on one H100 (issue 21 asks for < 8).
# It needs a torch build with CUDA in that Python (the CPU pin in constraints.txt has none).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-$( [ -x .venv/bin/python ] && echo .venv/bin/python || echo python3 )}"
"$PYTHON" - <<'PY'
import sys, torch
if not torch.cuda.is_available():
    sys.exit(f"gpu_check: torch {torch.__version__} sees no CUDA device")
print("gpu_check:", torch.cuda.get_device_name(), "torch", torch.__version__)
PY
"$PYTHON" -m pytest -q tests/test_torch_engine.py -k cuda -p no:cacheprovider
"$PYTHON" benchmarks/engines.py --device cuda --engines eager compiled --threads 1 \
    --dtypes float32 float64 --sizes 4096 65536 1048576 4194304 --seconds 0.5 --repeats 2 \
    --out outputs/gpu/engines.json
