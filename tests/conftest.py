"""Suite-wide settings: the order in which test files are handed out when the suite runs on
several cores (``scripts/test.sh``: ``pytest -n auto --dist loadfile``).

With ``--dist loadfile`` each test file runs whole on one worker (its module and session
fixtures, e.g. the docs build of tests/test_docs.py, are made once), and the files are handed
out in collection order. Handing out the longest files first (longest-processing-time order)
keeps the last worker from starting a long file when the others are nearly done; the rest
follow in their usual (alphabetical) order. The order only moves whole files: each test file's
tests keep their order, and a plain ``pytest`` (one process) runs the same tests.

pytest-xdist re-sorts loadfile's files by their number of tests, most first, unless told not to
(``--no-loadscope-reorder``, since pytest-xdist 3.8): that put the compile-heavy files, which have
few tests, last (on a cold inductor cache test_no_recompile.py alone takes 4-6 minutes), so
:func:`pytest_configure` turns the re-sorting off. At the end of a run of several files, the longest files are listed
with their summed test durations, to keep :data:`LONGEST_FIRST` up to date.
"""

from __future__ import annotations

from pathlib import Path

import pytest

# The longest files, longest first: their summed test durations in a fresh-clone CI run (cold
# inductor cache: each compiled graph compiles from scratch) on the 2-core machine while other jobs
# kept its load at 6-8 (about 3x the idle machine's times), as this file's summary prints them;
# below 51 s in the order they had. A file missing from this list just runs after these, in
# alphabetical order.
LONGEST_FIRST = (
    "test_one_graph.py",  # not yet timed in CI: 5 cold one-graph compiles (1.5-4 min each on a loaded machine)
    "test_torch_engine.py",  # 1146 s: 4 cold compiled graphs (lag-disturbed step and refresh, default step twice), a 1000-step eager sweep
    "test_no_recompile.py",  # 707 s: one cold compile of the lag variant with N dynamic (reused by every size and number)
    "test_counter_draws.py",  # 525 s: 15 cases of up to 1000 steps on two engines
    "test_train_smoke.py",  # 425 s
    "test_docs.py",  # 290 s: the strict docs build with its tutorials executed
    "test_analysis.py",  # 145 s
    "test_team_disturbances.py",  # 102 s: the suite's one compiled team step
    "test_counter_rng.py",  # 99 s: a compiled draw
    "test_sb3_adapter.py",  # 87 s
    "test_team_control.py",  # 73 s
    "test_vector_env.py",  # 70 s
    "test_suite_evaluate.py",  # 65 s
    "test_clients.py",  # 58 s
    "test_sweep.py",  # 56 s
    "test_cli_hardening.py",  # 51 s
    "test_bad_input.py",
    "test_hardening.py",
    "test_model_based.py",
    "test_hybrid_cable.py",
    "test_apg.py",
    "test_packaging.py",
    "test_team_torch.py",
    "test_team_baselines.py",
)


def pytest_configure(config):
    # Keep LONGEST_FIRST's order under --dist loadfile: pytest-xdist would re-sort the files by
    # their number of tests (the switch exists since 3.8, which pyproject's dev extra requires).
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(session, config, items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    # sorted() is stable: within a file, and among unlisted files, the collection order stays.
    items[:] = sorted(items, key=lambda item: rank.get(Path(str(item.fspath)).name, len(rank)))


_FILE_SECONDS: dict[str, float] = {}  # test file -> summed setup, call and teardown durations


def pytest_runtest_logreport(report):
    file = report.nodeid.split("::", 1)[0]
    _FILE_SECONDS[file] = _FILE_SECONDS.get(file, 0.0) + report.duration


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if len(_FILE_SECONDS) < 2 or hasattr(config, "workerinput"):  # one file, or an xdist worker
        return
    longest = sorted(_FILE_SECONDS.items(), key=lambda item: -item[1])[:15]
    terminalreporter.write_sep("=", "longest test files (summed test durations; conftest.LONGEST_FIRST)")
    for file, seconds in longest:
        terminalreporter.write_line(f"{seconds:8.1f} s  {file}")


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
