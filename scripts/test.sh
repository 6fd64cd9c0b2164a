#!/usr/bin/env bash
# Set up a fresh virtual environment with every extra and run the whole test suite.
# torch is pinned to the CPU build through constraints.txt, so no CUDA wheels are downloaded.
# Also starts (and stops) a throwaway PostgreSQL server for the sweep tests: scripts/postgres.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
echo "scripts/test.sh: setting up $VENV (CPU torch, SB3, every extra) and running the whole test suite:" \
     "about 20 minutes on a 2-core machine with an empty torch.compile cache (installs, then the tests on two workers, mostly cold compiles)" >&2
python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -c constraints.txt torch==2.13.0
"$VENV/bin/python" -m pip install -q -c constraints.txt -e ".[rl,dev]"
# A throwaway PostgreSQL for the shared-study sweep tests (tests/test_sweep.py), unless one is given in
# SLUNGLOAD_TEST_POSTGRES_URL. Without one those tests skip; in CI (CI=true) it is mandatory.
if [ -z "${SLUNGLOAD_TEST_POSTGRES_URL:-}" ]; then
    PGDIR="$(mktemp -d /tmp/slungload-pg.XXXXXX)"  # short: a unix socket path has ~100 characters
    chmod 711 "$PGDIR"  # the server's user (postgres, when root) must reach $PGDIR/server
    trap 'bash scripts/postgres.sh stop "$PGDIR/server"; rm -rf "$PGDIR"' EXIT
    echo "scripts/test.sh: starting a throwaway PostgreSQL for the sweep tests; as root without initdb/pg_ctl" \
         "this first runs apt-get install postgresql (set SLUNGLOAD_TEST_POSTGRES_URL to use your own server)" >&2
    if PGURL="$(bash scripts/postgres.sh start "$PGDIR/server" 2>"$PGDIR/start.log")"; then
        export SLUNGLOAD_TEST_POSTGRES_URL="$PGURL"
        tail -n 1 "$PGDIR/start.log" >&2
    elif [ "${CI:-}" = true ]; then
        cat "$PGDIR/start.log" >&2
        echo "scripts/test.sh: CI needs PostgreSQL for tests/test_sweep.py and could not start it" >&2
        exit 1
    else
        echo "scripts/test.sh: no PostgreSQL ($(tail -n 1 "$PGDIR/start.log")): the shared-study sweep tests skip" >&2
    fi
fi
# Headless Chromium for the docs' browser test (tests/test_docs.py): Debian's package. In CI it is
# installed when missing (CI runs as root); elsewhere the browser tests skip with a message.
if ! command -v chromium >/dev/null 2>&1; then
    if [ "${CI:-}" = true ]; then
        (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
            || { echo "scripts/test.sh: CI needs chromium for tests/test_docs.py and could not install it" >&2; exit 1; }
    else
        echo "scripts/test.sh: no chromium (apt-get install chromium): the docs' browser tests skip" >&2
    fi
fi
# tests/test_docs.py builds the docs strictly (sphinx-build -W --keep-going, tutorials executed) into a
# temporary folder and saves the browser's screenshots under outputs/docs-screenshots/.
# The suite runs on every core (pytest-xdist, at most 4 workers): --dist loadfile runs each test file
# whole on one worker, so a file's module and session fixtures (the docs build) are made once;
# tests/conftest.py hands out the longest files first (on a cold inductor cache: the compile-heavy files;
# it turns off xdist's re-sorting by number of tests). Arguments are passed on (`-n 0`: one process).
MPLBACKEND=Agg "$VENV/bin/python" -m pytest -q -n auto --maxprocesses 4 --dist loadfile "$@"
