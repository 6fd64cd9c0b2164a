"""The paper's control law (13)–(15), batched over a leading axis.

Errata applied (see ``docs/ERRATA.md``):

* E4: the cable term of (14) enters as ``+M·L·k_θ·n_h``, exactly as printed. The Section VII
  gain ``k_θ = −2`` is stable only with that sign; the analysis of (18)–(19), (26)–(27) reads
  ``−k_θ`` in its place.
* E6: the integral is negative feedback, ``ξ̇ = −e_zᵀ(p − p_ref)``, with ``+(M+m)·σ(k_i,z ξ, σ_i,z)``
  as printed in (15). ξ grows while the load sits low.

The horizontal channels of (14) feed back the *quad* position and velocity, the vertical
channel the *load*'s. Both come from the observation: ``P − p_ref = e_p + L̂·n`` and
``V − v_ref = e_v + (V − v)``, with L̂ the controller's nominal cable length.

:meth:`PaperController.force` and :meth:`PaperController.integral_rate` are written once over
an Array API namespace: numbers, lists and numpy arrays run on numpy (float64), any other array
(torch tensors, through ``array_api_compat``) on its own namespace, dtype and device, and keeps
its autograd graph (the differentiable trainer of ``slungload_train.apg`` uses the same law).
:func:`controller_force` and :func:`controller_integral_rate` feed the law straight from an
environment's observations (the layout of :mod:`slungload_gym.observation`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ._ops import namespace_of
from ._validate import number as _number
from .dynamics import SlungLoadParams, saturation
from .observation import OBSERVATION_SLICES

__all__ = ["PaperGains", "PaperController", "controller_force", "controller_integral_rate"]


def _arrays(*values: Any) -> tuple[Any, list]:
    """(namespace, arrays): numpy and float64 arrays for numbers, lists and numpy arrays; the
    inputs themselves and their Array API namespace when any is another array type (torch)."""
    xp = namespace_of(*values)
    if xp is np:
        return np, [np.asarray(v, dtype=np.float64) for v in values]
    return xp, list(values)


@dataclass(frozen=True)
class PaperGains:
    """Gains and saturations of (13)–(15); the defaults are Section VII's."""

    kp_h: float = 3.5  # k_p,x = k_p,y [1/s²]
    kv_h: float = 5.5  # k_v,x = k_v,y [1/s]
    sigma_p_h: float = 0.5  # σ_p,x = σ_p,y [m]
    sigma_v_h: float = 0.5  # σ_v,x = σ_v,y [m/s]
    kp_z: float = 1.0  # k_p,z [1/s²]
    kv_z: float = 1.2  # k_v,z [1/s]
    sigma_p_z: float = 0.5  # σ_p,z [m]
    sigma_v_z: float = 0.5  # σ_v,z [m/s]
    ki_z: float = 0.25  # k_i,z [1/s³]
    sigma_i_z: float = 0.5  # σ_i,z [m/s²]
    k_theta: float = -2.0  # k_θ, cable-angle gain of (14) [1/s²], sign as printed (E4)

    def __post_init__(self) -> None:
        for field in fields(self):
            number = _number(getattr(self, field.name), f"PaperGains.{field.name}",
                             positive=field.name != "k_theta")
            object.__setattr__(self, field.name, number)

    @property
    def horizontal_authority(self) -> float:
        """sup |u_h| of (13) for x and y, k_p σ_p + k_v σ_v [m/s²]."""
        return self.kp_h * self.sigma_p_h + self.kv_h * self.sigma_v_h

    @property
    def vertical_authority(self) -> float:
        """sup |u_z| of (13) for z [m/s²]."""
        return self.kp_z * self.sigma_p_z + self.kv_z * self.sigma_v_z

    def force_bounds(self, nominal: SlungLoadParams) -> tuple[np.ndarray, np.ndarray]:
        """Per-axis (low, high) bounds of the force (14)–(15) over all states [N].

        The bounds are suprema: |n_h| ≤ 1 and σ(·) < σ̄, so the law's output lies strictly inside.
        """
        M, total, L, g = nominal.quad_mass, nominal.total_mass, nominal.cable_length, nominal.gravity
        h = M * (self.horizontal_authority + L * abs(self.k_theta))
        vz = self.vertical_authority + self.sigma_i_z
        low = np.array([-h, -h, total * (g - vz)])
        high = np.array([h, h, total * (g + vz)])
        return low, high


class PaperController:
    """The law (14)–(15) for nominal parameters, over a leading batch axis.

    Args:
        gains: the gains of (13)–(15).
        nominal: the parameters the controller *believes* (M̂, m̂, L̂, g). They may differ from
            the simulator's true parameters; a nominal load mass of 0 is Remark 2's unknown mass.
            ``nominal_load_mass`` overrides ``nominal.load_mass`` and may be 0.
        anti_windup: if True, ξ stops integrating while the integral term is saturated
            (|k_i,z ξ| ≥ ``anti_windup_level``·σ̄_i,z) and the error would push it further. Off
            by default, as in the paper: then ξ grows without bound whenever the mass error is
            beyond the integral's authority g|m − m̂|/(M + m̂) ≥ σ_i,z (E8).
        anti_windup_level: the fraction of σ_i,z at which anti-windup clamps.
    """

    def __init__(self, gains: PaperGains = PaperGains(), nominal: SlungLoadParams = SlungLoadParams(),
                 *, nominal_load_mass: float | None = None, anti_windup: bool = False,
                 anti_windup_level: float = 0.99) -> None:
        self.gains = gains
        self.nominal = nominal
        self.quad_mass = nominal.quad_mass
        self.load_mass = nominal.load_mass if nominal_load_mass is None else float(nominal_load_mass)
        if not math.isfinite(self.load_mass) or self.load_mass < 0.0:
            raise ValueError(f"nominal_load_mass must be finite and ≥ 0, got {nominal_load_mass!r}")
        self.cable_length = nominal.cable_length
        self.gravity = nominal.gravity
        self.anti_windup = bool(anti_windup)
        if not 0.0 < anti_windup_level <= 1.0:
            raise ValueError(f"anti_windup_level must lie in (0, 1], got {anti_windup_level!r}")
        self.anti_windup_level = float(anti_windup_level)

    @property
    def total_mass(self) -> float:
        return self.quad_mass + self.load_mass

    def force_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) per axis of everything this controller can output [N]."""
        nominal = SlungLoadParams(self.quad_mass, max(self.load_mass, 1e-12), self.cable_length, self.gravity)
        return self.gains.force_bounds(nominal)

    def force(self, load_position_error: Any, load_velocity_error: Any, cable_direction: Any,
              relative_velocity: Any, integral: Any = 0.0) -> np.ndarray:
        """u_ξ^cl of (15) from observable quantities; shape (..., 3) [N].

        Args:
            load_position_error: p − p_ref, (..., 3) [m].
            load_velocity_error: v − v_ref, (..., 3) [m/s].
            cable_direction: n = (P − p)/L, (..., 3).
            relative_velocity: V − v, (..., 3) [m/s].
            integral: ξ, (...) [m·s].
        """
        gains = self.gains
        xp, (e_p, e_v, n, w, xi) = _arrays(load_position_error, load_velocity_error, cable_direction,
                                            relative_velocity, integral)
        # Horizontal channels feed back the quad: P − p_ref = e_p + L̂ n, V − v_ref = e_v + (V − v).
        quad_pos = e_p[..., :2] + self.cable_length * n[..., :2]
        quad_vel = e_v[..., :2] + w[..., :2]
        u_h = -gains.kp_h * saturation(quad_pos, gains.sigma_p_h) - gains.kv_h * saturation(quad_vel, gains.sigma_v_h)
        horizontal = self.quad_mass * (u_h + self.cable_length * gains.k_theta * n[..., :2])  # (14), E4
        u_z = -gains.kp_z * saturation(e_p[..., 2], gains.sigma_p_z) - gains.kv_z * saturation(e_v[..., 2], gains.sigma_v_z)
        vertical = self.total_mass * (self.gravity + u_z + saturation(gains.ki_z * xi, gains.sigma_i_z))  # (14)+(15)
        return xp.concat([horizontal, vertical[..., None]], axis=-1)

    def integral_rate(self, load_position_error: Any, integral: Any = 0.0) -> np.ndarray:
        """ξ̇ = −(p_z − p_ref,z) (E6), with the optional anti-windup clamp; shape (...)."""
        xp, (e_p, xi) = _arrays(load_position_error, integral)
        rate = -e_p[..., 2]
        if self.anti_windup:
            limit = self.anti_windup_level * self.gains.sigma_i_z
            xi = xi if hasattr(xi, "shape") else xp.zeros_like(rate) + xi  # a number ξ on another namespace
            saturated = xp.abs(self.gains.ki_z * xi) >= limit
            rate = xp.where(saturated & (xp.sign(rate) == xp.sign(xi)), xp.zeros_like(rate), rate)
        return rate

    def force_from_state(self, x: Any, target_position: Any = (0.0, 0.0, 0.0),
                         target_velocity: Any = (0.0, 0.0, 0.0), integral: Any = 0.0) -> np.ndarray:
        """u_ξ^cl of (15) from a physical state x = (p, v, P, V[, r]) (..., 12 or 15) [N]."""
        x = np.asarray(x, dtype=np.float64)
        d = x[..., 6:9] - x[..., 0:3]
        n = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return self.force(x[..., 0:3] - np.asarray(target_position, dtype=np.float64),
                          x[..., 3:6] - np.asarray(target_velocity, dtype=np.float64),
                          n, x[..., 9:12] - x[..., 3:6], integral)


def controller_force(controller: PaperController, observation: Any, integral: Any) -> np.ndarray:
    """The paper's force (15) [N] from observations (..., 12|15) and ξ (...): the observation is
    enough for the law, given the controller's nominal parameters."""
    obs = np.asarray(observation, dtype=np.float64)
    s = OBSERVATION_SLICES
    return controller.force(obs[..., s["position_error"]], obs[..., s["velocity_error"]],
                            obs[..., s["cable_direction"]], obs[..., s["relative_velocity"]], integral)


def controller_integral_rate(controller: PaperController, observation: Any, integral: Any) -> np.ndarray:
    """ξ̇ of (15) (E6: −e_z) from observations (..., 12|15)."""
    obs = np.asarray(observation, dtype=np.float64)
    return controller.integral_rate(obs[..., OBSERVATION_SLICES["position_error"]], integral)
