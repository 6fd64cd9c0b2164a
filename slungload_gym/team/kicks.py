"""The team's velocity kicks (issue 22): scheduled impulses and random kicks on the load or on
one quadrotor, applied as the single env applies them (:mod:`slungload_gym.disturbances`).

A kick is a velocity jump Δv of one body at a control instant t_k, then the projection onto
the n-cable manifold Ω (:func:`slungload_gym.team.model.project`). The projection keeps the
centre of mass and the total momentum, so the momentum m v + Σ M_i V_i jumps by exactly m·Δv
(the load) or M_i·Δv (quadrotor i), and it removes the relative velocities' radial parts: the
impulsive cable tensions, through the same mass-weighted move as after each period.

* Scheduled impulses (``impulses``): the single env's list of dicts ``time``, ``body``
  (``"load"``, the default, or ``"quad"``) and ``delta_velocity``, plus for ``"quad"`` the key
  ``index`` (0 … n−1), required when n > 1 (with n = 1 it defaults to 0, so a ``SlungLoad-v1``
  schedule carries over unchanged). A kick at ``time`` is applied at the first control instant
  t_k = k·dt ≥ time − 1e-9 s, after the integration that reaches t_k (at reset if time ≤ 0);
  kicks due at the same instant add up. The instant k is fixed when the env is built, so an
  engine tests ``k == due_step`` on its step counters, and no pointer is carried.
* Random kicks (``random_impulse_rate``, ``random_impulse_scale``): a Poisson process checked
  once per control period (probability 1 − exp(−rate·dt)); a kick hits one body drawn
  uniformly from the load and the n quadrotors (probability 1/(n + 1) each) with
  Δv ~ N(0, random_impulse_scale² I). The draws per sub-env are the single env's in its order
  (kicked, body, Δv): for n = 1 "the load" is exactly the single env's ``u < 1/2``, so a team
  of one draws and kicks what ``SlungLoad-v1`` does.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

from .. import _validate
from .._ops import FLOAT_OPS
from ..disturbances import IMPULSE_TIME_TOLERANCE, Impulse, parse_impulses
from . import model

__all__ = ["TeamImpulse", "parse_team_impulses", "scheduled_kicks", "apply_due", "kick", "sample_random_kicks",
           "kick_rows", "kicks_of_rows"]

_NEVER = 2 ** 52  # a due step beyond this is never reached (and not exact in float64 counters)


class TeamImpulse(NamedTuple):
    """A scheduled velocity kick of the team."""

    time: float  # [s]
    body: str  # "load" or "quad"
    index: int | None  # the quadrotor kicked (body "quad"); None for the load
    delta_velocity: tuple  # Δv [m/s]
    due_step: int | None  # the control instant k it is applied at (0: at reset); None: never


def _first_due_step(time: float, dt: float) -> int | None:
    """The least k ≥ 0 with k·dt ≥ time − 1e-9 (the single env's test, in its float64 products)."""
    threshold = time - IMPULSE_TIME_TOLERANCE
    if threshold <= 0.0:
        return 0
    estimate = threshold / dt
    if estimate > _NEVER:
        return None
    k = max(1, math.ceil(estimate))
    while k * dt < threshold:
        k += 1
    while k > 1 and (k - 1) * dt >= threshold:
        k -= 1
    return k


def _quad_index(item: Any, position: int, num_quads: int) -> int | None:
    """The ``index`` of the impulse `item` (None for the load), validated."""
    body = item.body if isinstance(item, Impulse) else item.get("body", "load")
    index = None if isinstance(item, Impulse) else item.get("index")
    name = f"impulses[{position}]['index']"
    if body == "load":
        if index is not None:
            raise ValueError(f"{name} is only for body 'quad' (the kicked quadrotor), got {index!r} on the load")
        return None
    if index is None:
        if num_quads == 1:
            return 0
        raise ValueError(f"{name} is required for body 'quad' with num_quads={num_quads}: the kicked "
                         f"quadrotor, an integer in [0, {num_quads - 1}]")
    return _validate.integer(index, name, minimum=0, maximum=num_quads - 1)


def parse_team_impulses(impulses: Sequence[Mapping[str, Any] | Impulse] | None, num_quads: int, dt: float
                        ) -> tuple[TeamImpulse, ...]:
    """Validate a team schedule (the single env's checks, then each ``index``) and sort it by
    time (stable, as the single env's)."""
    if impulses is None:
        return ()
    if not isinstance(impulses, (list, tuple)):
        parse_impulses(impulses)  # the single env's refusal of anything but a sequence of dicts
        impulses = list(impulses)
    stripped = [{k: v for k, v in item.items() if k != "index"} if isinstance(item, Mapping) else item
                for item in impulses]
    parse_impulses(stripped)  # every other key checked, named by its position
    out = []
    for position, (item, plain) in enumerate(zip(impulses, stripped)):
        impulse = parse_impulses([plain])[0]
        out.append(TeamImpulse(impulse.time, impulse.body, _quad_index(item, position, num_quads),
                               impulse.delta_velocity, _first_due_step(impulse.time, dt)))
    out.sort(key=lambda imp: imp.time)
    return tuple(out)


def scheduled_kicks(impulses: Sequence[TeamImpulse], num_quads: int, k: Any, ops: Any) -> tuple[list, list, Any]:
    """The scheduled kicks due at control instant k (an int, or (N,) step counters): (load Δv
    components, each quadrotor's Δv components, any-due flag). Δv add up in the schedule's
    order, as the single env's :func:`~slungload_gym.functional.scheduled_kicks`."""
    load = [0.0, 0.0, 0.0]
    quads = [[0.0, 0.0, 0.0] for _ in range(num_quads)]
    any_due: Any = False
    for impulse in impulses:
        if impulse.due_step is None:
            continue
        due = k == impulse.due_step
        target = load if impulse.index is None else quads[impulse.index]
        for i in range(3):
            target[i] = target[i] + ops.where(due, impulse.delta_velocity[i], 0.0)
        any_due = any_due | due
    return load, quads, any_due


def kick(x: Sequence[Any], load_dv: Sequence[Any], quad_dvs: Sequence[Sequence[Any]], c: model.TeamConstants
         ) -> tuple:
    """The flat state x after the velocity jumps (the load's v + Δv, each V_i + Δv_i) and the
    momentum-keeping projection onto Ω."""
    n = c.num_quads
    o = 6 + 3 * n
    v = (x[3] + load_dv[0], x[4] + load_dv[1], x[5] + load_dv[2])
    V = tuple(x[o + 3 * i + k] + dv[k] for i, dv in enumerate(quad_dvs) for k in range(3))
    return model.project(tuple(x[0:3]) + v + tuple(x[6:o]) + V + tuple(x[o + 3 * n:]), c)


def apply_due(impulses: Sequence[TeamImpulse], c: model.TeamConstants, x: Sequence[Any], k: Any,
              random_kicks: Any, ops: Any) -> tuple:
    """x after the kicks due at control instant k: the scheduled ones, plus ``random_kicks``
    ((kicked, load Δv components, n quadrotors' Δv components) drawn by the shell; None for
    none). Rows without a kick keep x exactly."""
    load, quads, due = scheduled_kicks(impulses, c.num_quads, k, ops)
    if random_kicks is not None:
        kicked, load_random, quad_random = random_kicks
        due = due | kicked
        load = [load[i] + load_random[i] for i in range(3)]
        quads = [[q[i] + r[i] for i in range(3)] for q, r in zip(quads, quad_random)]
    if due is False:
        return tuple(x)
    if ops is FLOAT_OPS:
        return kick(x, load, quads, c) if due else tuple(x)
    return ops.restore(due, kick(x, load, quads, c), tuple(x))


def sample_random_kicks(config: Any, rng: np.random.Generator, rows: int, stepping: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """This period's random kicks of `rows` sub-envs: (kicked (N,), load Δv (N, 3), quadrotor
    Δv (N, n, 3)), None when the rate is 0 (nothing drawn). With ``stepping`` (an (N,) bool
    mask) only those sub-envs draw, in order (the others just reset and do not step)."""
    disturbances, n = config.disturbances, config.num_quads
    if disturbances.random_impulse_rate == 0.0:
        return None
    if stepping is not None:
        kicked, load_dv, quad_dv = np.zeros(rows, dtype=bool), np.zeros((rows, 3)), np.zeros((rows, n, 3))
        active = np.flatnonzero(stepping)
        if active.size:
            kicked[active], load_dv[active], quad_dv[active] = sample_random_kicks(config, rng, active.size)
        return kicked, load_dv, quad_dv
    kicked = rng.random(rows) < disturbances.random_kick_probability(config.dt)
    body = np.minimum(np.floor(rng.random(rows) * (n + 1)).astype(np.int64), n)  # 0: the load, i + 1: quad i
    dv = rng.normal(0.0, disturbances.random_impulse_scale, size=(rows, 3))
    dv[~kicked] = 0.0
    load_dv = np.where((body == 0)[:, None], dv, 0.0)
    quad_dv = np.where((body[:, None] == np.arange(1, n + 1))[:, :, None], dv[:, None, :], 0.0)
    return kicked, load_dv, quad_dv


def kick_rows(drawn: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    """The draws of :func:`sample_random_kicks` as one (4 + 3n, N) table: the kicked flag (0/1),
    the load's Δv, then each quadrotor's (the torch engine's step input)."""
    kicked, load_dv, quad_dv = drawn
    return np.concatenate([kicked[None].astype(np.float64), load_dv.T, quad_dv.reshape(kicked.size, -1).T])


def kicks_of_rows(rows: Sequence[Any], num_quads: int) -> tuple:
    """:func:`kick_rows`' table (4 + 3n row components) as :func:`apply_due`'s ``random_kicks``."""
    return (rows[0] != 0.0, tuple(rows[1:4]),
            tuple(tuple(rows[4 + 3 * i:7 + 3 * i]) for i in range(num_quads)))
