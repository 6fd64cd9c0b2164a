"""``slungload sweep``: Optuna studies in SQLite and, shared between worker processes, in PostgreSQL.

The PostgreSQL tests need ``SLUNGLOAD_TEST_POSTGRES_URL`` (a throwaway server: ``scripts/test.sh``
starts one with ``scripts/postgres.sh``, and CI must); without it they skip.
"""

from __future__ import annotations

import inspect
import os
import signal
import subprocess
import sys
import time
import uuid
from collections import Counter
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")
pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

from optuna.trial import TrialState  # noqa: E402

from slungload_train.sweep import SEARCH_SPACE, apply_overrides, load_search_space, main  # noqa: E402
from slungload_train.train import RUN_KEYS, load_hyperparams  # noqa: E402

POSTGRES_URL = os.environ.get("SLUNGLOAD_TEST_POSTGRES_URL")
needs_postgres = pytest.mark.skipif(
    not POSTGRES_URL, reason="SLUNGLOAD_TEST_POSTGRES_URL is not set (scripts/test.sh starts a throwaway PostgreSQL)")

# tiny trials: 1024 env steps on 2 sub-envs, 2 one-episode evaluations; no pruning within 10 trials
TINY = ["--algo", "ppo", "--scenario", "hover-lag", "--timesteps", "1024", "--n-envs", "2", "--n-evals", "2",
        "--n-eval-episodes", "1", "--startup-trials", "10"]
WORKER_TIMEOUT = 150


def _start_worker(tmp_path: Path, label: str, *args: str) -> tuple[subprocess.Popen, Path]:
    log = tmp_path / f"{label}.log"
    with open(log, "w") as fh:
        proc = subprocess.Popen([sys.executable, "-m", "slungload_train.sweep", *TINY, *args], cwd=tmp_path,
                                stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    return proc, log


def _finish(proc: subprocess.Popen, log: Path) -> None:
    try:
        rc = proc.wait(timeout=WORKER_TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail(f"worker {proc.pid} still running after {WORKER_TIMEOUT} s:\n{log.read_text()[-3000:]}")
    assert rc == 0, f"worker {proc.pid} exited {rc}:\n{log.read_text()[-3000:]}"


def _kill(*procs: subprocess.Popen) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_shipped_search_spaces_name_real_hyperparameters():
    from slungload_baselines.evaluate import algo_class

    for algo in ("ppo", "sac", "td3"):
        space = load_search_space(algo, SEARCH_SPACE)
        accepted = set(inspect.signature(algo_class(algo)).parameters) | set(RUN_KEYS)
        assert {name.split(".")[0] for name in space} <= accepted, algo
    # a dotted override keeps the nested mapping's other keys, and copies instead of mutating
    base = {"policy_kwargs": {"net_arch": [64, 64], "activation_fn": "tanh"}, "gamma": 0.99}
    out = apply_overrides(base, {"policy_kwargs.net_arch": [8], "gamma": 0.9})
    assert out == {"policy_kwargs": {"net_arch": [8], "activation_fn": "tanh"}, "gamma": 0.9}
    assert base["policy_kwargs"]["net_arch"] == [64, 64]


def test_bad_search_space_is_refused_by_name(tmp_path, capsys):
    bad = tmp_path / "space.yml"
    bad.write_text("ppo:\n  learning_rate: {type: float, low: 0.0, high: 1.0e-3, log: true}\n")
    assert main([*TINY, "--search-space", str(bad), "--storage", f"sqlite:///{tmp_path / 's.db'}"]) == 2
    assert "ppo.learning_rate: log: true needs low > 0" in capsys.readouterr().err


def test_sqlite_sweep_then_export_best_to_a_yml_that_train_loads(tmp_path, capsys):
    storage = f"sqlite:///{tmp_path / 'sweeps.db'}"
    assert main([*TINY, "--trials", "2", "--storage", storage, "--study", "tiny"]) == 0
    study = optuna.load_study(study_name="tiny", storage=storage)
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 2
    for trial in study.trials:  # every EvalCallback evaluation reported to the pruner
        assert sorted(trial.intermediate_values) == [512, 1024]
        assert trial.user_attrs["pid"] == os.getpid() and trial.user_attrs["n_envs"] == 2
    assert study.user_attrs["algo"] == "ppo" and study.user_attrs["timesteps"] == 1024

    # a worker asking the same study for another budget is refused: its trials would not compare
    assert main([*TINY, "--trials", "1", "--timesteps", "2048", "--storage", storage, "--study", "tiny"]) == 2
    assert "timesteps: study 1024, this worker 2048" in capsys.readouterr().err

    out = tmp_path / "ppo-tuned.yml"
    assert main(["--export-best", "--storage", storage, "--study", "tiny", "--out", str(out)]) == 0
    hp = load_hyperparams("ppo", "hover-lag", False, out)  # train.py's loader
    best = study.best_trial
    expected = apply_overrides(load_hyperparams("ppo", "hover-lag", False), best.user_attrs["overrides"])
    expected["n_envs"] = 2  # the study's rollout, not the yml's 16
    assert hp == expected
    assert hp["learning_rate"] == best.params["learning_rate"] and hp["n_timesteps"] == 1_000_000
    assert hp["policy_kwargs"]["activation_fn"] == "tanh"  # kept beside the tuned net_arch
    assert f"trial {best.number}" in out.read_text().splitlines()[1]

    assert main(["--export-best", "--storage", storage, "--study", "nope", "--out", str(out)]) == 2
    assert "no study 'nope'" in capsys.readouterr().err


@needs_postgres
def test_two_postgres_workers_share_one_study(tmp_path):
    study_name = f"share-{uuid.uuid4().hex[:8]}"
    common = ["--trials", "2", "--storage", POSTGRES_URL, "--study", study_name]
    workers = [_start_worker(tmp_path, f"w{k}", *common, "--sampler-seed", str(k)) for k in range(2)]
    try:
        for proc, log in workers:
            _finish(proc, log)
    finally:
        _kill(*(proc for proc, _ in workers))
    trials = optuna.load_study(study_name=study_name, storage=POSTGRES_URL).trials
    assert sorted(t.number for t in trials) == [0, 1, 2, 3]  # none lost, none duplicated
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 4
    assert Counter(t.user_attrs["pid"] for t in trials) == {proc.pid: 2 for proc, _ in workers}
    assert len({t._trial_id for t in trials}) == 4
    assert all(sorted(t.intermediate_values) == [512, 1024] for t in trials)


@needs_postgres
def test_a_killed_workers_trial_is_marked_failed_and_the_study_goes_on(tmp_path):
    study_name = f"kill-{uuid.uuid4().hex[:8]}"
    grace = 2
    common = ["--storage", POSTGRES_URL, "--study", study_name, "--heartbeat-interval", "1",
              "--grace-period", str(grace)]
    doomed, doomed_log = _start_worker(tmp_path, "doomed", "--trials", "20", *common)
    survivor = None
    try:
        deadline, running = time.monotonic() + WORKER_TIMEOUT, None
        while running is None:  # the doomed worker's trial is RUNNING and its objective has begun
            assert doomed.poll() is None, doomed_log.read_text()[-3000:]
            assert time.monotonic() < deadline, "the worker never started a trial"
            time.sleep(0.1)
            try:
                study = optuna.load_study(study_name=study_name, storage=POSTGRES_URL)
            except KeyError:  # not created yet
                continue
            running = next((t for t in study.get_trials(states=(TrialState.RUNNING,))
                            if t.user_attrs.get("pid") == doomed.pid), None)
        time.sleep(0.3)  # past its first heartbeat, well before the trial can end
        os.kill(doomed.pid, signal.SIGKILL)
        doomed.wait()
        stale = running.number
        assert study.trials[stale].state == TrialState.RUNNING  # nobody knows yet
        time.sleep(grace + 0.5)

        survivor, survivor_log = _start_worker(tmp_path, "survivor", "--trials", "2", *common)
        _finish(survivor, survivor_log)
    finally:
        _kill(doomed, *([survivor] if survivor else []))
    trials = optuna.load_study(study_name=study_name, storage=POSTGRES_URL).trials
    assert trials[stale].state == TrialState.FAIL
    assert sorted(t.number for t in trials) == list(range(len(trials)))
    by_survivor = [t for t in trials if t.user_attrs.get("pid") == survivor.pid]
    assert [t.state for t in by_survivor] == [TrialState.COMPLETE] * 2
    assert all(t.number > stale for t in by_survivor)
    assert {t.state for t in trials if t.user_attrs.get("pid") == doomed.pid} <= {TrialState.COMPLETE,
                                                                                TrialState.FAIL}
    text = survivor_log.read_text()
    assert "marked 1 trial(s) of dead workers FAIL" in text
    assert f"trial {stale} of " in text and "sent no heartbeat" in text


@needs_postgres
def test_workers_starting_together_on_an_empty_database_all_open_the_storage(tmp_path):
    """Optuna's tables do not exist yet: workers race to create them, and the losers retry."""
    import sqlalchemy

    name = f"race_{uuid.uuid4().hex[:8]}"
    admin = sqlalchemy.create_engine(POSTGRES_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(sqlalchemy.text(f'CREATE DATABASE "{name}"'))
    url = sqlalchemy.engine.make_url(POSTGRES_URL).set(database=name).render_as_string(hide_password=False)
    start_at = time.time() + 3.0  # all import first, then open together
    code = ("import sys, time, optuna, sqlalchemy; from slungload_train.sweep import open_storage; "
            "time.sleep(max(0.0, float(sys.argv[2]) - time.time())); open_storage(sys.argv[1]); print('opened')")
    running: list[subprocess.Popen] = []
    try:
        running = [subprocess.Popen([sys.executable, "-c", code, url, str(start_at)], stdout=subprocess.PIPE,
                                    stderr=subprocess.STDOUT, text=True) for _ in range(3)]
        outputs = [proc.communicate(timeout=WORKER_TIMEOUT)[0] for proc in running]
        assert [proc.returncode for proc in running] == [0, 0, 0], outputs
        assert all("opened" in out for out in outputs)
    finally:
        _kill(*running)
        admin.dispose()
        with sqlalchemy.create_engine(POSTGRES_URL, isolation_level="AUTOCOMMIT").connect() as conn:
            conn.execute(sqlalchemy.text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))


def test_rmse_objective_minimises_the_validation_rmse_of_a_residual_policy(tmp_path, capsys):
    storage = f"sqlite:///{tmp_path / 'rmse.db'}"
    assert main([*TINY, "--residual", "--trials", "1", "--objective", "rmse", "--storage", storage,
                 "--study", "rmse"]) == 0
    study = optuna.load_study(study_name="rmse", storage=storage)
    assert study.direction.name == "MINIMIZE" and study.user_attrs["objective"] == "rmse"
    (trial,) = study.trials
    assert trial.state == TrialState.COMPLETE and trial.user_attrs["rmse_episodes"] == 30
    # the reference alone has an RMSE of 0.22 m on hover-lag; a 1k-step residual stays near it
    assert 0.05 < trial.value < 1.0
    assert all(v < 0 for v in trial.intermediate_values.values())  # negated returns for the pruner
    # a return worker cannot join a minimising study
    assert main([*TINY, "--residual", "--trials", "1", "--storage", storage, "--study", "rmse"]) == 2
    assert "objective" in capsys.readouterr().err
