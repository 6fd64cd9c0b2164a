"""Rendering: rgb_array frames from the single and the vector env; matplotlib stays optional."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from slungload_gym import SlungLoadEnv, SlungLoadVectorEnv, dynamics
from slungload_gym.render import FRAME_HEIGHT, FRAME_WIDTH


def test_core_env_does_not_import_matplotlib_torch_or_sb3():
    code = ("import sys, numpy as np, slungload_gym\n"
            "env = slungload_gym.SlungLoadEnv(); env.reset(seed=0); env.step(np.zeros(3))\n"
            "venv = slungload_gym.SlungLoadVectorEnv(2); venv.reset(seed=0); venv.step(np.zeros((2, 3)))\n"
            "for name in ('matplotlib', 'torch', 'stable_baselines3'):\n"
            "    assert name not in sys.modules, name + ' imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_rgb_array_frames_show_the_swing():
    pytest.importorskip("matplotlib")
    env = gym.make("slungload_gym/SlungLoad-v0", render_mode="rgb_array", attitude_gain=5.0)
    x0 = dynamics.hover_state((0.0, 0.0, 0.5), augmented=True)
    env.reset(seed=0, options={"state": x0})
    first = env.render()
    assert first.shape == (FRAME_HEIGHT, FRAME_WIDTH, 3) == (480, 640, 3) and first.dtype == np.uint8
    assert len(np.unique(first.reshape(-1, 3), axis=0)) > 10  # not a blank frame
    action = env.unwrapped.action_from_force([6.0, 0.0, 16.0])
    for _ in range(40):
        env.step(action)
    second = env.render()
    assert second.shape == first.shape
    assert np.mean(np.any(first != second, axis=-1)) > 0.001  # the drawing follows the state
    env.close()


def test_render_without_mode_and_vector_render():
    pytest.importorskip("matplotlib")
    env = SlungLoadEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    venv = SlungLoadVectorEnv(3, render_mode="rgb_array", task="circle")
    venv.reset(seed=0)
    venv.step(np.zeros((3, 3)))
    frame = venv.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    venv.close()
