"""pygame rendering of the quadrotor–load system (an optional dependency, imported lazily).

A frame is 640×480 RGB (``(480, 640, 3)`` uint8) with two panels that fill it: a side view (x–z) and a
top view (x–y), each with a metre grid and tick labels, the load's trail, the reference position (a red
cross), the cable (dashed while a hybrid cable is slack), the thrust direction (an orange line from the quad: r with the lag, else the last
commanded force), the quad (a black bar across the thrust direction) and the load (a blue disc). A header
shows the time and a legend.

Frames are rasterised with pygame (the library of Gymnasium's classic-control renderers) on an off-screen
``pygame.Surface``, so ``rgb_array`` needs no display; ``human`` shows the same frames in a pygame window
at ``fps`` frames per second. Install it with ``pip install 'slungload-gym[render]'`` (``pygame`` or
``pygame-ce``). matplotlib is used only for the publication figures (``slungload_gym.analysis``).
"""

from __future__ import annotations

import os
import sys
import time as _time
from typing import Any

import numpy as np

__all__ = ["SlungLoadRenderer", "TeamRenderer", "FRAME_WIDTH", "FRAME_HEIGHT", "COLOURS", "measure_render_fps"]

FRAME_WIDTH = 640
FRAME_HEIGHT = 480
_ARM = 0.25  # half width of the drawn quad [m]
_THRUST_LENGTH = 0.4  # length of the drawn thrust-direction line [m]
_DEFAULT_LIMITS = np.array([[-2.0, 2.0], [-2.0, 2.0], [-0.8, 2.2]])
_MARGIN = 0.5  # [m] kept around the load, the quad and the target when the view grows
_NICE_STEPS = (0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 2.5, 5.0, 10.0, 20.0, 25.0, 50.0, 100.0, 200.0, 500.0, 1000.0)
_MIN_TICK_PX = 30  # grid lines at least this far apart
_PX_CLIP = 10_000.0  # pixel coordinates are clipped to ±this before drawing (far-away or diverged states)

COLOURS: dict[str, tuple[int, int, int]] = {
    "background": (255, 255, 255),
    "panel": (250, 250, 250),
    "grid": (222, 222, 222),
    "axis": (190, 190, 190),  # the x = 0 / y = 0 / z = 0 grid lines
    "frame": (120, 120, 120),
    "text": (30, 30, 30),
    "trail": (150, 195, 230),
    "target": (214, 39, 40),
    "cable": (95, 95, 95),
    "thrust": (255, 127, 14),
    "quad": (0, 0, 0),
    "load": (31, 119, 180),
}

# Layout (pixels): a header with the time and the legend, then the two panels side by side.
_HEADER = 26
_PANEL_TOP = 30
_PANEL_BOTTOM = FRAME_HEIGHT - 22  # tick labels of the horizontal axis below
_PANEL_LEFT = (34, 351)  # room for the vertical axis' tick labels on the left of each panel
_PANEL_WIDTH = 283
_VIEWS = (("side", (0, 2), "side view  x–z [m]"), ("top", (0, 1), "top view  x–y [m]"))


def _import_pygame() -> Any:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as error:
        raise ImportError("rendering needs pygame (or pygame-ce): pip install 'slungload-gym[render]'") from error
    return pygame


class _View:
    """The affine map of one panel: metres (u, v) -> pixels (column, row), equal scale on both axes."""

    def __init__(self, rect: tuple[int, int, int, int], u_limits: np.ndarray, v_limits: np.ndarray) -> None:
        left, top, width, height = rect
        self.rect = rect
        span_u = max(float(u_limits[1] - u_limits[0]), 1e-6)
        span_v = max(float(v_limits[1] - v_limits[0]), 1e-6)
        self.scale = min(width / span_u, height / span_v)  # px per metre
        # The limits grow along the other axis so that the panel is filled, not letterboxed.
        centre_u, centre_v = 0.5 * float(u_limits[0] + u_limits[1]), 0.5 * float(v_limits[0] + v_limits[1])
        self.u0 = centre_u - 0.5 * width / self.scale
        self.v0 = centre_v - 0.5 * height / self.scale
        self.u1 = centre_u + 0.5 * width / self.scale
        self.v1 = centre_v + 0.5 * height / self.scale
        self.left, self.bottom = left, top + height

    def pixels(self, u: Any, v: Any) -> np.ndarray:
        """Float pixel coordinates (column, row) of points (u, v) [m]; broadcasts."""
        column = self.left + (np.asarray(u, dtype=float) - self.u0) * self.scale
        row = self.bottom - (np.asarray(v, dtype=float) - self.v0) * self.scale
        return np.stack([column, row], axis=-1)

    def ints(self, u: Any, v: Any) -> np.ndarray:
        """Integer pixel coordinates as drawn (rounded, non-finite values and far points clipped)."""
        px = self.pixels(u, v)
        px = np.clip(np.where(np.isnan(px), -_PX_CLIP, px), -_PX_CLIP, _PX_CLIP)
        return np.rint(px).astype(int)


def _tick_step(scale: float) -> float:
    for step in _NICE_STEPS:
        if step * scale >= _MIN_TICK_PX:
            return step
    return _NICE_STEPS[-1]


def _tick_label(value: float) -> str:
    text = f"{value:.2f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _unit_or_up(direction: Any) -> np.ndarray:
    """A thrust direction normalised, e3 where it is None, zero or not finite."""
    r = np.array([0.0, 0.0, 1.0]) if direction is None else np.asarray(direction, dtype=float)
    norm_r = float(np.linalg.norm(r))
    return r / norm_r if np.isfinite(norm_r) and norm_r > 1e-12 else np.array([0.0, 0.0, 1.0])


class SlungLoadRenderer:
    """Draws frames with pygame; ``human=True`` also shows them in a window at ``fps`` frames/s.

    ``draw(load_position, quad_position, thrust_direction | None, target, trail (N, 3), time)`` returns the
    frame as (480, 640, 3) uint8. ``pixel(view, point)`` gives where the last frame put a 3-D point in the
    ``"side"`` or ``"top"`` panel (column, row).
    """

    def __init__(self, cable_length: float, human: bool = False, fps: float = 50.0) -> None:
        pygame = _import_pygame()
        self._pg = pygame
        self.human = human
        self.fps = fps
        self.cable_length = cable_length
        if not pygame.font.get_init():
            pygame.font.init()
        self._font = pygame.font.Font(None, 17)
        self._small = pygame.font.Font(None, 15)
        self._labels: dict[tuple[str, str, bool], Any] = {}
        self.surface = pygame.Surface((FRAME_WIDTH, FRAME_HEIGHT))
        self._legend = self._make_legend()
        # Byte of R, G, B within a 32-bit pixel, for a direct copy of the pixel buffer (little-endian).
        self._channel_bytes = None
        if self.surface.get_bytesize() == 4 and sys.byteorder == "little":
            shifts = self.surface.get_shifts()[:3]
            if all(shift % 8 == 0 for shift in shifts):
                self._channel_bytes = [shift // 8 for shift in shifts]
        self._views: dict[str, _View] = {}
        self._background = None
        self._background_key: tuple[float, ...] | None = None
        self._window = None
        self._clock = None
        if human:
            pygame.display.init()
            self._window = pygame.display.set_mode((FRAME_WIDTH, FRAME_HEIGHT))
            pygame.display.set_caption("slungload_gym")
            self._clock = pygame.time.Clock()

    # -- text and legend ---------------------------------------------------------------------------
    def _label(self, text: str, small: bool = True, colour: str = "text") -> Any:
        key = (text, colour, small)
        surface = self._labels.get(key)
        if surface is None:
            if len(self._labels) > 512:
                self._labels.clear()
            font = self._small if small else self._font
            surface = self._labels[key] = font.render(text, True, COLOURS[colour])
        return surface

    def _make_legend(self) -> Any:
        """The legend, drawn once: load, quad, cable, target, thrust direction, trail."""
        pg = self._pg
        entries = (("load", "load"), ("quad", "quad"), ("cable", "cable"), ("target", "target (reference)"),
                   ("thrust", "thrust direction"), ("trail", "load trail"))
        labels = [self._font.render(text, True, COLOURS["text"]) for _, text in entries]
        symbol, gap = 18, 12
        width = sum(symbol + 4 + label.get_width() + gap for label in labels) - gap
        legend = pg.Surface((width, _HEADER - 4))
        legend.fill(COLOURS["background"])
        x, mid = 0, (_HEADER - 4) // 2
        for (kind, _), label in zip(entries, labels):
            c = COLOURS[kind]
            if kind == "load":
                pg.draw.circle(legend, c, (x + symbol // 2, mid), 5)
            elif kind == "quad":
                pg.draw.line(legend, c, (x + 2, mid), (x + symbol - 2, mid), 4)
            elif kind == "target":
                s = 5
                pg.draw.line(legend, c, (x + 9 - s, mid - s), (x + 9 + s, mid + s), 2)
                pg.draw.line(legend, c, (x + 9 - s, mid + s), (x + 9 + s, mid - s), 2)
            else:
                pg.draw.line(legend, c, (x, mid), (x + symbol, mid), 2)
            x += symbol + 4
            legend.blit(label, (x, mid - label.get_height() // 2))
            x += label.get_width() + gap
        return legend

    # -- geometry ----------------------------------------------------------------------------------
    def pixel(self, view: str, point: Any) -> tuple[int, int]:
        """(column, row) of the 3-D point ``point`` [m] in panel ``view`` ("side" or "top") of the last frame."""
        if view not in self._views:
            raise ValueError(f"no frame drawn yet, or unknown view {view!r} (expected 'side' or 'top')")
        i, j = dict((name, axes) for name, axes, _ in _VIEWS)[view]
        p = np.asarray(point, dtype=float)
        column, row = self._views[view].ints(p[i], p[j])
        return int(column), int(row)

    @staticmethod
    def _limits(points: np.ndarray) -> np.ndarray:
        limits = _DEFAULT_LIMITS.copy()
        finite = points[np.all(np.isfinite(points), axis=1)]
        if finite.size:
            limits[:, 0] = np.minimum(limits[:, 0], finite.min(axis=0) - _MARGIN)
            limits[:, 1] = np.maximum(limits[:, 1], finite.max(axis=0) + _MARGIN)
        return limits

    # -- drawing -----------------------------------------------------------------------------------
    def _draw_grid(self, view: _View, name: str, title: str) -> None:
        pg, surface = self._pg, self.surface
        left, top, width, height = view.rect
        right, bottom = left + width, top + height
        pg.draw.rect(surface, COLOURS["panel"], view.rect)
        step = _tick_step(view.scale)
        for axis, (lo, hi) in enumerate(((view.u0, view.u1), (view.v0, view.v1))):
            for k in range(int(np.ceil(lo / step)), int(np.floor(hi / step)) + 1):
                value = k * step
                colour = COLOURS["axis"] if k == 0 else COLOURS["grid"]
                text = self._label(_tick_label(value))
                if axis == 0:
                    x = int(round(left + (value - view.u0) * view.scale))
                    pg.draw.line(surface, colour, (x, top), (x, bottom - 1))
                    pg.draw.line(surface, COLOURS["frame"], (x, bottom), (x, bottom + 3))
                    tx = x - text.get_width() // 2
                    if left - 8 <= tx and tx + text.get_width() <= right + 8:
                        surface.blit(text, (tx, bottom + 5))
                else:
                    y = int(round(bottom - (value - view.v0) * view.scale))
                    pg.draw.line(surface, colour, (left, y), (right - 1, y))
                    pg.draw.line(surface, COLOURS["frame"], (left - 4, y), (left - 1, y))
                    ty = y - text.get_height() // 2
                    if top - 2 <= ty and ty + text.get_height() <= bottom + 2:
                        surface.blit(text, (left - 6 - text.get_width(), ty))
        pg.draw.rect(surface, COLOURS["frame"], (left - 1, top - 1, width + 2, height + 2), 1)
        heading = self._label(title, small=False)
        box = (left + 4, top + 3, heading.get_width() + 6, heading.get_height() + 2)
        pg.draw.rect(surface, COLOURS["background"], box)
        surface.blit(heading, (left + 7, top + 4))
        scale_text = self._label(f"grid {_tick_label(step)} m")
        surface.blit(scale_text, (right - scale_text.get_width() - 5, top + 5))

    def draw(self, load_position: Any, quad_position: Any, thrust_direction: Any, target: Any,
             trail: Any, time: float) -> np.ndarray:
        """Draw one frame; returns (480, 640, 3) uint8."""
        p = np.asarray(load_position, dtype=float).reshape(3)
        P = np.asarray(quad_position, dtype=float).reshape(1, 3)
        slack = float(np.linalg.norm(P[0] - p)) < self.cable_length * (1.0 - 1e-9)  # hybrid cable only
        return self._frame(p, P, None if thrust_direction is None else np.reshape(thrust_direction, (1, 3)), (slack,),
                           target, trail, time)

    def _frame(self, p: np.ndarray, quads: np.ndarray, directions: Any, slacks: Any, target: Any, trail: Any,
               time: float) -> np.ndarray:
        """A frame of the load at p and the quadrotors at quads (n, 3) with thrust directions (n, 3)
        (None: vertical)."""
        pg, surface = self._pg, self.surface
        target = np.asarray(target, dtype=float).reshape(3)
        trail = np.asarray(trail, dtype=float).reshape(-1, 3)
        limits = self._limits(np.vstack([p, quads, target]))
        surface.set_clip(None)
        self._draw_background(limits)
        surface.blit(self._label(f"t = {time:.2f} s", small=False), (8, 6))
        for name, (i, j), _ in _VIEWS:
            view = self._views[name]
            surface.set_clip(view.rect)
            if len(trail) >= 2:
                pg.draw.lines(surface, COLOURS["trail"], False, view.ints(trail[:, i], trail[:, j]).tolist(), 2)
            t = view.ints(target[i], target[j])
            for sign in (-1, 1):
                pg.draw.line(surface, COLOURS["target"], (t[0] - 6, t[1] - 6 * sign), (t[0] + 6, t[1] + 6 * sign), 3)
            for k, P in enumerate(quads):
                load_px = self._draw_quad(view, name, p, P, _unit_or_up(None if directions is None else directions[k]),
                                          slacks[k])
            pg.draw.circle(surface, COLOURS["load"], load_px.tolist(), 7)
            surface.set_clip(None)

        frame = self._to_array()
        if self.human and self._window is not None:
            pg.event.pump()
            self._window.blit(surface, (0, 0))
            pg.display.flip()
            if self.fps:
                self._clock.tick(self.fps)
        return frame

    def _draw_quad(self, view: Any, name: str, p: np.ndarray, P: np.ndarray, r: np.ndarray, slack: bool) -> Any:
        """One quadrotor in panel `view`: its cable to the load (dashed while slack), its thrust
        direction and its bar; returns the load's pixel."""
        pg, surface = self._pg, self.surface
        i, j = dict((view_name, axes) for view_name, axes, _ in _VIEWS)[name]
        load_px, quad_px = view.ints(p[i], p[j]), view.ints(P[i], P[j])
        if slack:  # the hybrid cable while slack: dashed
            for a, b in zip(np.linspace(0.0, 1.0, 15)[0::2], np.linspace(0.0, 1.0, 15)[1::2]):
                pg.draw.line(surface, COLOURS["cable"], (load_px + a * (quad_px - load_px)).tolist(),
                             (load_px + b * (quad_px - load_px)).tolist(), 3)
        else:
            pg.draw.line(surface, COLOURS["cable"], load_px.tolist(), quad_px.tolist(), 3)
        tip = view.ints(P[i] + _THRUST_LENGTH * r[i], P[j] + _THRUST_LENGTH * r[j])
        pg.draw.line(surface, COLOURS["thrust"], quad_px.tolist(), tip.tolist(), 3)
        # The quad: a bar across the thrust direction within the view plane (in the top view across
        # the horizontal part of r, along x when r is vertical).
        across = np.array([r[j], -r[i]]) if name == "side" else np.array([-r[j], r[i]])
        norm = float(np.linalg.norm(across))
        across = across / norm if norm > 1e-6 else np.array([1.0, 0.0])
        half = max(_ARM * view.scale, 10.0) / view.scale
        signs = np.array([-1.0, 1.0])
        ends = view.ints(P[i] + half * across[0] * signs, P[j] + half * across[1] * signs)
        pg.draw.line(surface, COLOURS["quad"], ends[0].tolist(), ends[1].tolist(), 5)
        return load_px

    def _draw_background(self, limits: np.ndarray) -> None:
        """The legend, the panels' views, grid and ticks for the axis `limits`: drawn when the
        limits change, else blitted from the copy kept of the last drawing."""
        surface = self.surface
        key = tuple(limits.ravel().tolist())
        if key != self._background_key:
            surface.fill(COLOURS["background"])
            surface.blit(self._legend, (FRAME_WIDTH - 6 - self._legend.get_width(), 2))
            for (name, (i, j), title), left in zip(_VIEWS, _PANEL_LEFT):
                rect = (left, _PANEL_TOP, _PANEL_WIDTH, _PANEL_BOTTOM - _PANEL_TOP)
                self._views[name] = _View(rect, limits[i], limits[j])
                self._draw_grid(self._views[name], name, title)
            self._background = surface.copy()
            self._background_key = key
        else:
            surface.blit(self._background, (0, 0))

    def _to_array(self) -> np.ndarray:
        """The surface as a new (480, 640, 3) uint8 array (from its 32-bit pixel buffer, else via tobytes)."""
        surface = self.surface
        if self._channel_bytes is not None:
            buffer = surface.get_buffer()  # locks the surface until released below
            try:
                raw = np.frombuffer(buffer, dtype=np.uint8).reshape(FRAME_HEIGHT, surface.get_pitch() // 4, 4)
                return raw[:, :FRAME_WIDTH, self._channel_bytes]  # fancy indexing: a copy
            finally:
                raw = buffer = None  # noqa: F841  (unlocks the surface)
        rgb = self._pg.image.tobytes(surface, "RGB")
        return np.frombuffer(rgb, dtype=np.uint8).reshape(FRAME_HEIGHT, FRAME_WIDTH, 3).copy()

    def close(self) -> None:
        if self._window is not None:
            # Only the display: pygame.quit() would also end the fonts of other renderers in this process.
            self._pg.display.quit()
            self._window = None
        self.surface = None


def measure_render_fps(n_frames: int = 300, env_id: str = "slungload_gym/SlungLoad-v1", seed: int = 0,
                       **env_kwargs: Any) -> dict[str, Any]:
    """Frames/s of ``env.render()`` in ``rgb_array`` mode (640×480), timing only the render calls.

    The env steps with a constant off-hover force between frames (steps untimed), so each frame differs.
    Returns ``{"frames_per_s", "ms_per_frame_mean", "ms_per_frame_median", "n_frames", "frame_shape",
    "library"}``.
    """
    import gymnasium as gym

    pygame = _import_pygame()
    env = gym.make(env_id, render_mode="rgb_array", **env_kwargs)
    env.reset(seed=seed)
    base = env.unwrapped
    if hasattr(base, "action_from_force"):
        action = base.action_from_force([2.0, 1.0, 16.0])
    else:
        action = env.action_space.sample()
    for _ in range(5):  # warm-up: renderer, fonts, label cache
        env.step(action)
        env.render()
    times = np.empty(n_frames)
    shape = None
    for k in range(n_frames):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset(seed=seed + k + 1)
        start = _time.perf_counter()
        frame = env.render()
        times[k] = _time.perf_counter() - start
        shape = frame.shape
    env.close()
    return {"frames_per_s": float(n_frames / times.sum()), "ms_per_frame_mean": float(1e3 * times.mean()),
            "ms_per_frame_median": float(1e3 * np.median(times)), "n_frames": int(n_frames),
            "frame_shape": list(shape), "library": f"pygame {pygame.version.ver}"}


class TeamRenderer(SlungLoadRenderer):
    """The team lift's frames: every quadrotor with its cable, thrust direction and bar, one load.

    ``draw_team(load_position, quad_positions (n, 3), thrust_directions (n, 3) | None, target,
    trail (N, 3), time)`` returns the frame as (480, 640, 3) uint8 (cables are taut)."""

    def draw_team(self, load_position: Any, quad_positions: Any, thrust_directions: Any, target: Any, trail: Any,
                  time: float) -> np.ndarray:
        quads = np.asarray(quad_positions, dtype=float).reshape(-1, 3)
        directions = None if thrust_directions is None else np.asarray(thrust_directions, dtype=float).reshape(-1, 3)
        return self._frame(np.asarray(load_position, dtype=float).reshape(3), quads, directions,
                           (False,) * len(quads), target, trail, time)
