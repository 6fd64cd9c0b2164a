"""Disturbances: wind on the load, battery drain, scheduled and random velocity kicks.

* Wind: constant external forces on the load and on the quad [N], passed to the dynamics as
  ``load_force`` and ``f_quad`` (the quad's is not steered by the attitude loop).
* Battery drain: thrust efficiency η(t) = max(exp(−rate·t), min_thrust_efficiency); the force
  delivered over a control period is η(t_k)·u_k, t_k the period's start.
* Impulses: velocity kicks Δv on the load or the quad, as in Fig. 5. A scheduled kick at
  ``time`` is applied to the state at the first control instant t_k ≥ time − 1e-9 s (after the
  integration that reaches t_k, or at reset if time ≤ 0); then the state is projected back onto
  Ω_x, which keeps the centre of mass's momentum (so it jumps by exactly m·Δv or M·Δv) and
  removes the radial relative velocity — the impulsive cable tension. Random kicks arrive as a
  Poisson process of ``random_impulse_rate`` [1/s], checked once per control period
  (probability 1 − exp(−rate·dt)), on the load or the quad with equal probability, with
  Δv ~ N(0, random_impulse_scale² I) [m/s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

from ._validate import MAX_FORCE, MAX_RATE, MAX_SPEED, vector3
from ._validate import number as _number

__all__ = ["Impulse", "parse_impulses", "Disturbances", "DisturbanceNumbers", "IMPULSE_TIME_TOLERANCE", "BODIES"]

IMPULSE_TIME_TOLERANCE = 1e-9  # [s]
BODIES = ("load", "quad")


@dataclass(frozen=True)
class Impulse:
    """A scheduled velocity kick."""

    time: float  # [s]
    body: str  # "load" or "quad"
    delta_velocity: tuple[float, float, float]  # [m/s]


def parse_impulses(impulses: Sequence[Mapping[str, Any] | Impulse] | None) -> tuple[Impulse, ...]:
    """Validate a schedule of dict(time=, body=, delta_velocity=) and sort it by time (stable)."""
    if impulses is None:
        return ()
    if isinstance(impulses, (Mapping, Impulse)):
        raise ValueError("impulses must be a sequence of dicts, not a single dict")
    if isinstance(impulses, (str, bytes)) or not isinstance(impulses, (Sequence, np.ndarray)) or np.ndim(impulses) == 0:
        raise ValueError(f"impulses must be None or a list of dicts with keys time, body, delta_velocity; "
                         f"got {type(impulses).__name__} {impulses!r}")
    out = []
    for i, item in enumerate(impulses):
        if isinstance(item, Impulse):
            item = {"time": item.time, "body": item.body, "delta_velocity": item.delta_velocity}
        if not isinstance(item, Mapping):
            raise ValueError(f"impulses[{i}] must be a dict with keys time, body, delta_velocity; got {item!r}")
        unknown = set(item) - {"time", "body", "delta_velocity"}
        missing = {"time", "delta_velocity"} - set(item)
        if unknown or missing:
            raise ValueError(f"impulses[{i}]: keys must be time, body, delta_velocity "
                             f"(unknown {sorted(unknown)}, missing {sorted(missing)})")
        time = _number(item["time"], f"impulses[{i}]['time']")
        body = item.get("body", "load")
        if not isinstance(body, str) or body not in BODIES:
            raise ValueError(f"impulses[{i}]['body'] must be 'load' or 'quad', got {body!r}")
        dv = _vec3(item["delta_velocity"], f"impulses[{i}]['delta_velocity']", MAX_SPEED)
        out.append(Impulse(time, body, dv))
    out.sort(key=lambda imp: imp.time)
    return tuple(out)


def _vec3(value: Any, name: str, max_abs: float) -> tuple[float, float, float]:
    """A finite 3-vector within ±max_abs as a tuple of floats."""
    return tuple(float(c) for c in vector3(value, name, max_abs))


class Disturbances:
    """All disturbance settings of one environment, validated."""

    def __init__(self, wind_force: Any = (0.0, 0.0, 0.0), battery_drain_rate: float = 0.0,
                 min_thrust_efficiency: float = 0.0, impulses: Sequence[Mapping[str, Any]] | None = None,
                 random_impulse_rate: float = 0.0, random_impulse_scale: float = 0.5,
                 quad_wind_force: Any = (0.0, 0.0, 0.0)) -> None:
        self.wind_force = _vec3(wind_force, "wind_force", MAX_FORCE)
        self.quad_wind_force = _vec3(quad_wind_force, "quad_wind_force", MAX_FORCE)
        self.battery_drain_rate = _number(battery_drain_rate, "battery_drain_rate", nonneg=True, maximum=MAX_RATE)
        self.battery_drains = self.battery_drain_rate != 0.0  # structural: the step scales the force by η(t)
        self.min_thrust_efficiency = _number(min_thrust_efficiency, "min_thrust_efficiency", nonneg=True)
        if self.min_thrust_efficiency > 1.0:
            raise ValueError(f"min_thrust_efficiency must lie in [0, 1], got {min_thrust_efficiency!r}")
        self.impulses = parse_impulses(impulses)
        self.random_impulse_rate = _number(random_impulse_rate, "random_impulse_rate", nonneg=True, maximum=MAX_RATE)
        self.random_impulse_scale = _number(random_impulse_scale, "random_impulse_scale", nonneg=True,
                                            maximum=MAX_SPEED)
        self.impulse_times = np.array([imp.time for imp in self.impulses], dtype=np.float64)

    @property
    def load_force(self) -> tuple[float, float, float] | None:
        """The wind as the dynamics' ``load_force`` tuple, or None when it is zero (faster)."""
        return None if self.wind_force == (0.0, 0.0, 0.0) else self.wind_force

    @property
    def quad_force(self) -> tuple[float, float, float] | None:
        """The wind on the quad as the dynamics' ``f_quad`` tuple, or None when it is zero."""
        return None if self.quad_wind_force == (0.0, 0.0, 0.0) else self.quad_wind_force

    def thrust_efficiency(self, t: Any, ops: Any) -> Any:
        """η(t) = max(exp(−rate·t), min_thrust_efficiency); exactly 1 when the rate is 0."""
        if not self.battery_drains:
            return 1.0 + 0.0 * t
        return ops.maximum(ops.exp(-self.battery_drain_rate * t), self.min_thrust_efficiency)

    # -- the step's numbers and structure (one compiled graph per structure, the numbers as data) --
    def step_structure(self) -> tuple:
        """What the step's code depends on: battery drain on or off, wind on either body or not,
        the scheduled impulses' bodies."""
        return (self.battery_drains, self.load_force is not None, self.quad_force is not None,
                tuple(impulse.body for impulse in self.impulses))

    def step_numbers(self) -> tuple[float, ...]:
        """The numbers the step reads, flat, in :meth:`DisturbanceNumbers.view`'s order."""
        numbers: tuple = (self.battery_drain_rate, self.min_thrust_efficiency)
        for impulse in self.impulses:
            numbers += (impulse.time,) + impulse.delta_velocity
        for force in (self.load_force, self.quad_force):
            numbers += () if force is None else force
        return numbers

    def random_kick_probability(self, dt: float) -> float:
        """Probability of a random kick in one control period of dt seconds."""
        return -math.expm1(-self.random_impulse_rate * dt)

    def sample_random_kicks(self, rng: np.random.Generator, n: int, dt: float, rows: np.ndarray | None = None
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Draws for one control period of n environments: (kicked (n,), load Δv (n,3), quad Δv (n,3)).

        With ``rows`` (an (n,) bool mask) only those environments draw, in order, and the others
        get no kick: the sub-envs that start a new episode in this call do not step, so they
        draw nothing, as the single env draws nothing in ``reset()``. Returns None when the rate
        is 0 (no random numbers are drawn then).
        """
        if self.random_impulse_rate == 0.0:
            return None
        if rows is not None:
            kicked, load_dv, quad_dv = np.zeros(n, dtype=bool), np.zeros((n, 3)), np.zeros((n, 3))
            active = np.flatnonzero(rows)
            if active.size:
                kicked[active], load_dv[active], quad_dv[active] = self.sample_random_kicks(rng, active.size, dt)
            return kicked, load_dv, quad_dv
        kicked = rng.random(n) < self.random_kick_probability(dt)
        on_load = rng.random(n) < 0.5
        dv = rng.normal(0.0, self.random_impulse_scale, size=(n, 3))
        dv[~kicked] = 0.0
        load_dv = np.where(on_load[:, None], dv, 0.0)
        quad_dv = np.where(on_load[:, None], 0.0, dv)
        return kicked, load_dv, quad_dv


class _ImpulseNumbers(NamedTuple):
    """An :class:`Impulse` whose time and Δv are numbers given as data (floats or 0-d tensors)."""

    time: Any
    body: str
    delta_velocity: tuple


class DisturbanceNumbers(NamedTuple):
    """What the step reads of :class:`Disturbances` (with :meth:`Disturbances.step_structure`'s
    structure), its numbers given as data: a compiled step takes them as inputs, so that envs
    that differ only in these numbers share one graph."""

    battery_drains: bool
    battery_drain_rate: Any
    min_thrust_efficiency: Any
    impulses: tuple
    load_force: tuple | None
    quad_force: tuple | None

    thrust_efficiency = Disturbances.thrust_efficiency

    @classmethod
    def view(cls, structure: tuple, numbers: Any) -> "DisturbanceNumbers":
        """The view of `numbers` (a 1-D array or tensor, :meth:`Disturbances.step_numbers`'
        layout first) for `structure`."""
        drains, has_load_force, has_quad_force, bodies = structure
        impulses = tuple(_ImpulseNumbers(numbers[2 + 4 * j], body, tuple(numbers[3 + 4 * j + i] for i in range(3)))
                         for j, body in enumerate(bodies))
        at = 2 + 4 * len(bodies)
        load_force = tuple(numbers[at + i] for i in range(3)) if has_load_force else None
        at += 3 if has_load_force else 0
        quad_force = tuple(numbers[at + i] for i in range(3)) if has_quad_force else None
        return cls(drains, numbers[0], numbers[1], impulses, load_force, quad_force)

    @staticmethod
    def count(structure: tuple) -> int:
        """How many numbers a structure's view reads."""
        return 2 + 4 * len(structure[3]) + 3 * structure[1] + 3 * structure[2]
