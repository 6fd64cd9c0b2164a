"""The team renderer draws every quadrotor and its cable (pixels of the frame checked)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pygame")

import gymnasium as gym  # noqa: E402

import slungload_gym  # noqa: E402,F401
from slungload_gym.render import COLOURS  # noqa: E402


@pytest.mark.parametrize("num_quads", [1, 3, 4])
def test_every_quadrotor_and_cable_is_drawn(monkeypatch, num_quads):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = gym.make("slungload_gym/SlungLoadTeam-v0", num_quads=num_quads, render_mode="rgb_array",
                   cable_lengths=tuple(0.8 + 0.2 * i for i in range(num_quads)))
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    renderer, x = env.unwrapped._renderer, env.unwrapped.state
    load = x[0:3]
    for i in range(num_quads):
        quad = x[6 + 3 * i:9 + 3 * i]
        column, row = renderer.pixel("top", quad)
        assert tuple(frame[row, column]) == COLOURS["quad"], i  # the bar at the quadrotor
        midpoint = renderer.pixel("top", 0.5 * (load + quad))
        assert tuple(frame[midpoint[1], midpoint[0]]) == COLOURS["cable"], i  # its cable, halfway
    column, row = renderer.pixel("side", load)
    assert tuple(frame[row, column]) == COLOURS["load"]
    env.close()
