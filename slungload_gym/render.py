"""Matplotlib rendering of the quadrotor–load system (an optional dependency, imported lazily).

A frame is 640×480 RGB (``(480, 640, 3)`` uint8): a side view (x–z) and a top view (x–y), each
with the quad (a bar across its thrust direction: r with the lag, else the last commanded force), the cable, the load,
the reference position (a cross) and the load's trail.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["SlungLoadRenderer", "FRAME_WIDTH", "FRAME_HEIGHT"]

FRAME_WIDTH = 640
FRAME_HEIGHT = 480
_DPI = 100
_ARM = 0.25  # half width of the drawn quad [m]
_DEFAULT_LIMITS = np.array([[-2.0, 2.0], [-2.0, 2.0], [-0.8, 2.2]])


class SlungLoadRenderer:
    """Draws frames; ``human=True`` shows them in a pyplot window (non-blocking)."""

    def __init__(self, cable_length: float, human: bool = False, fps: float = 50.0) -> None:
        try:
            import matplotlib
        except ImportError as error:  # pragma: no cover - depends on the installation
            raise ImportError("rendering needs matplotlib: pip install 'slungload-gym[plot]'") from error
        self.human = human
        self.fps = fps
        self.cable_length = cable_length
        size = (FRAME_WIDTH / _DPI, FRAME_HEIGHT / _DPI)
        if human:
            import matplotlib.pyplot as plt

            self._plt = plt
            plt.ion()
            self.figure = plt.figure(figsize=size, dpi=_DPI)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.figure = Figure(figsize=size, dpi=_DPI)
            FigureCanvasAgg(self.figure)
        del matplotlib
        self.side = self.figure.add_subplot(1, 2, 1)
        self.top = self.figure.add_subplot(1, 2, 2)
        self._artists = {}
        for name, ax, (i, j) in (("side", self.side, (0, 2)), ("top", self.top, (0, 1))):
            ax.set_aspect("equal", adjustable="box")
            ax.grid(True, alpha=0.3)
            ax.set_xlabel("x [m]")
            ax.set_ylabel("z [m]" if j == 2 else "y [m]")
            ax.set_title("side (x–z)" if j == 2 else "top (x–y)", fontsize=10)
            self._artists[name] = {
                "trail": ax.plot([], [], "-", color="tab:blue", alpha=0.4, lw=1)[0],
                "target": ax.plot([], [], "x", color="tab:red", ms=10, mew=2)[0],
                "cable": ax.plot([], [], "-", color="0.3", lw=1.5)[0],
                "load": ax.plot([], [], "o", color="tab:blue", ms=9)[0],
                "quad": ax.plot([], [], "-", color="black", lw=4, solid_capstyle="round")[0],
                "thrust": ax.plot([], [], "-", color="tab:orange", lw=2)[0],
                "axes": (i, j),
            }
        self._title = self.figure.suptitle("", fontsize=10)
        self.figure.subplots_adjust(left=0.1, right=0.99, bottom=0.1, top=0.9, wspace=0.3)

    def draw(self, load_position: Any, quad_position: Any, thrust_direction: Any, target: Any,
             trail: Any, time: float) -> np.ndarray:
        """Draw one frame; returns (480, 640, 3) uint8."""
        p = np.asarray(load_position, dtype=float)
        P = np.asarray(quad_position, dtype=float)
        r = np.array([0.0, 0.0, 1.0]) if thrust_direction is None else np.asarray(thrust_direction, dtype=float)
        r = r / np.linalg.norm(r)
        target = np.asarray(target, dtype=float)
        trail = np.asarray(trail, dtype=float).reshape(-1, 3)
        limits = _DEFAULT_LIMITS.copy()
        points = np.vstack([p, P, target])
        limits[:, 0] = np.minimum(limits[:, 0], points.min(axis=0) - 0.5)
        limits[:, 1] = np.maximum(limits[:, 1], points.max(axis=0) + 0.5)
        for name, ax in (("side", self.side), ("top", self.top)):
            art = self._artists[name]
            i, j = art["axes"]
            # The quad bar is perpendicular to r within the view plane.
            across = np.array([r[j], -r[i]]) if name == "side" else np.array([1.0, 0.0])
            norm = np.linalg.norm(across)
            across = across / norm if norm > 1e-9 else np.array([1.0, 0.0])
            art["trail"].set_data(trail[:, i], trail[:, j])
            art["target"].set_data([target[i]], [target[j]])
            art["cable"].set_data([p[i], P[i]], [p[j], P[j]])
            art["load"].set_data([p[i]], [p[j]])
            art["quad"].set_data([P[i] - _ARM * across[0], P[i] + _ARM * across[0]],
                                 [P[j] - _ARM * across[1], P[j] + _ARM * across[1]])
            art["thrust"].set_data([P[i], P[i] + 0.3 * r[i]], [P[j], P[j] + 0.3 * r[j]])
            ax.set_xlim(*limits[i])
            ax.set_ylim(*limits[j])
        self._title.set_text(f"t = {time:6.2f} s")
        canvas = self.figure.canvas
        canvas.draw()
        frame = np.asarray(canvas.buffer_rgba())[..., :3].copy()
        if self.human:
            canvas.flush_events()
            self._plt.pause(1.0 / self.fps)
        return frame

    def close(self) -> None:
        if self.human:
            self._plt.close(self.figure)
        self.figure = None
