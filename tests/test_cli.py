"""The ``slungload`` front door: bad arguments end in argparse's one-line error and exit code 2,
missing optional dependencies in one line naming the extra, every ``--help`` shows the defaults;
train's budget, sub-env count and progress bar; demo's and bench's printed labels."""

from __future__ import annotations

import json
import subprocess
import sys
import types
import zipfile
from pathlib import Path

import pytest

from slungload_gym import ENV_IDS, cli

ROOT = Path(__file__).resolve().parents[1]
HOVER_ID = next(iter(ENV_IDS))  # slungload_gym/SlungLoad-v<N>, the default of demo and bench


def run(argv, capsys):
    """(exit code, stdout, stderr) of ``slungload ARGV`` in this process."""
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_argument_error(code, err, command, argument):
    assert code == 2
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"slungload {command}: error: argument {argument}"), err


# --- bad arguments -------------------------------------------------------------------------------------

BAD_ARGUMENTS = [
    (["evaluate", "--episodes", "0"], "--episodes"),
    (["evaluate", "--episodes", "-3"], "--episodes"),
    (["evaluate", "--policy", str(ROOT / "README.md")], "--policy"),
    (["evaluate", "--policy", "reference,nosuch.zip"], "--policy"),
    (["evaluate", "--suite", "hover,nope"], "--suite"),
    (["demo", "--env-id", "nosuch"], "--env-id"),
    (["demo", "--env-id", "CartPole-v1"], "--env-id"),
    (["demo", "--seed", "-1"], "--seed"),
    (["demo", "--attitude-gain", "0"], "--attitude-gain"),
    (["demo", "--attitude-gain", "nan"], "--attitude-gain"),
    (["train", "--hyperparams", "nosuch.yml"], "--hyperparams"),
    (["train", "--hyperparams", str(ROOT / "README.md")], "--hyperparams"),
    (["train", "--timesteps", "0"], "--timesteps"),
    (["train", "--timesteps", "-5"], "--timesteps"),
    (["train", "--n-envs", "0"], "--n-envs"),
    (["train", "--scenario", "nope"], "--scenario"),
    (["bench", "--repeats", "-1"], "--repeats"),
    (["bench", "--repeats", "0"], "--repeats"),
    (["bench", "--env-id", "nosuch"], "--env-id"),
    (["bench", "--target-seconds", "-1"], "--target-seconds"),
]


@pytest.mark.parametrize("argv, argument", BAD_ARGUMENTS, ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_bad_argument_is_a_one_line_argparse_error_with_exit_code_2(argv, argument, capsys, tmp_path):
    code, _, err = run([*argv, "--out", str(tmp_path)], capsys)
    assert_argument_error(code, err, argv[0], argument)
    assert not any(tmp_path.iterdir())  # refused before any work


def test_evaluate_reports_an_unreadable_model_zip_as_an_argument_error(capsys, tmp_path):
    fake = tmp_path / "fake.zip"
    with zipfile.ZipFile(fake, "w") as archive:
        archive.writestr("hello.txt", "not an SB3 model")
    code, _, err = run(["evaluate", "--policy", str(fake), "--out", str(tmp_path / "out")], capsys)
    assert_argument_error(code, err, "evaluate", "--policy")
    assert "not a Stable-Baselines3 model" in err


def test_unknown_command_is_an_error(capsys):
    code, _, err = run(["nosuch"], capsys)
    assert code == 2 and err.strip().splitlines()[-1].startswith("slungload: error: unknown command")


# --- --help ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("command, expected", [
    ("demo", ["(default: 0)", f"(default: {HOVER_ID})", "(default: outputs/demo)"]),
    ("analyze", ["(default: outputs/analysis)", "(default: False)"]),
    ("reproduce", ["(default: outputs/reproduce)"]),
    ("evaluate", ["(default: reference)", "(default: outputs/evaluate)", "(default: hover,"]),
    ("bench", [f"(default: {HOVER_ID})", "(default: False)", "(default: 0)"]),
    ("train", ["(default: ppo)", "(default: hover-lag)", "(default: runs)", "(default: 1)", "(default: True)"]),
])
def test_help_shows_every_default(command, expected, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "400")  # no wrapping inside a default (argparse breaks on hyphens)
    code, out, _ = run([command, "--help"], capsys)
    assert code == 0
    for text in expected:
        assert text in out, (command, text)


# --- missing optional dependencies ------------------------------------------------------------------------

def blocked_run(argv, blocked, cwd):
    """``slungload ARGV`` in a fresh interpreter where importing each of ``blocked`` raises
    ModuleNotFoundError (sys.modules[name] = None), as after an install without that extra."""
    code = (f"import sys; sys.modules.update(dict.fromkeys({list(blocked)!r})); "
            f"from slungload_gym.cli import main; raise SystemExit(main({list(argv)!r}))")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, timeout=300)


def fake_sb3_model(tmp_path: Path) -> Path:
    model = tmp_path / "model.zip"
    with zipfile.ZipFile(model, "w") as archive:
        archive.writestr("data", json.dumps({"clip_range": 0.2}))
    (tmp_path / "model.json").write_text(json.dumps({"algo": "ppo"}))
    return model


@pytest.mark.parametrize("case", ["train", "evaluate", "bench", "demo", "reproduce"])
def test_missing_optional_dependency_is_one_line_naming_the_extra(case, tmp_path):
    out = str(tmp_path / "out")
    argv, blocked, module, extra = {
        "train": (["train", "--scenario", "hover", "--timesteps", "8", "--out", out], ["torch"], "torch", "rl"),
        "evaluate": (["evaluate", "--policy", str(fake_sb3_model(tmp_path)), "--suite", "hover", "--out", out],
                     ["torch"], "torch", "rl"),
        "bench": (["bench", "--quick", "--out", out], ["torch"], "torch", "rl"),
        "demo": (["demo", "--out", out], ["matplotlib"], "matplotlib", "plot"),
        "reproduce": (["reproduce", "fig5", "--out", out], ["matplotlib"], "matplotlib", "plot"),
    }[case]
    result = blocked_run(argv, blocked, tmp_path)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"slungload {case}: needs {module} (optional). "
                               f"Install: pip install -c constraints.txt -e '.[{extra}]'")


def test_missing_optional_dependency_at_import_time(monkeypatch, capsys):
    def fail_import(name, *args, **kwargs):  # a subcommand module whose top-level import needs tensorboard
        raise ModuleNotFoundError("No module named 'tensorboard'", name="tensorboard")

    monkeypatch.setattr(cli.importlib, "import_module", fail_import)
    code, _, err = run(["train"], capsys)
    assert code == 2
    assert err.strip() == "slungload train: needs tensorboard (optional). Install: pip install -c constraints.txt -e '.[rl]'"


def test_a_missing_module_that_is_not_optional_still_raises(monkeypatch):
    def fail_import(name, *args, **kwargs):
        raise ModuleNotFoundError("No module named 'nosuch_internal'", name="nosuch_internal")

    monkeypatch.setattr(cli.importlib, "import_module", fail_import)
    with pytest.raises(ModuleNotFoundError):
        cli.main(["demo"])


# --- demo's printed text ------------------------------------------------------------------------------------

def test_demo_states_the_attitude_gain_and_the_early_termination_reason(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    code, out, _ = run(["demo", "--attitude-gain", "1.5", "--out", str(tmp_path)], capsys)
    assert code == 0
    gain_line = next(line for line in out.splitlines() if line.startswith("attitude_gain"))
    assert "1.5" in gain_line
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["attitude_gain"] == 1.5
    assert metrics["ended_by"] == "cable_angle"  # k̄ = 1.5 is below the stable window: the swing grows
    assert f"terminated early at t = {metrics['simulated_s']:.4g} s: cable_angle" in out


def test_demo_says_when_the_attitude_loop_is_off(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    code, out, _ = run(["demo", "--out", str(tmp_path)], capsys)
    assert code == 0
    assert any(line.startswith("attitude_gain") and "off" in line for line in out.splitlines())
    assert "terminated early" not in out


# --- bench's row label -----------------------------------------------------------------------------------------

def test_bench_labels_the_measured_env_by_its_id():
    from slungload_benchmarks import bench

    entry = {"best": 1000.0, "median": 900.0}
    results = {
        "machine": {"cpu": "cpu", "logical_cores": 2, "python": "3", "numpy": "2", "gymnasium": "1"},
        "settings": {"quick": True, "repeats": 1, "target_s": 0.01, "vector_ns": [1], "seed": 0,
                     "env_id": "CartPole-v1", "torch_threads": None},
        "wall_s": 1.0,
        "single": {"ours": entry, "Pendulum-v1": entry},
        "vector": {"kind": "native", "ours": {"1": entry}, "sync_pendulum": {"1": entry}, "sync_ours": {"1": entry}},
        "ratios": {},
    }
    table = bench.markdown(results)
    assert "| CartPole-v1 | 1.0 k |" in table
    assert HOVER_ID not in table and bench.OUR_ID not in table


# --- train: budget, sub-envs, empty curve, progress bar -------------------------------------------------------

TINY_SAC = """
default:
  n_timesteps: 24
  learning_starts: 1000
  buffer_size: 1000
  batch_size: 8
  train_freq: 1
  gradient_steps: 1
  eval_freq: 100000
  n_eval_episodes: 1
  checkpoint_freq: 100000
  policy_kwargs: {net_arch: [8]}
default-residual:
  residual_bound: 3.0
  augment_observation: true
"""

TINY_PPO = """
default:
  n_envs: 2
  n_timesteps: 100
  n_steps: 16
  batch_size: 16
  n_epochs: 1
  eval_freq: 100000
  n_eval_episodes: 1
  checkpoint_freq: 100000
  policy_kwargs: {net_arch: [8]}
default-residual:
  residual_bound: 3.0
  augment_observation: true
"""


def tiny_train(tmp_path, yml_text, *extra, algo="sac", residual=True):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("yaml")
    yml = tmp_path / f"{algo}.yml"
    yml.write_text(yml_text)
    argv = ["train", "--algo", algo, "--scenario", "hover", "--hyperparams", str(yml), "--no-tensorboard",
            "--out", str(tmp_path / "runs"), *(["--residual"] if residual else []), *extra]
    return argv


def sidecar(tmp_path, algo="sac", residual=True):
    return json.loads((tmp_path / "runs" / f"{algo}{'-residual' if residual else ''}_hover_s0" / "model.json").read_text())


def test_train_without_timesteps_uses_the_yml_budget_and_warns_when_no_episode_finished(tmp_path, capsys):
    code, _, err = run(tiny_train(tmp_path, TINY_SAC, "--no-progress-bar"), capsys)
    assert code == 0, err
    meta = sidecar(tmp_path)
    assert meta["timesteps"] == 24  # the yml's n_timesteps
    # 24 steps of a 500-step episode: the learning curve has nothing to show, and says so
    warnings = [line for line in err.splitlines() if line.startswith("warning: no training episode finished")]
    assert len(warnings) == 1 and "learning_curve.png is empty" in warnings[0]


@pytest.mark.parametrize("vec_env", ["dummy", "native"])
def test_train_sac_honours_n_envs(tmp_path, capsys, vec_env):
    code, _, err = run(tiny_train(tmp_path, TINY_SAC, "--n-envs", "4", "--vec-env", vec_env, "--timesteps", "12",
                                  "--no-progress-bar"), capsys)
    assert code == 0, err
    meta = sidecar(tmp_path)
    assert meta["n_envs"] == 4 and meta["vec_env"] == vec_env and meta["timesteps"] == 12


def test_train_progress_bar_total_and_updates_match_the_steps_trained(tmp_path, capsys, monkeypatch):
    tqdm_rich = pytest.importorskip("tqdm.rich")
    bars = []

    class RecordingBar:
        def __init__(self, total=None, **kwargs):
            self.total, self.n, self.updates = total, 0, []
            bars.append(self)

        def update(self, n=1):
            self.n += n
            self.updates.append(n)

        def refresh(self):
            pass

        def close(self):
            pass

    monkeypatch.setattr(tqdm_rich, "tqdm", RecordingBar)
    # PPO collects whole rollouts of n_steps * n_envs = 16 * 2 = 32 steps: 100 requested -> 128 trained
    code, out, err = run(tiny_train(tmp_path, TINY_PPO, "--vec-env", "dummy", "--progress-bar", algo="ppo",
                                    residual=False), capsys)
    assert code == 0, err
    meta = sidecar(tmp_path, algo="ppo", residual=False)
    assert meta["timesteps"] == 128
    [bar] = bars
    assert bar.total == 128 and bar.n == 128 and sum(bar.updates) == 128
    assert "training 128 steps for --timesteps 100" in out


def test_planned_timesteps_rounds_up_to_whole_rollouts():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.type_aliases import TrainFrequencyUnit

    from slungload_train.train import planned_timesteps

    class OffPolicy:  # duck-typed: not an OnPolicyAlgorithm, train_freq of 3 steps
        n_envs = 4
        train_freq = types.SimpleNamespace(unit=TrainFrequencyUnit.STEP, frequency=3)

    assert planned_timesteps(OffPolicy(), 25) == 36  # ceil(25 / 12) * 12
    assert planned_timesteps(OffPolicy(), 24) == 24
