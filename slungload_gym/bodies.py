"""Named bodies: the physical state and the physics bundle that the step reads, for one quadrotor
or a team of n on one load.

Every vector is a 3-tuple of components; each component is a Python float (the single env), an
``(N,)`` numpy row (the numpy vector env) or an ``(N,)`` tensor (the torch engine), so the same
containers serve every engine (they are NamedTuples: torch's pytrees and ``torch.compile`` take
them as they are).

The flat layout (``env.state``, ``reset(options={"state": x})``) is the paper's order (1),
extended to n quadrotors as positions before velocities:

    (p, v, P_1 … P_n, V_1 … V_n[, r_1 … r_n])

so that n = 1 is the single env's ``(p, v, P, V[, r])`` of 12 (15 with the attitude loop (21))
components. :func:`flatten` and :func:`unflatten` convert between the two.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Sequence

__all__ = ["Body", "PhysicalState", "Physics", "CablePhase", "flatten", "unflatten", "state_size"]

Vector = tuple  # (x, y, z) components: floats, (N,) arrays or (N,) tensors


class Body(NamedTuple):
    """One point mass: the load, or a quadrotor's centre."""

    position: Vector  # [m]
    velocity: Vector  # [m/s]


class PhysicalState(NamedTuple):
    """The physical state (1) on the cable manifold Ω_x (2) of every cable: |P_i − p| = L_i and
    (P_i − p)ᵀ(V_i − v) = 0 (while a hybrid cable is taut)."""

    load: Body  # p, v
    quads: tuple  # (Body, …): P_i, V_i of quadrotor i = 1 … n (n = 1 in the single env)
    thrust_directions: tuple | None = None  # (r_1, …) of (21), unit vectors; None without the attitude loop


class Physics(NamedTuple):
    """What the equations of motion (5)–(7) and (21) read, for one episode (or a batch of rows).

    Per-quadrotor entries are tuples of n, so one quadrotor is n = 1."""

    load_mass: Any  # m [kg], the true mass (hidden from the agent)
    quad_masses: tuple  # (M_1, …) [kg]
    cable_lengths: tuple  # (L_1, …) [m]
    gravity: float  # g [m/s²]
    attitude_gains: tuple | None  # (k̄_1, …) of (21) [1/s]; None without the attitude loop
    load_force: Vector | None  # external force on the load (wind) [N]; None for none
    quad_forces: tuple | None  # (f_1, …) external force on each quadrotor [N]; None for none


class CablePhase(NamedTuple):
    """The hybrid cable over one control period (for the taut model there is none)."""

    taut: Any  # the phase at the period's end: bool, or (N,) bools
    slack_events: Any  # taut → slack transitions in the period
    jerks: Any  # jerks (the cable snapping taut) in the period
    energy_loss: Any  # the energy the jerks lost [J]


def state_size(num_quads: int, lagged: bool) -> int:
    """The length of the flat layout: 6 for the load, 6 per quadrotor, 3 more each with the lag."""
    return 6 + (9 if lagged else 6) * num_quads


def flatten(state: PhysicalState) -> tuple:
    """The flat components (p, v, P_1 … P_n, V_1 … V_n[, r_1 … r_n]) of a state."""
    out = state.load.position + state.load.velocity
    for quad in state.quads:
        out = out + quad.position
    for quad in state.quads:
        out = out + quad.velocity
    if state.thrust_directions is not None:
        for r in state.thrust_directions:
            out = out + tuple(r)
    return out


def unflatten(x: Sequence[Any], num_quads: int = 1, lagged: bool | None = None) -> PhysicalState:
    """The named state of flat components laid out as in :func:`flatten` (``lagged`` None: read
    from the length)."""
    if lagged is None:
        lagged = len(x) == state_size(num_quads, True)
    if len(x) != state_size(num_quads, lagged):
        raise ValueError(f"state must have {state_size(num_quads, lagged)} components for num_quads={num_quads}"
                         f"{' with the attitude loop' if lagged else ''}, got {len(x)}")
    n = num_quads
    load = Body(tuple(x[0:3]), tuple(x[3:6]))
    quads = tuple(Body(tuple(x[6 + 3 * i:9 + 3 * i]), tuple(x[6 + 3 * n + 3 * i:9 + 3 * n + 3 * i]))
                  for i in range(n))
    directions = None
    if lagged:
        directions = tuple(tuple(x[6 + 6 * n + 3 * i:9 + 6 * n + 3 * i]) for i in range(n))
    return PhysicalState(load, quads, directions)
