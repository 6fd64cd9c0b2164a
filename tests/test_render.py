"""Rendering: the frames' content (pygame rasteriser), rgb_array from the single and the vector env, human
mode under SDL's dummy video driver; pygame and matplotlib stay optional."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from slungload_gym import SlungLoadEnv, SlungLoadVectorEnv, dynamics
from slungload_gym.render import COLOURS, FRAME_HEIGHT, FRAME_WIDTH, SlungLoadRenderer

needs_pygame = pytest.mark.skipif(importlib.util.find_spec("pygame") is None,
                                  reason="rendering needs pygame: pip install 'slungload-gym[render]'")

LOAD = np.array([-0.5, 0.4, 0.0])
QUAD = np.array([0.0, 0.4, 0.9])
TARGET = np.array([1.2, -0.8, 1.5])
R = (QUAD - LOAD) / np.linalg.norm(QUAD - LOAD)  # thrust along the cable, tilted in x
TRAIL = np.column_stack([np.linspace(-1.5, -0.6, 30), np.full(30, -1.2), np.full(30, -0.5)])


def colour_at(frame: np.ndarray, renderer: SlungLoadRenderer, view: str, point) -> tuple[int, int, int]:
    column, row = renderer.pixel(view, point)
    return tuple(int(c) for c in frame[row, column])


@pytest.fixture
def renderer():
    pytest.importorskip("pygame")
    r = SlungLoadRenderer(1.0)
    yield r
    r.close()


def test_frame_shape_and_elements_at_their_projected_positions(renderer):
    frame = renderer.draw(LOAD, QUAD, R, TARGET, TRAIL, 1.23)
    assert frame.shape == (FRAME_HEIGHT, FRAME_WIDTH, 3) == (480, 640, 3) and frame.dtype == np.uint8
    side_across = np.array([R[2], 0.0, -R[0]])  # in the x–z plane, perpendicular to r
    for view in ("side", "top"):
        assert colour_at(frame, renderer, view, LOAD) == COLOURS["load"], view
        assert colour_at(frame, renderer, view, TARGET) == COLOURS["target"], view
        assert colour_at(frame, renderer, view, TRAIL[15]) == COLOURS["trail"], view
    # Side view: the cable between load and quad, the quad across r, the thrust line along r.
    assert colour_at(frame, renderer, "side", 0.5 * (LOAD + QUAD)) == COLOURS["cable"]
    assert colour_at(frame, renderer, "side", 0.4 * LOAD + 0.6 * QUAD) == COLOURS["cable"]
    for sign in (-1.0, 1.0):
        assert colour_at(frame, renderer, "side", QUAD + sign * 0.15 * side_across) == COLOURS["quad"]
    assert colour_at(frame, renderer, "side", QUAD) == COLOURS["quad"]
    assert colour_at(frame, renderer, "side", QUAD + 0.3 * R) == COLOURS["thrust"]
    assert colour_at(frame, renderer, "side", QUAD - 0.15 * R) != COLOURS["quad"]  # a bar, not a blob
    # Top view: r's horizontal part is along x, so the bar lies along y.
    for sign in (-1.0, 1.0):
        assert colour_at(frame, renderer, "top", QUAD + sign * np.array([0.0, 0.15, 0.0])) == COLOURS["quad"]
    assert colour_at(frame, renderer, "top", QUAD + np.array([0.15, 0.0, 0.0])) != COLOURS["quad"]
    assert colour_at(frame, renderer, "top", 0.5 * (LOAD + QUAD)) == COLOURS["cable"]
    # The projections: the side view's z grows upwards, both views' x to the right.
    (c_load, r_load), (c_quad, r_quad) = renderer.pixel("side", LOAD), renderer.pixel("side", QUAD)
    assert c_quad > c_load and r_quad < r_load
    assert renderer.pixel("side", LOAD)[0] < FRAME_WIDTH // 2 <= renderer.pixel("top", LOAD)[0]


def test_quad_bar_without_thrust_direction_is_level(renderer):
    frame = renderer.draw(LOAD, QUAD, None, TARGET, np.zeros((0, 3)), 0.0)
    for dx in (-0.15, 0.15):
        assert colour_at(frame, renderer, "side", QUAD + [dx, 0.0, 0.0]) == COLOURS["quad"]
    assert colour_at(frame, renderer, "side", QUAD + [0.0, 0.0, 0.25]) == COLOURS["thrust"]  # straight up


def test_moving_the_load_moves_its_pixels(renderer):
    def load_centroid(frame, view):
        mask = np.all(frame == COLOURS["load"], axis=-1)
        mask[:30] = False  # the legend's symbol
        if view == "side":
            mask[:, FRAME_WIDTH // 2:] = False
        else:
            mask[:, :FRAME_WIDTH // 2] = False
        rows, cols = np.nonzero(mask)
        return np.array([cols.mean(), rows.mean()])

    first = renderer.draw(LOAD, QUAD, R, TARGET, np.zeros((0, 3)), 0.0)
    before = {v: renderer.pixel(v, LOAD) for v in ("side", "top")}
    centroids = {v: load_centroid(first, v) for v in ("side", "top")}
    moved = LOAD + np.array([0.4, -0.3, 0.5])
    second = renderer.draw(moved, QUAD, R, TARGET, np.zeros((0, 3)), 0.02)
    for view in ("side", "top"):
        assert colour_at(second, renderer, view, moved) == COLOURS["load"]
        assert tuple(int(c) for c in second[before[view][1], before[view][0]]) != COLOURS["load"]
        shift = np.subtract(renderer.pixel(view, moved), before[view])
        assert np.abs(shift).min() > 10
        assert np.allclose(load_centroid(second, view) - centroids[view], shift, atol=1.0)
    # Nothing else moved: the target is where it was.
    assert colour_at(second, renderer, "side", TARGET) == COLOURS["target"]


def test_panels_fill_the_frame_and_the_view_grows_to_keep_far_points(renderer):
    frame = renderer.draw(LOAD, QUAD, R, TARGET, TRAIL, 0.0)
    blank = np.mean(np.all(frame == COLOURS["background"], axis=-1))
    assert blank < 0.2  # the panels (own background, grid) cover the frame; white is only margins and header
    far = np.array([6.0, -5.0, 4.0])
    frame = renderer.draw(LOAD, QUAD, R, far, TRAIL, 0.0)
    for view in ("side", "top"):
        column, row = renderer.pixel(view, far)
        assert 0 <= column < FRAME_WIDTH and 0 <= row < FRAME_HEIGHT
        assert colour_at(frame, renderer, view, far) == COLOURS["target"]
        assert colour_at(frame, renderer, view, LOAD) == COLOURS["load"]
    # Non-finite inputs draw without raising.
    frame = renderer.draw([np.nan, 0.0, 0.0], [np.inf, 0.0, 1.0], [0.0, 0.0, 0.0], TARGET, TRAIL * 1e9, 0.0)
    assert frame.shape == (480, 640, 3)


def test_missing_pygame_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)
    with pytest.raises(ImportError, match=r"slungload-gym\[render\]"):
        SlungLoadRenderer(1.0)


def test_core_env_does_not_import_pygame_matplotlib_torch_or_sb3():
    code = ("import sys, numpy as np, slungload_gym\n"
            "env = slungload_gym.SlungLoadEnv(); env.reset(seed=0); env.step(np.zeros(3))\n"
            "venv = slungload_gym.SlungLoadVectorEnv(2); venv.reset(seed=0); venv.step(np.zeros((2, 3)))\n"
            "for name in ('pygame', 'matplotlib', 'torch', 'stable_baselines3'):\n"
            "    assert name not in sys.modules, name + ' imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True)


@needs_pygame
def test_rgb_array_frames_from_the_env_follow_the_state():
    env = gym.make("slungload_gym/SlungLoad-v1", render_mode="rgb_array", attitude_gain=5.0)
    x0 = dynamics.hover_state((0.0, 0.0, 0.5), augmented=True)
    env.reset(seed=0, options={"state": x0})
    first = env.render()
    assert first.shape == (FRAME_HEIGHT, FRAME_WIDTH, 3) == (480, 640, 3) and first.dtype == np.uint8
    renderer = env.unwrapped._renderer
    state = env.unwrapped.state
    assert colour_at(first, renderer, "side", state[0:3]) == COLOURS["load"]
    action = env.unwrapped.action_from_force([6.0, 0.0, 16.0])
    for _ in range(40):
        env.step(action)
    second = env.render()
    assert second.shape == first.shape
    state = env.unwrapped.state
    assert colour_at(second, renderer, "side", state[0:3]) == COLOURS["load"]
    assert colour_at(second, renderer, "side", 0.5 * (state[0:3] + state[6:9])) == COLOURS["cable"]
    assert np.mean(np.any(first != second, axis=-1)) > 0.001  # the drawing follows the state
    env.close()


@needs_pygame
def test_render_without_mode_and_vector_render():
    env = SlungLoadEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    venv = SlungLoadVectorEnv(3, render_mode="rgb_array", task="circle")
    venv.reset(seed=0)
    venv.step(np.zeros((3, 3)))
    frame = venv.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    assert colour_at(frame, venv._renderer, "side", venv.state[0, 0:3]) == COLOURS["load"]
    venv.close()


@needs_pygame
def test_human_mode_opens_a_pygame_window_under_the_dummy_video_driver():
    code = (
        "import numpy as np, gymnasium as gym, pygame, slungload_gym\n"
        "from slungload_gym.render import SlungLoadRenderer\n"
        "r = SlungLoadRenderer(1.0, human=True, fps=50)\n"
        "frame = r.draw([0, 0, 0], [0.2, 0, 0.95], None, [1, 0, 0.5], np.zeros((0, 3)), 0.0)\n"
        "window = pygame.display.get_surface()\n"
        "assert window.get_size() == (640, 480)\n"
        "shown = pygame.surfarray.array3d(window).transpose(1, 0, 2)\n"
        "assert (shown == frame).all()\n"
        "r.close(); assert not pygame.display.get_init()\n"
        "env = gym.make('slungload_gym/SlungLoad-v1', render_mode='human')\n"
        "env.reset(seed=0)\n"
        "for _ in range(3):\n"
        "    env.step(env.action_space.sample())\n"
        "assert env.render() is None and pygame.display.get_surface().get_size() == (640, 480)\n"
        "env.close()\n")
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "SDL_VIDEODRIVER": "dummy"})
