"""The task's load-position reference and its time derivatives, for feedforward and MPC preview.

The observation holds only the errors e_p = p − p_ref(t), e_v = v − v_ref(t); the model-based
controllers also use the task's reference as a known function of time t = k·dt (k counted from
the episode's start), the way a trajectory-tracking controller is given its trajectory. Only
differences p_ref(t') − p_ref(t) and derivatives enter, so the per-episode offset (the hover
target, the circle's centre) is never needed.

* hover, square: piecewise constant, every derivative 0 (the square's waypoint jumps appear in
  the position differences, which the MPC previews);
* circle: p_ref = c + R(cos ωt, sin ωt, 0), d^j/dt^j = Rω^j(cos(ωt + jπ/2), sin(ωt + jπ/2), 0);
* any other task (e.g. the velocity task, whose v_ref is drawn per episode and never observed):
  no preview, pure error coordinates — exact for constant-velocity references, whose error
  dynamics are the hover model's.
"""

from __future__ import annotations

import math

import numpy as np

from slungload_gym.tasks import CircleTask, HoverTask, SquareTask, Task

__all__ = ["ReferencePreview"]


class ReferencePreview:
    """Reference positions and derivatives of a task at arbitrary times (batched)."""

    def __init__(self, task: Task | None, dt: float) -> None:
        if task is not None and not isinstance(task, Task):
            raise ValueError(f"task must be a slungload_gym Task or None, got {type(task).__name__}")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and positive, got {dt!r}")
        self.task = task
        self.dt = float(dt)
        self.known = isinstance(task, (HoverTask, SquareTask, CircleTask))
        self.moving = isinstance(task, (SquareTask, CircleTask))

    def positions(self, times: np.ndarray) -> np.ndarray:
        """p_ref at ``times`` (any shape) with the episode offset set to 0, shape (..., 3)."""
        times = np.asarray(times, dtype=np.float64)
        if not self.moving:
            return np.zeros(times.shape + (3,))
        q = np.zeros(self.task.num_params)
        p, _ = self.task.reference_array(times, q)
        return p

    def derivatives(self, times: np.ndarray, order: int) -> np.ndarray:
        """(N, order + 1, 3): p_ref (offset 0), v_ref, p̈_ref, … at ``times`` (N,)."""
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        out = np.zeros((times.size, order + 1, 3))
        if not self.moving:
            return out
        out[:, 0] = self.positions(times)
        if isinstance(self.task, CircleTask):
            rate, radius = self.task.angular_rate, self.task.radius
            for j in range(1, order + 1):
                phase = rate * times + 0.5 * math.pi * j
                out[:, j, 0] = radius * rate ** j * np.cos(phase)
                out[:, j, 1] = radius * rate ** j * np.sin(phase)
        return out
