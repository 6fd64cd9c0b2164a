"""Suite-wide settings: the order in which test files are handed out when the suite runs on
several cores (``scripts/test.sh``: ``pytest -n auto --dist loadfile``).

With ``--dist loadfile`` each test file runs whole on one worker (its module and session
fixtures, e.g. the docs build of tests/test_docs.py, are made once), and the files are handed
out in collection order. Handing out the longest files first (longest-processing-time order)
keeps the last worker from starting a long file when the others are nearly done; the rest
follow in their usual (alphabetical) order. The order only moves whole files: each test file's
tests keep their order, and a plain ``pytest`` (one process) runs the same tests.
"""

from __future__ import annotations

from pathlib import Path

import pytest

# The longest files, longest first (measured: pytest --durations on a 2-core machine; a file
# missing from this list just runs after these, in alphabetical order).
LONGEST_FIRST = (
    "test_team_torch.py",  # a cold torch.compile of the team step (estimated, not yet measured in CI)
    "test_train_smoke.py",
    "test_torch_engine.py",
    "test_docs.py",
    "test_sweep.py",
    "test_bad_input.py",
    "test_hardening.py",
    "test_counter_draws.py",  # 220 s alone on the loaded 2-core machine (15 cases of 1000 steps on two engines)
    "test_sb3_adapter.py",
    "test_suite_evaluate.py",
    "test_model_based.py",
    "test_analysis.py",
    "test_clients.py",
    "test_hybrid_cable.py",
    "test_cli_hardening.py",
    "test_apg.py",
    "test_packaging.py",
    "test_team_control.py",
    "test_counter_rng.py",
    "test_team_baselines.py",
)


def pytest_collection_modifyitems(session, config, items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    # sorted() is stable: within a file, and among unlisted files, the collection order stays.
    items[:] = sorted(items, key=lambda item: rank.get(Path(str(item.fspath)).name, len(rank)))


@pytest.fixture
def one_torch_thread():
    """torch on one thread for the test (the project's rule: small tensors run fastest so, and a
    shared machine does not thrash), restored afterwards. Modules opt in with
    ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
