"""Issue 24, the README as tried: its snippets (README and the docs pages it links to, where
issue 25 moved most of them) run as written and say what they print."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCS = {name: (ROOT / "docs" / f"{name}.md").read_text() for name in ("getting-started", "model", "training")}
BLOCKS = re.findall(r"```python\n(.*?)```", README, re.S) + re.findall(r"```\{code-cell\} ipython3\n(.*?)```",
                                                                     DOCS["training"], re.S)


def block_with(*needles: str) -> str:
    found = [b for b in BLOCKS if all(n in b for n in needles)]
    assert found, f"no python block in README.md with {needles}"
    return found[0]


def test_the_first_snippet_prints_a_termination_name_while_running():
    code = block_with("termination_name(", "env.step(")
    code = code.replace("num_envs=1024", "num_envs=4")  # the vector env at the end: its size does not matter
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, "README.md", "exec"), {})
    last = printed.getvalue().strip().splitlines()[-1]
    assert last.split()[-1] == "running", last  # was "" (termination code 0 while the episode runs)


def test_the_sb3_snippet_on_the_torch_engine_runs(monkeypatch, tmp_path):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("torch")
    code = "from stable_baselines3 import PPO\nfrom slungload_baselines.sb3_vec_env import make_sb3_vec_env\n" \
        "ENV_ID = 'slungload_gym/SlungLoad-v1'\n" + block_with("make_sb3_vec_env(", 'backend="torch"')
    code = code.replace("venv.close()", "")
    import torch

    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    threads = torch.get_num_threads()
    try:
        exec(compile(code, "README.md", "exec"), namespace)
    finally:
        torch.set_num_threads(threads)  # the snippet's setting stays out of the other tests
    assert namespace["model"].num_timesteps >= 1024
    assert type(namespace["venv"].vector_env).__name__ == "NumpyView"  # the torch engine, numpy at the boundary


def test_the_hybrid_snippet_names_the_observation_entry_right():
    import gymnasium as gym

    import slungload_gym  # noqa: F401

    line = next(l for l in DOCS["model"].splitlines() if l.startswith("obs[-1]") and "|P − p|/L" in l)
    taut = gym.make("slungload_gym/SlungLoad-v1", cable_model="hybrid").observation_space.shape[0]
    lag = gym.make("slungload_gym/SlungLoad-v1", cable_model="hybrid", attitude_gain=2.5).observation_space.shape[0]
    assert (taut, lag) == (13, 16)
    assert f"{taut}th" in line and f"{lag}th with the attitude lag" in line


def test_the_commands_table_lists_every_command():
    from slungload_gym.cli import SUBCOMMANDS

    table = "\n".join(l for l in DOCS["getting-started"].splitlines() if l.startswith("| `slungload "))
    for name in SUBCOMMANDS:
        assert f"| `slungload {name}" in table, name
    assert "| `slungload train --algo apg" in table


def test_the_rl_zoo3_line_pins_torch_to_one_thread():
    line = next(l for l in DOCS["training"].splitlines() if "python -m rl_zoo3.train" in l)
    command = re.search(r"`(python -m rl_zoo3\.train[^`]*)`", line).group(1)
    assert "--num-threads 1" in command.split()[-2:] or "--num-threads 1" in command


def test_quick_start_says_how_long_command_2_takes_and_that_it_may_install_postgresql():
    quick = README.split("## Quick start", 1)[1].split("## Examples", 1)[0]  # the block and the note after it
    assert "bash scripts/test.sh" in quick
    assert "about 20 minutes" in quick and "apt-get installs" in quick and "postgresql" in quick


def test_test_sh_says_so_before_it_starts():
    script = (Path(__file__).resolve().parents[1] / "scripts" / "test.sh").read_text()
    notice = script.find('echo "scripts/test.sh: starting a throwaway PostgreSQL')
    assert notice >= 0, "scripts/test.sh must say, before starting PostgreSQL, that it may apt-get install it"
    assert notice < script.find("apt-get install postgresql", notice) < script.index("scripts/postgres.sh start")
    assert "about 20 minutes" in script[:script.index("python3 -m venv")]
