"""Reference trajectories (p_ref(t), v_ref(t)) for the environments.

A task holds its fixed options; the per-episode part (a hover target, a circle centre, a
tracking velocity, ...) is a short parameter vector ``q`` sampled at reset. ``reference(t, q,
ops)`` is component arithmetic that works on Python floats (one environment) and on ``(N,)``
arrays (N environments): ``t`` is a float or an ``(N,)`` array, ``q`` a tuple of floats or of
``(N,)`` arrays, ``ops`` one of :data:`FLOAT_OPS` / :data:`ARRAY_OPS`.

Tasks (``make_task(name, **task_kwargs)``):

* ``"hover"`` — the paper's set-point problem: the load held at ``target``.
* ``"square"`` — Fig. 6: piecewise-constant waypoints, ``segment_duration`` s each, v_ref = 0.
* ``"circle"`` — a horizontal circle of ``radius`` and ``period`` about ``center`` (position and
  velocity reference).
* ``"velocity"`` — Remark 1's constant-velocity tracking, p_ref(t) = p0 + v_ref·t.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Sequence

import numpy as np

from ._ops import ARRAY_OPS, FLOAT_OPS  # noqa: F401  (re-exported: the helpers the tasks' references use)
from ._validate import CONTROL_PERIOD_RANGE, MAX_POSITION, MAX_RATE, MAX_SPEED, real_array, vector3
from ._kernel import join as _join
from ._validate import number as _number

__all__ = [
    "FLOAT_OPS",
    "ARRAY_OPS",
    "Task",
    "HoverTask",
    "SquareTask",
    "CircleTask",
    "VelocityTask",
    "TASKS",
    "make_task",
    "SQUARE_WAYPOINTS",
    "TASK_UNIFORMS",
    "reference_view",
]

# Unit uniforms a task may use per episode in :meth:`Task.params_from_unit` (the counter-based draws).
TASK_UNIFORMS = 3




def _vec3(value: Any, name: str, max_abs: float = MAX_POSITION) -> np.ndarray:
    return vector3(value, name, max_abs)


class Task:
    """Base class. Subclasses set the class attributes and implement :meth:`reference`.

    Attributes:
        name: the task's registry name.
        num_params: length of the per-episode parameter vector q.
        max_episode_steps: the registered episode length at the default 0.02 s period.
        supports_target: whether reset option ``"target"`` applies (it sets q[0:3]).
        initial_ranges: default (position [m], swing [rad], velocity [m/s]) ranges of the random start.
    """

    name = "task"
    num_params = 0
    max_episode_steps = 500
    supports_target = False
    initial_ranges = (0.0, 0.0, 0.0)

    def sample_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Per-episode parameters, shape (n, num_params)."""
        return np.zeros((n, self.num_params))

    def params_from_unit(self, unit: Sequence[Any], ops: Any) -> tuple[Any, ...]:
        """The per-episode parameters q as ``num_params`` components from :data:`TASK_UNIFORMS`
        unit uniforms `unit` (components on [0, 1), one value per row), with the distribution of
        :meth:`sample_params` (the counter-based draws of ``episode_draws="counter"``)."""
        return tuple(0.0 * unit[0] for _ in range(self.num_params))

    def with_target(self, q: np.ndarray, target: np.ndarray) -> np.ndarray:
        """q with its target / origin / centre replaced by `target` (n, 3)."""
        if not self.supports_target:
            raise ValueError(f"reset option 'target' is not supported by the {self.name!r} task")
        q = q.copy()
        q[:, 0:3] = target
        return q

    def reference(self, t: Any, q: Sequence[Any], ops: Any) -> tuple[tuple[Any, Any, Any], tuple[Any, Any, Any]]:
        """(p_ref(t), v_ref(t)) as two 3-tuples of components."""
        raise NotImplementedError

    def reference_array(self, t: Any, q: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Batched numpy convenience: t (...,), q (..., num_params) -> p_ref, v_ref (..., 3)."""
        t = np.asarray(t, dtype=np.float64)
        k = self.num_params
        q = np.zeros(k) if q is None else np.asarray(q, dtype=np.float64)
        if q.shape[-1:] != (k,):
            raise ValueError(f"q must have a last axis of size {k}, got shape {q.shape}")
        shape = np.broadcast_shapes(t.shape, q.shape[:-1])
        tt = np.broadcast_to(t, shape).ravel()
        qq = np.broadcast_to(q, shape + (k,)).reshape(tt.size, k)
        p, v = self.reference(tt, tuple(qq.T), ARRAY_OPS)
        p = _join(p, tt.shape).reshape(shape + (3,))
        v = _join(v, tt.shape).reshape(shape + (3,))
        return p, v

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"

    # The step's numbers and structure: a compiled step takes :meth:`step_numbers` as data, so
    # that tasks equal in :meth:`step_structure` share one graph (:func:`reference_view`). A
    # subclass that declares neither is its own structure (a graph per instance).
    def step_structure(self) -> tuple:
        """What :meth:`reference`'s code depends on besides :meth:`step_numbers`."""
        return (self,)

    def step_numbers(self) -> tuple[float, ...]:
        """The numbers :meth:`reference` reads, flat."""
        return ()


class HoverTask(Task):
    """Hold the load at `target` [m]; with `target_range` > 0 the target is drawn uniformly in
    the cube target ± target_range per episode. v_ref = 0."""

    name = "hover"
    num_params = 3
    max_episode_steps = 500
    supports_target = True
    initial_ranges = (0.5, 0.3, 0.1)

    def __init__(self, target: Any = (0.0, 0.0, 0.5), target_range: float = 0.0) -> None:
        self.target = _vec3(target, "task target")
        self.target_range = _number(target_range, "target_range", nonneg=True, maximum=MAX_POSITION)
        if np.max(np.abs(self.target)) + self.target_range > MAX_POSITION:
            raise ValueError(f"target_range: the drawn targets target ± target_range must lie within "
                             f"±{MAX_POSITION:g} m, got target={target!r}, target_range={target_range!r}")

    def sample_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        offset = rng.uniform(-1.0, 1.0, size=(n, 3)) * self.target_range if self.target_range else np.zeros((n, 3))
        return self.target + offset

    def params_from_unit(self, unit, ops):
        # target + U(−1, 1)·target_range per axis, as sample_params draws it
        return tuple(float(t) + (-1.0 + 2.0 * u) * self.target_range for t, u in zip(self.target, unit))

    def reference(self, t, q, ops):
        return (q[0], q[1], q[2]), (0.0 * t, 0.0 * t, 0.0 * t)

    def step_structure(self) -> tuple:
        return (_HoverNumbers,) if type(self) is HoverTask else (self,)  # reference reads no number


SQUARE_WAYPOINTS = np.array([
    [0.0, 0.0, 0.5],
    [1.2, 1.2, 0.5],
    [1.2, -1.2, 0.5],
    [-1.2, -1.2, 0.5],
    [-1.2, 1.2, 0.5],
    [0.0, 0.0, 0.5],
])


class SquareTask(Task):
    """Fig. 6: p_ref(t) = waypoints[min(⌊t/segment_duration⌋, last)], v_ref = 0.

    The default is the paper's square at 0.5 m height, 10 s per waypoint (60 s in all); the
    episode starts at rest, hovering at the first waypoint.
    """

    name = "square"
    num_params = 0
    max_episode_steps = 3000
    initial_ranges = (0.0, 0.0, 0.0)

    def __init__(self, waypoints: Any = SQUARE_WAYPOINTS, segment_duration: float = 10.0) -> None:
        points = real_array(waypoints, "waypoints", max_abs=MAX_POSITION)
        if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 1:
            raise ValueError(f"waypoints must be a finite (K, 3) array with K >= 1, got shape {points.shape}")
        self.waypoints = points
        self.waypoint_columns = tuple(np.ascontiguousarray(points[:, i]) for i in range(3))
        # At least 1 µs (the shortest control period): t/segment_duration stays an exact int64.
        self.segment_duration = _number(segment_duration, "segment_duration", positive=True,
                                        minimum=CONTROL_PERIOD_RANGE[0])

    def reference(self, t, q, ops):
        index = ops.segment_index(t, self.segment_duration, len(self.waypoint_columns[0]))
        p = tuple(ops.take(column, index) for column in self.waypoint_columns)
        return p, (0.0 * t, 0.0 * t, 0.0 * t)

    def step_structure(self) -> tuple:
        return (_SquareNumbers, len(self.waypoints)) if type(self) is SquareTask else (self,)

    def step_numbers(self) -> tuple[float, ...]:
        return tuple(float(c) for column in self.waypoint_columns for c in column) + (self.segment_duration,)


class CircleTask(Task):
    """p_ref(t) = center + radius·(cos ωt, sin ωt, 0), v_ref = radius·ω·(−sin ωt, cos ωt, 0),
    ω = 2π/period. q = center (reset option "target" moves it)."""

    name = "circle"
    num_params = 3
    max_episode_steps = 1500
    supports_target = True
    initial_ranges = (0.0, 0.0, 0.0)

    def __init__(self, center: Any = (0.0, 0.0, 0.5), radius: float = 1.0, period: float = 10.0) -> None:
        self.center = _vec3(center, "circle center")
        self.radius = _number(radius, "radius", nonneg=True, maximum=MAX_POSITION)
        if np.max(np.abs(self.center[:2])) + self.radius > MAX_POSITION:
            raise ValueError(f"radius: the circle center ± radius must lie within ±{MAX_POSITION:g} m, got "
                             f"center={center!r}, radius={radius!r}")
        self.period = _number(period, "period", positive=True)
        self.angular_rate = 2.0 * math.pi / self.period
        if self.angular_rate > MAX_RATE:
            raise ValueError(f"period must be >= 2π/{MAX_RATE:g} s (angular rate <= {MAX_RATE:g} 1/s), "
                             f"got {period!r}")
        if self.radius * self.angular_rate > MAX_SPEED:
            shortest = 2.0 * math.pi * self.radius / MAX_SPEED
            raise ValueError(f"period must be >= 2π·radius/{MAX_SPEED:g} m/s = {shortest:g} s: the reference speed "
                             f"radius·2π/period must be <= {MAX_SPEED:g} m/s, got radius={radius!r}, "
                             f"period={period!r}")

    def sample_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return np.tile(self.center, (n, 1))

    def params_from_unit(self, unit, ops):
        return tuple(float(c) + 0.0 * unit[0] for c in self.center)

    def reference(self, t, q, ops):
        phase = self.angular_rate * t
        c, s = ops.cos(phase), ops.sin(phase)
        speed = self.radius * self.angular_rate
        return ((q[0] + self.radius * c, q[1] + self.radius * s, q[2] + 0.0 * t),
                (-speed * s, speed * c, 0.0 * t))

    def step_structure(self) -> tuple:
        return (_CircleNumbers,) if type(self) is CircleTask else (self,)

    def step_numbers(self) -> tuple[float, ...]:
        return (self.radius, self.angular_rate)


class VelocityTask(Task):
    """Remark 1: p_ref(t) = origin + v_ref·t with a constant v_ref.

    ``velocity`` fixes v_ref [m/s]; if None it is drawn per episode uniformly from
    [−max_speed, max_speed]² horizontally and [−max_vertical_speed, max_vertical_speed]
    vertically. q = (origin, v_ref); reset option "target" sets the origin.
    """

    name = "velocity"
    num_params = 6
    max_episode_steps = 1000
    supports_target = True
    initial_ranges = (0.5, 0.3, 0.1)

    def __init__(self, origin: Any = (0.0, 0.0, 0.5), velocity: Any = None, max_speed: float = 0.5,
                 max_vertical_speed: float = 0.0) -> None:
        self.origin = _vec3(origin, "velocity task origin")
        self.velocity = None if velocity is None else _vec3(velocity, "velocity task velocity", MAX_SPEED)
        self.max_speed = _number(max_speed, "max_speed", nonneg=True, maximum=MAX_SPEED)
        self.max_vertical_speed = _number(max_vertical_speed, "max_vertical_speed", nonneg=True, maximum=MAX_SPEED)

    def sample_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.velocity is None:
            bound = np.array([self.max_speed, self.max_speed, self.max_vertical_speed])
            velocity = rng.uniform(-1.0, 1.0, size=(n, 3)) * bound
        else:
            velocity = np.tile(self.velocity, (n, 1))
        return np.concatenate([np.tile(self.origin, (n, 1)), velocity], axis=1)

    def params_from_unit(self, unit, ops):
        origin = tuple(float(c) + 0.0 * unit[0] for c in self.origin)
        if self.velocity is None:  # U(−1, 1)·bound per axis, as sample_params draws it
            bound = (self.max_speed, self.max_speed, self.max_vertical_speed)
            return origin + tuple((-1.0 + 2.0 * u) * b for u, b in zip(unit, bound))
        return origin + tuple(float(c) + 0.0 * unit[0] for c in self.velocity)

    def reference(self, t, q, ops):
        return ((q[0] + q[3] * t, q[1] + q[4] * t, q[2] + q[5] * t), (q[3] + 0.0 * t, q[4] + 0.0 * t, q[5] + 0.0 * t))

    def step_structure(self) -> tuple:
        return (_VelocityNumbers,) if type(self) is VelocityTask else (self,)  # reference reads no number


# The tasks' references with their numbers given as data (a compiled step's inputs): each
# view's ``view(structure, numbers)`` reads them from the 1-D `numbers` (Task.step_numbers' layout).
class _HoverNumbers(NamedTuple):
    reference = HoverTask.reference
    view = classmethod(lambda cls, structure, numbers: cls())


class _VelocityNumbers(NamedTuple):
    reference = VelocityTask.reference
    view = classmethod(lambda cls, structure, numbers: cls())


class _SquareNumbers(NamedTuple):
    waypoint_columns: tuple  # 3 columns of K
    segment_duration: Any

    reference = SquareTask.reference

    @classmethod
    def view(cls, structure: tuple, numbers: Any) -> "_SquareNumbers":
        k = structure[1]
        return cls(tuple(numbers[k * i:k * (i + 1)] for i in range(3)), numbers[3 * k])


class _CircleNumbers(NamedTuple):
    radius: Any
    angular_rate: Any

    reference = CircleTask.reference
    view = classmethod(lambda cls, structure, numbers: cls(numbers[0], numbers[1]))


def reference_view(structure: tuple, numbers: Any) -> Any:
    """An object whose ``reference(t, q, ops)`` is that of the tasks of `structure`
    (:meth:`Task.step_structure`) with `numbers` (a 1-D array or tensor laid out as
    :meth:`Task.step_numbers`) in place of their numbers."""
    owner = structure[0]
    return owner.view(structure, numbers) if isinstance(owner, type) else owner  # else: the task itself


TASKS: dict[str, type[Task]] = {
    "hover": HoverTask,
    "square": SquareTask,
    "circle": CircleTask,
    "velocity": VelocityTask,
}


def make_task(task: str | Task = "hover", **task_kwargs: Any) -> Task:
    """A task instance from its name and options (or the instance itself, if given)."""
    if isinstance(task, Task):
        if task_kwargs:
            raise ValueError("task_kwargs must be empty when task is a Task instance")
        return task
    if not isinstance(task, str) or task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose one of {sorted(TASKS)}")
    try:
        return TASKS[task](**task_kwargs)
    except TypeError as error:
        raise ValueError(f"bad task_kwargs for task {task!r}: {error}") from None
