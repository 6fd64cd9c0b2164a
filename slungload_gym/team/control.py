r"""The reference team controller: the paper's law (13)–(15) for n quadrotors on one load.

n quadrotors of masses M_i on cables of lengths L_i carry a load of mass m. The law has three
layers, each one the paper's own or its ref [20]'s (hats: the controller's nominal values):

1. **Load level**, the vertical channel of (14) and the integral of (15) on the *load* error
   (E6: ``ξ̇ = −e3ᵀ(p − p_ref)``)::

       a_z = ĝ + u_z,   u_z = −k_p,z σ(e3ᵀ(p − p_ref), σ_p,z) − k_v,z σ(e3ᵀ(v − v_ref), σ_v,z),
       F_z = m̂ a_z + (Σ_j M̂_j + m̂) σ(k_i,z ξ, σ_i,z).

   F_z e3 is the force the cables must put on the load. The integral's force, (M + m)σ(k_i,z ξ)
   of (15) for the whole team, is booked to the load: what it estimates is the load's unknown
   weight (Remark 2), so at the steady state it ends up in the cables.

2. **Allocation** of F_z e3 to cable tensions along a *formation* of desired unit cable
   directions ``n_i^d`` (e3ᵀn_i^d > 0), the team's static equilibrium of the paper's ref [20]:
   the minimum-norm tensions with ``Σ_i T_i^d n_i^d = F_z e3``::

       T^d = τ F_z,   τ = argmin |τ| subject to N τ = e3,   N = [n_1^d … n_n^d] (3 × n),

   that is ``τ = N⁺ e3`` (the Moore–Penrose pseudo-inverse: for n = 3 directions that span R³
   the unique solution, for n = 2 the one in their plane, for n ≥ 4 the least-squares spread;
   :func:`formation_tensions`). A formation is refused unless e3 is in the span of its
   directions and every τ_i > 0 (every cable taut at hover). At hover the formation, the
   tensions ``m g τ`` and the forces ``u_i = m g τ_i n_i^d + M_i g e3`` are the equilibrium of
   :func:`slungload_gym.team.analysis.hover_equilibrium`.

3. **Per quadrotor**, the paper's cable-direction law (14) around its formation slot
   ``P_i^d = p_ref + L̂_i n_i^d``, its own weight, its share of the load force, and a
   formation-shape term::

       u_i = M̂_i [ −k_p,h σ(e_h(P_i − P_i^d), σ_p,h) − k_v,h σ(e_h(V_i − v_ref), σ_v,h) ; s_i + a_z ]
             + M̂_i L̂_i k_θ (I − n_i^d n_i^dᵀ) n_i         (cable-direction term of (14), sign E4)
             + T_i^d n_i^d                                    (share of the load force)

       s_i = −k_p,h σ(h_i − mean_j h_j, σ_p,h) − k_v,h σ(e3ᵀw_i − mean_j e3ᵀw_j, σ_v,h),
       h_i = L̂_i e3ᵀ(n_i − n_i^d)

   with ``e_h`` the horizontal (x, y) part. As in the paper the quadrotors' positions come from
   the observation: ``P_i − P_i^d = (p − p_ref) + L̂_i (n_i − n_i^d)``, ``V_i − v_ref =
   (v − v_ref) + w_i``. The shape term s_i is the horizontal PD of (13) applied to each
   quadrotor's height above the load relative to the team's mean: without it nothing holds the
   quadrotors' heights apart from the load's, and the load swings between them with its
   quadrotors bobbing (at 30° tilt the slowest closed-loop mode was −0.06 ± 2.36j for n = 2,
   −0.12 ± 2.78j for n = 3; with it −0.27 ± 3.63j and the z chain's −0.358). It is zero for
   n = 1 and sums to zero over the team while unsaturated.

Summed over the team, the vertical force is ``(Σ M̂_i + m̂)(a_z + σ(k_i,z ξ))``, the paper's
``(M + m)(ĝ + u_z + σ)`` of (14)–(15), so Remark 2 / E8 carry over: with a nominal load mass
m̂ ≠ m the integral holds the load at the target iff ``ĝ |m − m̂| / (Σ M̂_i + m̂) < σ_i,z``
(:meth:`TeamController.integral_authority`), and then every body is at its slot (the tensions
are the true ``m g τ``).

**n = 1.** With the single direction n_1^d = e3: τ_1 = 1, ``(I − e3 e3ᵀ) n = (n_x, n_y, 0)``,
s_1 = 0, and the law is :class:`slungload_gym.control.PaperController`'s (14)–(15): the
horizontal channels operation for operation (bitwise), the vertical one
``M̂ a_z + m̂ a_z + (M̂ + m̂)σ`` against ``(M̂ + m̂)(a_z + σ)``, equal to rounding
(tests/test_team_control.py checks 1e-13 relative).

Shapes: every method takes a leading batch (...), then ``(n, 3)`` for per-quadrotor vectors,
and returns the forces as ``(..., n, 3)`` [N]. numpy arrays, numbers and lists run in float64;
torch tensors run on their own namespace (array_api_compat) and keep their graph.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from .._ops import namespace_of
from ..control import PaperGains
from ..dynamics import saturation
from .model import formation_directions

__all__ = ["symmetric_formation", "formation_tensions", "TeamController"]

# e3 must lie in the span of the formation directions to this accuracy (relative residual of N τ = e3).
_SPAN_TOLERANCE = 1e-9


def symmetric_formation(num_quads: int, tilt: float = math.radians(30.0)) -> np.ndarray:
    """(n, 3) unit directions of the team env's symmetric cone
    (:func:`slungload_gym.team.model.formation_directions`): quadrotor i at azimuth 2πi/n, tilted
    ``tilt`` [rad] from the vertical; n = 1 hangs vertically (e3), the paper's cable."""
    if isinstance(num_quads, bool) or not isinstance(num_quads, (int, np.integer)) or num_quads < 1:
        raise ValueError(f"num_quads must be an integer >= 1, got {num_quads!r}")
    tilt = float(tilt)
    if not 0.0 <= tilt < math.pi / 2:
        raise ValueError(f"tilt must lie in [0, π/2) rad, got {tilt!r}")
    return np.array(formation_directions(int(num_quads), tilt), dtype=np.float64)


def formation_tensions(directions: Any, load_mass: float = 1.0) -> np.ndarray:
    """τ = N⁺ (m e3): the minimum-norm tensions (n,) [N per m/s²] with Σ τ_i n_i^d = m e3.

    Multiply by the gravity for the hover tensions of ref [20]. A ValueError names ``directions``
    if they are not unit vectors of the upper hemisphere, if e3 is not in their span, or if a
    tension is not positive (a cable would be slack at hover)."""
    n_d = np.asarray(directions, dtype=np.float64)
    if n_d.ndim != 2 or n_d.shape[1] != 3 or n_d.shape[0] < 1 or not np.all(np.isfinite(n_d)):
        raise ValueError(f"directions must be a finite (n, 3) array with n >= 1, got shape {np.shape(directions)}")
    if not np.allclose(np.linalg.norm(n_d, axis=1), 1.0, rtol=0.0, atol=1e-12) or np.any(n_d[:, 2] <= 0.0):
        raise ValueError("directions must be unit vectors with a positive e3 component (cables below the quadrotors)")
    if n_d.shape[0] == 1 and n_d[0, 0] == 0.0 and n_d[0, 1] == 0.0:
        return np.array([float(load_mass)])  # the paper's hanging cable: exactly m (n = 1 equality)
    e3 = np.array([0.0, 0.0, 1.0])
    tau = np.linalg.pinv(n_d.T) @ e3
    if np.linalg.norm(n_d.T @ tau - e3) > _SPAN_TOLERANCE:
        raise ValueError("directions must span e3: no tensions along them hold the load's weight")
    if np.any(tau <= 0.0):
        raise ValueError(f"directions give a non-positive hover tension {tau.min():.3g} (a slack cable); "
                         "choose a formation around the vertical")
    return float(load_mass) * tau


def _per_quad(values: Any, name: str, num_quads: int) -> np.ndarray:
    out = np.asarray(values, dtype=np.float64).reshape(-1)
    if out.size == 1:
        out = np.full(num_quads, out[0])
    if out.shape != (num_quads,) or not np.all(np.isfinite(out)) or np.any(out <= 0.0):
        raise ValueError(f"{name} must be {num_quads} finite positive numbers, got {values!r}")
    return out


class TeamController:
    """The reference team law (module docstring) for nominal parameters.

    Args:
        gains: the paper's gains and saturations (13)–(15), shared by every quadrotor.
        quad_masses: M̂_i [kg], n numbers (or one for all).
        cable_lengths: L̂_i [m], n numbers (or one for all).
        load_mass: m̂ [kg], the controller's belief; 0 is Remark 2's unknown mass.
        gravity: ĝ [m/s²].
        formation: (n, 3) desired cable directions n_i^d; default :func:`symmetric_formation`
            (e3 for n = 1, a 30° cone otherwise). n is its row count.
    """

    def __init__(self, gains: PaperGains = PaperGains(), quad_masses: Sequence[float] = (1.442,),
                 cable_lengths: Sequence[float] = (0.9,), load_mass: float = 0.145, gravity: float = 9.81,
                 formation: Any = None) -> None:
        num_quads = np.asarray(quad_masses).size
        self.formation = symmetric_formation(num_quads) if formation is None else np.asarray(formation, dtype=np.float64)
        if self.formation.shape[0] != num_quads:
            raise ValueError(f"formation must have one direction per quadrotor ({num_quads}), got {self.formation.shape[0]}")
        self.gains = gains
        self.num_quads = num_quads
        self.quad_masses = _per_quad(quad_masses, "quad_masses", num_quads)
        self.cable_lengths = _per_quad(cable_lengths, "cable_lengths", num_quads)
        self.load_mass = float(load_mass)
        if not math.isfinite(self.load_mass) or self.load_mass < 0.0:
            raise ValueError(f"load_mass must be finite and >= 0, got {load_mass!r}")
        self.gravity = float(gravity)
        if not math.isfinite(self.gravity) or self.gravity <= 0.0:
            raise ValueError(f"gravity must be finite and > 0, got {gravity!r}")
        self.shares = formation_tensions(self.formation, 1.0)  # τ = N⁺ e3 of the allocation

    @classmethod
    def from_env(cls, env: Any, gains: PaperGains = PaperGains(), *, load_mass: float | None = None) -> "TeamController":
        """The controller for a team env (single or vector, or its :class:`~slungload_gym.team.config.TeamConfig`):
        its masses, lengths, gravity and formation, and its ``nominal_load_mass`` (what the force
        boxes assume) unless ``load_mass`` is given; never the episode's sampled true load mass."""
        base = getattr(env, "unwrapped", env)
        config = getattr(base, "config", base)
        return cls(gains, config.quad_masses, config.cable_lengths,
                   config.nominal_load_mass if load_mass is None else load_mass, config.gravity, config.formation)

    @property
    def total_mass(self) -> float:
        """Σ M̂_i + m̂ [kg]."""
        return float(np.sum(self.quad_masses)) + self.load_mass

    def integral_authority(self, true_load_mass: float) -> float:
        """ĝ |m − m̂| / (Σ M̂_i + m̂) / σ_i,z: below 1 the integral can hold the load at the target (E8)."""
        return self.gravity * abs(true_load_mass - self.load_mass) / self.total_mass / self.gains.sigma_i_z

    def load_force(self, load_position_error: Any, load_velocity_error: Any, integral: Any = 0.0) -> tuple:
        """(a_z, F_z): the vertical PD of (14) plus ĝ [m/s²], and the load-level force
        m̂ a_z + (Σ M̂_i + m̂) σ(k_i,z ξ) of (15) [N]; shapes (...)."""
        gains = self.gains
        e_pz, e_vz = load_position_error[..., 2], load_velocity_error[..., 2]
        a_z = self.gravity + (-gains.kp_z * saturation(e_pz, gains.sigma_p_z)
                              - gains.kv_z * saturation(e_vz, gains.sigma_v_z))
        return a_z, self.load_mass * a_z + self.total_mass * saturation(gains.ki_z * integral, gains.sigma_i_z)

    def force(self, load_position_error: Any, load_velocity_error: Any, cable_directions: Any,
              relative_velocities: Any, integral: Any = 0.0) -> Any:
        """The forces u_i of every quadrotor, (..., n, 3) [N].

        Args:
            load_position_error: p − p_ref, (..., 3) [m].
            load_velocity_error: v − v_ref, (..., 3) [m/s].
            cable_directions: n_i = (P_i − p)/L_i, (..., n, 3).
            relative_velocities: w_i = V_i − v, (..., n, 3) [m/s].
            integral: ξ, (...) [m·s].
        """
        xp, (e_p, e_v, n, w, xi) = _arrays(load_position_error, load_velocity_error, cable_directions,
                                            relative_velocities, integral)
        gains = self.gains
        n_d, M, L = (xp.asarray(a, dtype=n.dtype, device=_device(n)) for a in
                     (self.formation, self.quad_masses[:, None], self.cable_lengths[:, None]))
        a_z, load_force = (a[..., None, None] for a in self.load_force(e_p, e_v, xi))  # (..., 1, 1)
        # Slot errors from the observation: P_i − P_i^d = e_p + L̂_i (n_i − n_i^d), V_i − v_ref = e_v + w_i.
        slot_pos = e_p[..., None, :2] + L * (n[..., :2] - n_d[:, :2])
        slot_vel = e_v[..., None, :2] + w[..., :2]
        u_h = -gains.kp_h * saturation(slot_pos, gains.sigma_p_h) - gains.kv_h * saturation(slot_vel, gains.sigma_v_h)
        tangential = n - xp.sum(n * n_d, axis=-1, keepdims=True) * n_d  # (I − n^d n^dᵀ) n_i
        cable_term = (L * gains.k_theta) * tangential  # (14)'s +M L k_θ n_h, E4
        horizontal = M * (u_h + cable_term[..., :2])
        shape = self._shape_term(xp, n[..., 2:] - n_d[:, 2:], w[..., 2:], L)
        vertical = M * (cable_term[..., 2:] + shape + a_z)
        share = xp.asarray(self.shares[:, None], dtype=n.dtype, device=_device(n)) * n_d  # τ_i n_i^d
        return xp.concat([horizontal, vertical], axis=-1) + share * load_force  # + T_i^d n_i^d

    def _shape_term(self, xp: Any, direction_error: Any, relative_velocity: Any, L: Any) -> Any:
        """The formation's vertical shape: the PD of (13) with the horizontal gains on each
        quadrotor's height above the load relative to the team's mean, (..., n, 1); zero for n = 1."""
        gains = self.gains
        height = L * direction_error  # e3ᵀ(P_i − P_i^d) − e3ᵀ(p − p_ref)
        shape_pos = height - xp.mean(height, axis=-2, keepdims=True)
        shape_vel = relative_velocity - xp.mean(relative_velocity, axis=-2, keepdims=True)
        return -gains.kp_h * saturation(shape_pos, gains.sigma_p_h) - gains.kv_h * saturation(shape_vel, gains.sigma_v_h)

    def integral_rate(self, load_position_error: Any) -> Any:
        """ξ̇ = −e_zᵀ(p − p_ref) (E6); shape (...)."""
        xp, (e_p,) = _arrays(load_position_error)
        return -e_p[..., 2]

    def force_from_observation(self, observation: Any, integral: Any = 0.0) -> Any:
        """The forces (..., n, 3) [N] from the team env's observation (..., 6 + 6n | 6 + 9n):
        e_p, e_v, then per quadrotor n_i, w_i (and r_i with the attitude loop, unused here)."""
        k = self.num_quads
        observation = observation if hasattr(observation, "shape") else np.asarray(observation, dtype=np.float64)
        size = observation.shape[-1]
        if size not in (6 + 6 * k, 6 + 9 * k):
            raise ValueError(f"observation must have {6 + 6 * k} or {6 + 9 * k} entries for {k} quadrotors, got {size}")
        per_quad = observation[..., 6:].reshape(observation.shape[:-1] + (k, (size - 6) // k))
        return self.force(observation[..., 0:3], observation[..., 3:6], per_quad[..., 0:3], per_quad[..., 3:6],
                          integral)

    def force_from_state(self, x: Any, target_position: Any = (0.0, 0.0, 0.0),
                         target_velocity: Any = (0.0, 0.0, 0.0), integral: Any = 0.0) -> np.ndarray:
        """The forces (..., n, 3) [N] from the flat state (p, v, P_1…P_n, V_1…V_n[, r_1…r_n])."""
        x = np.asarray(x, dtype=np.float64)
        k = self.num_quads
        p, v = x[..., 0:3], x[..., 3:6]
        P = x[..., 6:6 + 3 * k].reshape(x.shape[:-1] + (k, 3))
        V = x[..., 6 + 3 * k:6 + 6 * k].reshape(x.shape[:-1] + (k, 3))
        d = P - p[..., None, :]
        n = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return self.force(p - np.asarray(target_position, dtype=np.float64),
                          v - np.asarray(target_velocity, dtype=np.float64), n, V - v[..., None, :], integral)


def _arrays(*values: Any) -> tuple[Any, list]:
    """(namespace, arrays): float64 numpy arrays for numbers, lists and numpy arrays; the inputs
    themselves on their own Array API namespace otherwise (torch)."""
    xp = namespace_of(*values)
    if xp is np:
        return np, [np.asarray(v, dtype=np.float64) for v in values]
    dtype, device = next((v.dtype, v.device) for v in values if hasattr(v, "device"))
    return xp, [v if hasattr(v, "device") else xp.asarray(v, dtype=dtype, device=device) for v in values]


def _device(array: Any) -> Any:
    return getattr(array, "device", None) if not isinstance(array, np.ndarray) else None
