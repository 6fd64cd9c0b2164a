"""The wheel installs only import names this project owns, with its data files."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[zipfile.ZipFile, str]:
    """The wheel ``pip wheel .`` builds (as ``pip install .`` does), and what the build printed."""
    out = tmp_path_factory.mktemp("wheel")
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out),
                           str(ROOT)], check=True, capture_output=True, text=True, timeout=300)
    (path,) = out.glob("slungload_gym-*.whl")
    return zipfile.ZipFile(path), done.stdout + done.stderr


@pytest.fixture(scope="module")
def wheel(built) -> zipfile.ZipFile:
    return built[0]


def test_the_build_prints_no_setuptools_warning(built):
    """Issue 24: every install printed "Package 'slungload_baselines.checkpoints' is absent from the
    `packages` configuration" (and the same for slungload_train.hyperparams)."""
    printed = built[1]
    assert "absent from the `packages` configuration" not in printed, printed
    assert "Warning" not in printed, printed


def test_wheel_top_level_names_are_the_projects_own(wheel):
    names = wheel.namelist()
    top = {name.split("/")[0] for name in names}
    dist_info = {t for t in top if t.endswith(".dist-info")}
    assert top - dist_info == {"slungload_gym", "slungload_baselines", "slungload_train", "slungload_benchmarks"}
    # No generic top-level module (another PyPI project already installs ``baselines``).
    assert not top & {"baselines", "train", "tests", "benchmarks"}
    (info,) = dist_info
    top_level = wheel.read(f"{info}/top_level.txt").decode().split() if f"{info}/top_level.txt" in names else []
    assert set(top_level) <= {"slungload_gym", "slungload_baselines", "slungload_train", "slungload_benchmarks"}


def test_wheel_carries_checkpoints_and_hyperparameters(wheel):
    names = set(wheel.namelist())
    assert "slungload_baselines/reference.py" in names and "slungload_train/train.py" in names
    assert any(n.startswith("slungload_baselines/checkpoints/") and n.endswith(".zip") for n in names)
    assert any(n.startswith("slungload_train/hyperparams/") and n.endswith(".yml") for n in names)
    assert "slungload_gym/py.typed" in names
    assert "slungload_gym/analysis/attitude_gain.py" in names and "slungload_benchmarks/bench.py" in names


def test_validation_never_imports_torch():
    """The boundary validation reads torch tensors when torch is loaded (``sys.modules``) and
    never imports it: bad and valid inputs of every kind through the numpy envs leave torch out."""
    code = (
        "import sys, numpy as np, slungload_gym\n"
        "from slungload_gym import SlungLoadEnv, SlungLoadVectorEnv\n"
        "for kwargs in ({'wind_force': (True, 0, 0)}, {'load_mass': np.array(0.2)}, {'impulses': 5},\n"
        "               {'task': 'circle', 'task_kwargs': {'period': 1e-300}}, {'load_mass': 2 ** 1100}):\n"
        "    try:\n"
        "        SlungLoadEnv(**kwargs)\n"
        "    except ValueError:\n"
        "        pass\n"
        "env = SlungLoadEnv(attitude_gain=np.array(3.0)); env.reset(seed=np.int64(1)); env.step([0.1, 0.0, 0.0])\n"
        "try:\n"
        "    env.step([True, 0.0, 0.0])\n"
        "except ValueError:\n"
        "    pass\n"
        "venv = SlungLoadVectorEnv(2); venv.reset(seed=np.uint32(2)); venv.step([[0.0] * 3, [0.1] * 3])\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
