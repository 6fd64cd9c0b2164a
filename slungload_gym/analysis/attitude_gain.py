"""The critical attitude gain (Section VI, Theorem 3, (26)–(27) with E7): the stable k̄ window
of the continuous loop, and the whole stable k̄ set of the sampled loop an environment runs."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.polynomial import Polynomial

from .. import dynamics
from ..control import PaperController, PaperGains
from ..dynamics import SlungLoadParams
from .linearization import (
    attitude_gain_pencil,
    central_jacobian,
    chain_polynomials,
    check_attitude_gain,
    closed_loop_equilibrium_integral,
    closed_loop_jacobian,
    make_controller,
)
from .routh import hurwitz_determinants, is_hurwitz

__all__ = ["AttitudeGainWindow", "necessary_attitude_gain", "critical_attitude_gain", "sampled_data_jacobian", "SampledAttitudeGainSet", "sampled_spectral_radius", "default_sampled_scan_range", "sampled_attitude_gain_set", "sampled_critical_attitude_gain"]

# ---------------------------------------------------------------------------------------------
# The critical attitude gain (Section VI, Theorem 3, (26)–(27) with E7)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AttitudeGainWindow:
    """The set of attitude gains k̄ > 0 for which the closed loop with lag (21) is stable.

    Attributes:
        intervals: the stable set as disjoint open intervals (lo, hi), hi may be ``math.inf``.
            Empty when no k̄ > 0 stabilizes (or when the z chain is unstable).
        lower: inf of the stable set (``math.inf`` when it is empty).
        upper: sup of the stable set (``math.inf`` when unbounded, or when empty).
        z_chain_stable: whether (17) is Hurwitz (k_i,z < k_p,z k_v,z); it does not depend on k̄.
        horizontal_intervals: the stable set of the horizontal chains alone.
        necessary_lower: the corrected (27), (k_p,h − k_θ)/k_v,h: necessary, not sufficient.
    """

    lower: float
    upper: float
    intervals: tuple[tuple[float, float], ...] = ()
    z_chain_stable: bool = True
    horizontal_intervals: tuple[tuple[float, float], ...] = ()
    necessary_lower: float = 0.0

    @property
    def is_empty(self) -> bool:
        return not self.intervals

    def contains(self, attitude_gain: float) -> bool:
        """Whether k̄ lies in the stable set (open intervals)."""
        return any(lo < attitude_gain < hi for lo, hi in self.intervals)

    def as_dict(self) -> dict[str, Any]:
        def num(v: float) -> float | str:
            return v if math.isfinite(v) else "inf"
        return {
            "lower": num(self.lower), "upper": num(self.upper),
            "intervals": [[num(a), num(b)] for a, b in self.intervals],
            "horizontal_intervals": [[num(a), num(b)] for a, b in self.horizontal_intervals],
            "z_chain_stable": self.z_chain_stable, "necessary_lower": num(self.necessary_lower),
        }


def necessary_attitude_gain(gains: PaperGains = PaperGains()) -> float:
    """(27) with bars restored and the (14) sign (E4, E7): k̄ > (k_p,h − k_θ)/k_v,h, from Δ_2 > 0."""
    return (gains.kp_h - gains.k_theta) / gains.kv_h


def _stable_set_from_pencil(alpha: np.ndarray, beta: np.ndarray, k_max: float) -> list[tuple[float, float]]:
    """Stable k̄ > 0 for c(k̄) = α + k̄ β, from the real roots of the coefficients and Δ_k in k̄."""
    coeffs = [Polynomial([a, b]) for a, b in zip(alpha, beta)]
    candidates = list(coeffs[1:]) + hurwitz_determinants(coeffs)
    breakpoints = set()
    for poly in candidates:
        poly = poly.trim(tol=1e-14 * max(1.0, float(np.max(np.abs(poly.coef)))))
        if poly.degree() < 1:
            continue
        for root in poly.roots():
            if abs(root.imag) <= 1e-9 * max(1.0, abs(root.real)) and root.real > 0.0:
                breakpoints.add(float(root.real))
    edges = [0.0] + sorted(breakpoints) + [math.inf]
    stable: list[tuple[float, float]] = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        if hi - lo <= 1e-12 * max(1.0, lo):
            # A sliver below the roots' resolution (a double root found as two): it joins the
            # stable interval before it, so that a stable set is not cut in two touching parts.
            if stable and stable[-1][1] == lo:
                stable[-1] = (stable[-1][0], hi)
            continue
        sample = max(k_max, 2.0 * lo, lo + 1.0) if math.isinf(hi) else 0.5 * (lo + hi)
        if np.all(np.roots(alpha + sample * beta).real < 0.0):
            if stable and stable[-1][1] == lo:
                stable[-1] = (stable[-1][0], hi)
            else:
                stable.append((lo, hi))
    return stable


def _intersect(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out = []
    for lo1, hi1 in a:
        for lo2, hi2 in b:
            lo, hi = max(lo1, lo2), min(hi1, hi2)
            if lo < hi:
                out.append((lo, hi))
    return sorted(out)


def critical_attitude_gain(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(), *,
                           k_max: float = 1e3, nominal: SlungLoadParams | None = None,
                           controller: PaperController | None = None) -> AttitudeGainWindow:
    """The exact stable set of attitude gains k̄ > 0 (E7: from the quintic, not from (27)).

    The horizontal chains are exactly affine in k̄ (:func:`attitude_gain_pencil`), so each
    coefficient and each Hurwitz determinant Δ_k is a polynomial in k̄; its positive real roots
    are the only points where stability can change. Each interval between them is classified by
    the roots of the chain polynomial at its midpoint (the unbounded tail at max(k_max, 2·last)).
    The result is then checked on the full Jacobian's eigenvalues at every interval's sample.
    """
    if not (math.isfinite(k_max) and k_max > 0.0):
        raise ValueError(f"k_max must be finite and positive, got {k_max!r}")
    controller = make_controller(params, gains, nominal, controller)
    pencil = attitude_gain_pencil(params, controller.gains, controller=controller)
    horizontal = _intersect(_stable_set_from_pencil(*pencil["x"], k_max), _stable_set_from_pencil(*pencil["y"], k_max))
    z_poly = chain_polynomials(params, controller.gains, controller=controller)["z"]
    z_stable = is_hurwitz(z_poly)
    intervals = horizontal if z_stable else []
    for lo, hi in intervals:  # independent check on the full 13×13 Jacobian
        sample = max(k_max, 2.0 * lo, lo + 1.0) if math.isinf(hi) else 0.5 * (lo + hi)
        lam = np.linalg.eigvals(closed_loop_jacobian(params, controller.gains, sample, controller=controller))
        if not np.all(lam.real < 0.0):
            raise RuntimeError(f"inconsistent stability at k̄ = {sample}: max Re λ = {lam.real.max():.3e}")
    lower = intervals[0][0] if intervals else math.inf
    upper = intervals[-1][1] if intervals else math.inf
    return AttitudeGainWindow(lower=lower, upper=upper, intervals=tuple(intervals), z_chain_stable=z_stable,
                              horizontal_intervals=tuple(horizontal),
                              necessary_lower=necessary_attitude_gain(controller.gains))


# ---------------------------------------------------------------------------------------------
# Sampled-data closed loop (what an environment stepping at dt with a held force sees)
# ---------------------------------------------------------------------------------------------


def sampled_data_jacobian(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(),
                          attitude_gain: Any = None, *, dt: float = 0.02, substeps: int = dynamics.DEFAULT_SUBSTEPS,
                          controller: PaperController | None = None) -> np.ndarray:
    """Jacobian of the one-step map w_k → w_{k+1} at the equilibrium, same state order as A.

    One step: the force u(x_k, ξ_k) is held over dt (zero-order hold) while
    ``dynamics.integrate`` advances x (``substeps`` RK4 steps, then the projection), and
    ξ_{k+1} = ξ_k + dt·ξ̇_k (forward Euler). The hold acts like a delay of about dt/2, so the
    sampled loop's critical attitude gain is above the continuous one by O(dt).
    """
    k = check_attitude_gain(attitude_gain)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and positive, got {dt!r}")
    controller = make_controller(params, gains, None, controller)
    n_z = dynamics.MINIMAL_DIM + (0 if k is None else 2)
    w_star = np.zeros(n_z + 1)
    w_star[-1] = closed_loop_equilibrium_integral(params, controller)

    def step(w: np.ndarray) -> np.ndarray:
        z, xi = w[..., :-1], w[..., -1]
        x = dynamics.z_to_x(z, params)
        u = controller.force_from_state(x, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), xi)
        xi_next = xi + dt * np.asarray(controller.integral_rate(x[..., 0:3], xi), dtype=np.float64)
        x_next = dynamics.integrate(x, u, dt, params, substeps=substeps, attitude_gain=k)
        return np.concatenate([dynamics.x_to_z(x_next, params), xi_next[..., None]], axis=-1)

    return central_jacobian(step, w_star)


# RK4's stability interval on the negative real axis: |R(z)| ≤ 1 for z ∈ [−2.7853, 0] with
# R(z) = 1 + z + z²/2 + z³/6 + z⁴/24. The thrust direction r relaxes at rate k̄ in (21), so
# the sampled loop's r modes grow once k̄·dt/substeps exceeds it.
RK4_REAL_STABILITY_LIMIT = 2.785293563405282


@dataclass(frozen=True)
class SampledAttitudeGainSet:
    """The set of attitude gains k̄ for which the sampled loop is stable (spectral radius < 1).

    Found by :func:`sampled_attitude_gain_set` over a finite scan, so it says nothing outside
    ``scan_range``: the first interval's lower end equals ``scan_range[0]`` only if the loop is
    stable there already (``stable_at_scan_start``), and the last interval's upper end equals
    ``scan_range[1]`` only if it is still stable at the end of the scan (``stable_at_scan_end``);
    every other end is a computed crossing of spectral radius 1.

    Attributes:
        intervals: the stable set as disjoint open intervals (lo, hi), increasing.
        scan_range: the scanned k̄ range [1/s].
        num: number of log-spaced scan points.
        dt: control period [s]; substeps: RK4 steps per period.
        stable_at_scan_start, stable_at_scan_end: whether the loop is stable at the scan's ends.
    """

    intervals: tuple[tuple[float, float], ...]
    scan_range: tuple[float, float]
    num: int
    dt: float
    substeps: int
    stable_at_scan_start: bool = False
    stable_at_scan_end: bool = False

    @property
    def is_empty(self) -> bool:
        return not self.intervals

    @property
    def lower(self) -> float:
        """inf of the stable set (``math.inf`` when empty)."""
        return self.intervals[0][0] if self.intervals else math.inf

    @property
    def upper(self) -> float:
        """sup of the stable set within the scan (``math.inf`` when empty)."""
        return self.intervals[-1][1] if self.intervals else math.inf

    def contains(self, attitude_gain: float) -> bool:
        """Whether k̄ lies in the stable set (open intervals)."""
        return any(lo < attitude_gain < hi for lo, hi in self.intervals)

    def as_dict(self) -> dict[str, Any]:
        return {
            "intervals": [[a, b] for a, b in self.intervals],
            "scan_range": list(self.scan_range), "num": self.num, "dt": self.dt, "substeps": self.substeps,
            "stable_at_scan_start": self.stable_at_scan_start, "stable_at_scan_end": self.stable_at_scan_end,
        }


def sampled_spectral_radius(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(),
                            attitude_gain: Any = None, *, dt: float = 0.02,
                            substeps: int = dynamics.DEFAULT_SUBSTEPS, nominal: SlungLoadParams | None = None,
                            controller: PaperController | None = None) -> float:
    """max |μ| over the eigenvalues μ of :func:`sampled_data_jacobian` (< 1: the sampled loop is stable)."""
    controller = make_controller(params, gains, nominal, controller)
    jac = sampled_data_jacobian(params, gains, attitude_gain, dt=dt, substeps=substeps, controller=controller)
    return float(np.max(np.abs(np.linalg.eigvals(jac))))


def default_sampled_scan_range(dt: float = 0.02, substeps: int = dynamics.DEFAULT_SUBSTEPS) -> tuple[float, float]:
    """(0.01, 2·2.785·substeps/dt) s⁻¹: up to twice the gain where RK4 stops resolving the r modes.

    Beyond k̄ = 2.785·substeps/dt the RK4 amplification of the r modes, ≈ R(−k̄ dt/substeps)^substeps,
    exceeds 1 and grows monotonically with k̄, so no stable interval lies above the scan.
    """
    return 0.01, 2.0 * RK4_REAL_STABILITY_LIMIT * int(substeps) / float(dt)


def _negative_set_by_scan(margin, lo: float, hi: float, num: int,
                          xtol: float) -> tuple[tuple[tuple[float, float], ...], bool, bool]:
    """Open intervals of [lo, hi] where the continuous function ``margin`` is negative.

    Scan on ``num`` log-spaced points; brentq on every sign change (relative tolerance ``xtol``);
    near-tangencies inside one cell (a parabola in log k through three neighbours whose vertex lies
    within a cell and has the opposite sign) are checked with ``minimize_scalar`` and, if the
    extremum does cross zero, both crossings are bracketed. Returns (intervals, margin(lo) < 0,
    margin(hi) < 0).
    """
    from scipy.optimize import brentq, minimize_scalar

    eps = 4 * np.finfo(float).eps

    def root(a: float, b: float) -> float:
        return float(brentq(margin, a, b, xtol=xtol * a, rtol=eps))

    ks = np.geomspace(lo, hi, num)
    ms = np.array([margin(float(k)) for k in ks])
    crossings: list[float] = []
    for i in range(len(ks) - 1):
        if (ms[i] < 0.0) != (ms[i + 1] < 0.0):
            crossings.append(root(ks[i], ks[i + 1]))
    logs = np.log(ks)
    for i in range(1, len(ks) - 1):
        a, b, c = ms[i - 1:i + 2]
        if (a < 0.0) != (b < 0.0) or (b < 0.0) != (c < 0.0):
            continue  # a sign change, already bracketed
        # Parabola through the three points in x = log k̄ (the grid is uniform there).
        h = logs[i + 1] - logs[i]
        curv = (a - 2.0 * b + c) / (h * h)
        slope = (c - a) / (2.0 * h)
        if curv == 0.0 or (b > 0.0) != (curv > 0.0):
            continue  # not an extremum pointing towards zero
        offset = -slope / curv
        vertex = b - 0.5 * slope * slope / curv
        if abs(offset) > h or (vertex < 0.0) == (b < 0.0):
            continue
        sign = 1.0 if b > 0.0 else -1.0
        res = minimize_scalar(lambda x: sign * margin(math.exp(x)), bounds=(logs[i - 1], logs[i + 1]),
                              method="bounded", options={"xatol": 1e-9})
        k_ext, m_ext = math.exp(res.x), sign * res.fun
        if (m_ext < 0.0) != (b < 0.0):
            for left, right in ((ks[i - 1], k_ext), (k_ext, ks[i + 1])):
                crossings.append(root(left, right))
    edges = [lo]
    for k in sorted(crossings):  # the same dip may be seen from two neighbouring cells
        if k - edges[-1] > 10.0 * xtol * edges[-1]:
            edges.append(k)
    edges.append(hi)
    intervals: list[tuple[float, float]] = []
    for a, b in zip(edges[:-1], edges[1:]):
        mid = math.sqrt(a * b)
        if margin(mid) < 0.0:
            if intervals and intervals[-1][1] == a:
                intervals[-1] = (intervals[-1][0], b)
            else:
                intervals.append((a, b))
    return tuple(intervals), bool(ms[0] < 0.0), bool(ms[-1] < 0.0)


def sampled_attitude_gain_set(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(), *,
                              dt: float = 0.02, substeps: int = dynamics.DEFAULT_SUBSTEPS,
                              k_range: tuple[float, float] | None = None, num: int = 400, xtol: float = 1e-10,
                              nominal: SlungLoadParams | None = None,
                              controller: PaperController | None = None) -> SampledAttitudeGainSet:
    """Every interval of k̄ on which the sampled loop (force held over dt) is stable.

    The margin ρ(k̄) − 1, ρ the spectral radius of :func:`sampled_data_jacobian`, is evaluated on
    ``num`` log-spaced points of ``k_range`` (default :func:`default_sampled_scan_range`, i.e.
    [0.01, 835] s⁻¹ at dt = 0.02 s and 3 substeps). Every sign change between neighbours is then
    located by ``scipy.optimize.brentq`` (ρ is continuous in k̄). A pair of crossings inside one
    cell would leave no sign change; to catch a near-tangency, wherever a parabola (in log k̄)
    through three neighbours has its vertex in the cell with the sign opposite to the middle
    point, the extremum is located by ``minimize_scalar`` and, if it does cross, both crossings
    are bracketed. Narrower features than that are below the scan's resolution. ``xtol`` is the
    relative tolerance of each edge.
    """
    if not (math.isfinite(dt) and dt > 0.0) or int(substeps) < 1:
        raise ValueError(f"dt must be positive and substeps ≥ 1, got {dt!r}, {substeps!r}")
    lo, hi = default_sampled_scan_range(dt, substeps) if k_range is None else map(float, k_range)
    if not (0.0 < lo < hi and math.isfinite(hi)) or int(num) < 3:
        raise ValueError(f"k_range must satisfy 0 < lo < hi < ∞ and num ≥ 3, got {k_range!r}, {num!r}")
    controller = make_controller(params, gains, nominal, controller)

    def margin(k: float) -> float:
        return sampled_spectral_radius(params, controller.gains, k, dt=dt, substeps=substeps,
                                       controller=controller) - 1.0

    intervals, at_start, at_end = _negative_set_by_scan(margin, lo, hi, int(num), xtol)
    return SampledAttitudeGainSet(intervals=intervals, scan_range=(lo, hi), num=int(num), dt=float(dt),
                                  substeps=int(substeps), stable_at_scan_start=at_start, stable_at_scan_end=at_end)


def sampled_critical_attitude_gain(params: SlungLoadParams = SlungLoadParams(), gains: PaperGains = PaperGains(),
                                   *, dt: float = 0.02, substeps: int = dynamics.DEFAULT_SUBSTEPS,
                                   xtol: float = 1e-8) -> float:
    """The lower edge of the sampled loop's stable set only: ``sampled_attitude_gain_set(...).lower``.

    The set may be bounded above, or have several intervals (k_θ = +2: k̄ ∈ (0.93, 2.95)); use
    :func:`sampled_attitude_gain_set` for all of it. Raises ValueError if the set is empty.
    """
    stable = sampled_attitude_gain_set(params, gains, dt=dt, substeps=substeps, xtol=xtol)
    if stable.is_empty:
        lo, hi = stable.scan_range
        raise ValueError(f"the sampled loop (dt = {dt}) is not stable for any k̄ in [{lo:g}, {hi:g}]")
    return stable.lower


