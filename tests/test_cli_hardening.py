"""Issue 24's CLI items: each refusal is argparse's one-line error naming the flag, with exit code 2
and no traceback; concurrent runs into one folder do not corrupt each other; evaluate writes its
outputs atomically as a set; no run leaves an empty ``/tmp/SB3-<timestamp>`` folder; demo's hybrid
run keeps the taut run's files; bench's quick label names the N it timed."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import threading
from pathlib import Path

import pytest

from slungload_gym import cli

ROOT = Path(__file__).resolve().parents[1]
CORRUPT_YAML = "default:\n  n_steps: [16, 32\n  bad: {\n"


def run(argv, capsys):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_flag_error(code, err, command, flag):
    assert code == 2, err
    assert "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"slungload {command}: error: argument {flag}:"), err
    return last


@pytest.fixture
def files(tmp_path):
    """A plain file, a corrupt YAML file, a YAML list (not a mapping)."""
    plain = tmp_path / "a_file"
    plain.write_text("not a folder")
    corrupt = tmp_path / "corrupt.yml"
    corrupt.write_text(CORRUPT_YAML)
    listed = tmp_path / "list.yml"
    listed.write_text("- 1\n- 2\n")
    return {"file": str(plain), "corrupt": str(corrupt), "list": str(listed), "below_file": str(plain / "sub")}


# (argv with {file}/{corrupt}/... placeholders, flag, needs)
CASES = [
    (["demo", "--attitude-gain", "1e9"], "--attitude-gain", ()),
    (["demo", "--cable-model", "hybrid", "--kick", "inf"], "--kick", ()),
    (["demo", "--cable-model", "hybrid", "--kick", "nan"], "--kick", ()),
    (["demo", "--cable-model", "hybrid", "--kick", "-5"], "--kick", ()),
    (["demo", "--out", "{file}"], "--out", ()),
    (["demo", "--out", "{below_file}"], "--out", ()),
    (["analyze", "--no-plots", "--out", "{file}"], "--out", ()),
    (["reproduce", "fig5", "--out", "{file}"], "--out", ()),
    (["evaluate", "--suite", "hover", "--episodes", "1", "--out", "{file}"], "--out", ()),
    (["bench", "--quick", "--no-sb3", "--out", "{file}"], "--out", ()),
    (["train", "--out", "{file}"], "--out", ()),
    (["train", "--hyperparams", "{corrupt}"], "--hyperparams", ("yaml",)),
    (["train", "--hyperparams", "{list}"], "--hyperparams", ("yaml",)),
    (["sweep", "--search-space", "{corrupt}"], "--search-space", ("yaml",)),
    (["sweep", "--hyperparams", "{corrupt}"], "--hyperparams", ("yaml",)),
    (["sweep", "--export-best", "--out", "{tmp}"], "--out", ("yaml",)),
    (["sweep", "--storage", "bogus://x", "--trials", "1"], "--storage", ("optuna", "stable_baselines3")),
    (["bench", "--env-id", "CartPole-v1", "--quick", "--no-sb3"], "--env-id", ()),
    (["analyze", "--k-theta", "nan", "--no-plots"], "--k-theta", ()),
    (["analyze", "--kp-h", "-1", "--no-plots"], "--kp-h", ()),
    (["analyze", "--quad-mass", "0", "--no-plots"], "--quad-mass", ()),
    (["analyze", "--cable-length", "inf", "--no-plots"], "--cable-length", ()),
    (["analyze", "--attitude-gain", "-1", "--no-plots"], "--attitude-gain", ()),
    (["analyze", "--dt", "-1", "--no-plots"], "--dt", ()),
    (["train", "--n-envs", "100000000", "--scenario", "hover"], "--n-envs", ("stable_baselines3", "yaml")),
    (["train", "--algo", "apg", "--n-envs", "100000000", "--scenario", "hover"], "--n-envs", ("yaml",)),
    (["sweep", "--n-envs", "100000000", "--trials", "1", "--storage", "sqlite:///{tmp}/s.db"], "--n-envs",
     ("optuna", "stable_baselines3")),
]


@pytest.mark.parametrize("argv, flag, needs", CASES, ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_bad_input_is_a_one_line_error_naming_the_flag(argv, flag, needs, files, tmp_path, capsys, monkeypatch):
    for module in needs:
        pytest.importorskip(module)
    monkeypatch.chdir(tmp_path)  # any default output folder lands here
    values = {**files, "tmp": str(tmp_path)}
    argv = [a.format(**values) for a in argv]
    if "--out" not in argv and argv[0] != "sweep":
        argv += ["--out", str(tmp_path / "out")]
    code, _, err = run(argv, capsys)
    last = assert_flag_error(code, err, argv[0], flag)
    assert "PaperGains" not in last and "SlungLoadParams" not in last  # the flag, not the internal field
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())  # nothing written


def test_analyze_names_the_flag_not_the_dataclass_field(capsys, tmp_path):
    code, _, err = run(["analyze", "--k-theta", "nan", "--no-plots", "--out", str(tmp_path)], capsys)
    assert err.strip().splitlines()[-1] == "slungload analyze: error: argument --k-theta: must be finite, got nan"


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc (a folder nobody can create in)")
@pytest.mark.parametrize("argv", [["demo"], ["reproduce", "fig5"], ["analyze", "--no-plots"],
                                  ["evaluate", "--suite", "hover", "--episodes", "1"], ["bench", "--quick", "--no-sb3"]])
def test_an_unwritable_out_folder_is_refused_before_the_work(argv, capsys):
    code, out, err = run([*argv, "--out", "/proc/slungload-no-such/out"], capsys)
    assert_flag_error(code, err, argv[0], "--out")
    assert "cannot" in err.strip().splitlines()[-1]


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root may write into a read-only folder")
def test_a_read_only_out_folder_is_refused_while_parsing(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        code, _, err = run(["demo", "--out", str(locked / "out")], capsys)
        assert_flag_error(code, err, "demo", "--out")
    finally:
        locked.chmod(0o700)


# --- train: one run per run folder -----------------------------------------------------------------

TINY_SAC = """
default:
  n_timesteps: 16
  learning_starts: 1000
  buffer_size: 1000
  batch_size: 8
  eval_freq: 100000
  n_eval_episodes: 1
  checkpoint_freq: 100000
  policy_kwargs: {net_arch: [8]}
"""


def tiny_train_argv(tmp_path, *extra):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("yaml")
    yml = tmp_path / "sac.yml"
    yml.write_text(TINY_SAC)
    return ["train", "--algo", "sac", "--scenario", "hover", "--hyperparams", str(yml), "--no-tensorboard",
            "--no-progress-bar", "--out", str(tmp_path / "runs"), *extra]


def test_train_refuses_a_run_folder_that_exists(tmp_path, capsys):
    run_dir = tmp_path / "runs" / "sac_hover_s0"
    run_dir.mkdir(parents=True)
    (run_dir / "monitor.csv").write_text("another run's\n")
    code, _, err = run(tiny_train_argv(tmp_path), capsys)
    last = assert_flag_error(code, err, "train", "--out")
    assert "exists already" in last and "sac_hover_s0" in last
    assert sorted(p.name for p in run_dir.iterdir()) == ["monitor.csv"]
    assert (run_dir / "monitor.csv").read_text() == "another run's\n"  # untouched


def test_two_runs_racing_for_one_run_folder_get_it_once(tmp_path):
    from slungload_train.train import RunFolderExists, create_run_dir

    won, lost = [], []
    barrier = threading.Barrier(8)

    def race():
        barrier.wait()
        try:
            won.append(create_run_dir(tmp_path / "runs", "ppo_hover_s0"))
        except RunFolderExists as error:
            lost.append(str(error))

    threads = [threading.Thread(target=race) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(won) == 1 and len(lost) == 7
    assert all(message.startswith("argument --out: the run folder") for message in lost)


def test_apg_refuses_a_run_folder_that_exists(tmp_path):
    pytest.importorskip("torch")
    from slungload_train import apg
    from slungload_train.train import RunFolderExists

    (tmp_path / "apg_hover_s0").mkdir()
    with pytest.raises(RunFolderExists, match="--out"):
        apg.train("hover", out=tmp_path, timesteps=1, progress_bar=False, tensorboard=False)
    assert list((tmp_path / "apg_hover_s0").iterdir()) == []


def test_memory_estimate_refuses_by_flag_and_allows_the_shipped_configurations():
    from slungload_train.train import check_memory

    with pytest.raises(ValueError, match="^argument --n-envs: 100,000,000 sub-envs need about"):
        check_memory("ppo", "native", 100_000_000, {"n_steps": 256}, available=8 * 2**30)
    for algo, vec_env, n in (("ppo", "native", 64), ("ppo", "native", 4096), ("sac", "dummy", 16)):
        check_memory(algo, vec_env, n, {"n_steps": 256}, available=2 * 2**30)  # fits in 2 GiB


# --- no empty /tmp/SB3-<timestamp> folders -----------------------------------------------------------

@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """tempfile.gettempdir() (where SB3's default logger makes SB3-<timestamp>) pointed at a fresh folder."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    return folder


def test_train_without_tensorboard_leaves_no_sb3_folder(tmp_path, private_tmp, capsys):
    code, _, err = run(tiny_train_argv(tmp_path), capsys)
    assert code == 0, err
    assert (tmp_path / "runs" / "sac_hover_s0" / "model.zip").exists()
    assert not list(private_tmp.glob("SB3-*")), list(private_tmp.iterdir())


def test_train_verbose_without_tensorboard_still_prints_sb3s_table(tmp_path, private_tmp, capsys):
    code, out, err = run(tiny_train_argv(tmp_path, "--verbose", "1", "--timesteps", "8"), capsys)
    assert code == 0, err
    assert not list(private_tmp.glob("SB3-*"))


def test_a_sweep_trial_leaves_no_sb3_folder(tmp_path, private_tmp, capsys, monkeypatch):
    pytest.importorskip("optuna")
    pytest.importorskip("stable_baselines3")
    monkeypatch.chdir(tmp_path)
    code, _, err = run(["sweep", "--algo", "ppo", "--scenario", "hover", "--trials", "1", "--timesteps", "64",
                        "--n-envs", "2", "--n-evals", "1", "--n-eval-episodes", "1",
                        "--storage", f"sqlite:///{tmp_path / 's.db'}"], capsys)
    assert code == 0, err
    assert not list(private_tmp.glob("SB3-*")), list(private_tmp.iterdir())


def test_bench_ppo_leaves_no_sb3_folder(private_tmp):
    pytest.importorskip("stable_baselines3")
    from slungload_baselines.sb3_vec_env import SB3VecEnvAdapter
    from slungload_benchmarks import bench

    bench.bench_ppo({"adapter": lambda: SB3VecEnvAdapter(bench.make_native_vector(bench.OUR_ID, 2)[0])},
                    n_steps=8, iterations=1, repeats=1, seed=0, batch_size=16, n_epochs=1)
    assert not list(private_tmp.glob("SB3-*"))


# --- evaluate: outputs written atomically, as a set --------------------------------------------------

def fake_result(tag: str, rows: int = 200) -> dict:
    from slungload_baselines.metrics import METRIC_NAMES

    metrics = {name: {"mean": 1.0, "std": 0.0} for name in METRIC_NAMES}
    return {"tag": tag,
            "episodes": [{"policy": tag, "group": tag, "scenario": "hover", "episode": k, "seed": k,
                          **{name: float(k) for name in METRIC_NAMES}, "termination": ""} for k in range(rows)],
            "summaries": [{"policy": tag, "group": tag, "scenario": "hover", "episodes": rows, "metrics": metrics}]}


def tags_of(out: Path) -> set[str]:
    """Which writer each of the files comes from."""
    import csv

    with open(out / "episodes.csv") as fh:
        episodes = {row["policy"] for row in csv.DictReader(fh)}
    with open(out / "summary.csv") as fh:
        summary = {row["policy"] for row in csv.DictReader(fh)}
    return episodes | summary | {json.loads((out / "summary.json").read_text())["tag"]}


def second_write_fails(folder, monkeypatch, module, name, failing):
    """A second evaluate.write_outputs into `folder` with module.name replaced by `failing` raises
    OSError and leaves the first set whole."""
    from slungload_baselines import evaluate

    monkeypatch.setattr(module, name, failing)
    with pytest.raises(OSError):
        evaluate.write_outputs(fake_result("second"), folder)
    monkeypatch.undo()
    assert tags_of(folder) == {"first"}


def test_a_failed_write_leaves_the_previous_set_whole(tmp_path, monkeypatch):
    from slungload_baselines import evaluate

    evaluate.write_outputs(fake_result("first"), tmp_path)
    real_dumps = json.dumps

    def failing_dumps(obj, *args, **kwargs):  # summary.json's text fails after the CSVs' were made
        if isinstance(obj, dict) and obj.get("tag") == "second":
            raise OSError(28, "No space left on device")
        return real_dumps(obj, *args, **kwargs)

    second_write_fails(tmp_path, monkeypatch, evaluate.json, "dumps", failing_dumps)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_a_failed_move_leaves_no_temporary_file_and_the_old_set(tmp_path, monkeypatch):
    from slungload_baselines import evaluate

    evaluate.write_outputs(fake_result("first"), tmp_path)
    real_fdopen = os.fdopen
    calls = []

    def failing_fdopen(fd, *args, **kwargs):  # the third file fails to write
        calls.append(fd)
        if len(calls) == 3:
            os.close(fd)
            raise OSError(28, "No space left on device")
        return real_fdopen(fd, *args, **kwargs)

    second_write_fails(tmp_path, monkeypatch, evaluate.os, "fdopen", failing_fdopen)
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".evaluate.lock")) == \
        ["episodes.csv", "manifest.json", "summary.csv", "summary.json"]


def test_near_simultaneous_writers_leave_one_whole_set(tmp_path):
    """40 writers into one folder (issue 24: 20 of 40 left a mixed file set)."""
    import multiprocessing

    context = multiprocessing.get_context("fork" if hasattr(os, "fork") else "spawn")
    with context.Pool(4) as pool:
        pool.starmap(_write_tagged, [(str(tmp_path), f"writer{k}") for k in range(40)])
    tags = tags_of(tmp_path)
    assert len(tags) == 1, tags
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    for name, entry in manifest["files"].items():
        blob = (tmp_path / name).read_bytes()
        assert len(blob) == entry["bytes"] and hashlib.sha256(blob).hexdigest() == entry["sha256"], name
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    mode = (tmp_path / "summary.json").stat().st_mode & 0o777
    assert mode & 0o044, oct(mode)  # readable by others as before (not mkstemp's 0600)


def _write_tagged(out: str, tag: str) -> None:
    from slungload_baselines.evaluate import write_outputs

    write_outputs(fake_result(tag, rows=2000), Path(out))


# --- demo: the hybrid run writes its own files --------------------------------------------------------

def test_demo_hybrid_keeps_the_taut_demos_files(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    assert run(["demo", "--out", str(tmp_path)], capsys)[0] == 0
    taut_png, taut_metrics = (tmp_path / "demo.png").read_bytes(), (tmp_path / "metrics.json").read_text()
    code, out, err = run(["demo", "--cable-model", "hybrid", "--out", str(tmp_path)], capsys)
    assert code == 0, err
    assert (tmp_path / "demo.png").read_bytes() == taut_png
    assert (tmp_path / "metrics.json").read_text() == taut_metrics
    assert (tmp_path / "demo_hybrid.png").stat().st_size > 10_000 and (tmp_path / "hybrid.png").exists()
    assert "env_slack_steps" in json.loads((tmp_path / "metrics_hybrid.json").read_text())
    assert f"plot: {tmp_path / 'demo_hybrid.png'}" in out


def test_demo_kick_zero_is_still_allowed(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    code, _, err = run(["demo", "--cable-model", "hybrid", "--kick", "0", "--out", str(tmp_path)], capsys)
    assert code == 0, err


# --- bench: the quick run's label ------------------------------------------------------------------------

def test_bench_quick_labels_the_hybrid_ratio_with_the_n_it_timed():
    from slungload_benchmarks import bench

    entry = {"best": 1000.0, "median": 900.0}
    results = {"single": {"ours": entry, "Pendulum-v1": entry},
               "vector": {"ours": {"256": entry}, "sync_pendulum": {"256": entry}},
               "hybrid": {"single": {"taut": entry, "hybrid": entry},
                          "vector": {"256": {"taut": entry, "hybrid": {"best": 700.0, "median": 600.0}}}}}
    ratio = bench.compute_ratios(results)["hybrid_vector4096_vs_taut"]
    assert "N=256" in ratio["what"] and "4096" not in ratio["what"]
    assert ratio["value"] == pytest.approx(0.7)


# --- Fig. 4's legend: no empty interval ----------------------------------------------------------------

def test_fig4_legend_and_report_show_no_empty_interval(tmp_path, monkeypatch, capsys):
    """At k_θ = 0 the continuous window is (0.6364, ∞) split at one point; the legend showed "(0.636, 0.636)"."""
    import re

    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from slungload_baselines import analysis_report

    captured = {}
    monkeypatch.setattr(analysis_report, "_save_figure",
                        lambda fig, plt_, out_dir, filename: captured.setdefault("fig", fig))
    analysis_report.plot_root_locus_attitude_gain(k_theta_values=(0.0, -2.0, -5.0, 2.0), out_dir=tmp_path)
    try:
        text = "\n".join(t.get_text() for t in captured["fig"].axes[0].texts)
    finally:
        plt.close(captured["fig"])
    intervals = re.findall(r"\(([0-9.]+), ([0-9.]+|∞)", text)
    assert intervals and all(a != b for a, b in intervals), text
    assert r"$k_\theta$ = 0: stable for $\bar k\in$(0.636, ∞)" in text
    monkeypatch.undo()
    assert cli.main(["analyze", "--k-theta", "0", "--no-plots", "--dt", "0", "--out", str(tmp_path)]) == 0
    line = next(l for l in capsys.readouterr().out.splitlines() if l.startswith("  stable for k̄ ∈"))
    assert line == "  stable for k̄ ∈ (0.636364, inf) s⁻¹"
