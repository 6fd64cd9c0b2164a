"""Per-episode evaluation metrics, computed from what the evaluator records at every step.

Definitions (one value per episode; the evaluator aggregates mean ± std over episodes):

* ``rmse`` [m] — sqrt(mean_t ‖e_p(t)‖²), e_p = p − p_ref the load-position error of the
  observation, over every step of the episode (transient included).
* ``final_error`` [m] — mean ‖e_p‖ over the last second of the episode (or the whole episode if shorter).
* ``max_swing_deg`` / ``rms_swing_deg`` [deg] — max and RMS over steps of the cable angle from the
  vertical, arccos(n_z).
* ``settling_time`` [s] — the earliest time t_s such that ‖e_p(t)‖ < ``settle_radius`` (0.1 m)
  for every recorded t ≥ t_s up to the episode end. An episode that never settles (or ends
  outside the radius) gets its full duration: the value is then right-censored, never NaN.
* ``effort`` [N²] — mean_t ‖u(t) − u_hover‖², u the force commanded to the env (after its clip
  into the force box), u_hover = (M + m_true)·g·e3 the true hover force. ``mean_force`` [N]: mean ‖u‖.
* ``success`` — 1 if the episode was not terminated (truncation at the time limit is fine) and
  ``final_error`` < the scenario's success threshold, else 0.
* ``episode_return`` — sum of the env's rewards. ``length`` — steps. ``terminated`` — 0/1.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Iterable, Sequence

import numpy as np

from slungload_gym import termination_name

__all__ = ["EpisodeMetrics", "EpisodeRecorder", "summarize", "METRIC_NAMES", "SETTLE_RADIUS"]

SETTLE_RADIUS = 0.1


@dataclass(frozen=True)
class EpisodeMetrics:
    rmse: float
    final_error: float
    max_swing_deg: float
    rms_swing_deg: float
    settling_time: float
    effort: float
    mean_force: float
    success: float
    episode_return: float
    length: int
    terminated: float
    termination: str = ""

    def as_dict(self) -> dict:
        return asdict(self)


METRIC_NAMES = ("rmse", "final_error", "max_swing_deg", "rms_swing_deg", "settling_time", "effort",
                "mean_force", "success", "episode_return", "length", "terminated")


class EpisodeRecorder:
    """Collects per-step quantities of one episode and turns them into :class:`EpisodeMetrics`.

    ``record(obs_before, force, reward)`` once per step: ``obs_before`` is the observation the
    action was chosen on (its first 12 entries are e_p, e_v, n, w), ``force`` the commanded force [N].
    ``finish(final_obs, ...)`` adds the last observation and computes the metrics.
    """

    def __init__(self, dt: float, hover_force: float, success_threshold: float,
                 settle_radius: float = SETTLE_RADIUS) -> None:
        if dt <= 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.dt = float(dt)
        self.hover = np.array([0.0, 0.0, float(hover_force)])
        self.success_threshold = float(success_threshold)
        self.settle_radius = float(settle_radius)
        self._errors: list[float] = []
        self._nz: list[float] = []
        self._forces: list[np.ndarray] = []
        self._rewards: list[float] = []

    def _add_obs(self, obs: np.ndarray) -> None:
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)
        self._errors.append(float(np.linalg.norm(obs[0:3])))
        self._nz.append(float(obs[8]))

    def record(self, obs_before: np.ndarray, force: Sequence[float], reward: float) -> None:
        self._add_obs(obs_before)
        self._forces.append(np.asarray(force, dtype=np.float64).reshape(3))
        self._rewards.append(float(reward))

    def finish(self, final_obs: np.ndarray, terminated: bool, termination: str | int = "") -> EpisodeMetrics:
        self._add_obs(final_obs)
        errors = np.asarray(self._errors)
        swing = np.degrees(np.arccos(np.clip(np.asarray(self._nz), -1.0, 1.0)))
        forces = np.asarray(self._forces).reshape(-1, 3)
        steps = len(self._rewards)
        last = max(1, int(round(1.0 / self.dt)))
        final_error = float(np.mean(errors[-last:]))
        outside = np.flatnonzero(errors >= self.settle_radius)
        if outside.size == 0:
            settling = 0.0
        elif outside[-1] == errors.size - 1:
            settling = steps * self.dt  # never settled: censored at the episode duration
        else:
            settling = float((outside[-1] + 1) * self.dt)
        if steps:
            effort = float(np.mean(np.sum((forces - self.hover) ** 2, axis=1)))
            mean_force = float(np.mean(np.linalg.norm(forces, axis=1)))
        else:
            effort = mean_force = 0.0
        success = float((not terminated) and final_error < self.success_threshold)
        metrics = EpisodeMetrics(
            rmse=float(np.sqrt(np.mean(errors ** 2))), final_error=final_error,
            max_swing_deg=float(np.max(swing)), rms_swing_deg=float(np.sqrt(np.mean(swing ** 2))),
            settling_time=settling, effort=effort, mean_force=mean_force, success=success,
            episode_return=float(np.sum(self._rewards)), length=steps, terminated=float(bool(terminated)),
            termination=termination_name(termination))
        for name in METRIC_NAMES:
            value = getattr(metrics, name)
            if not math.isfinite(value):
                raise FloatingPointError(f"metric {name} is not finite ({value}); the episode data has NaN/inf")
        return metrics


def summarize(episodes: Iterable[EpisodeMetrics]) -> dict[str, dict[str, float]]:
    """{metric: {"mean", "std", "min", "max"}} over episodes (population std)."""
    rows = list(episodes)
    if not rows:
        raise ValueError("summarize needs at least one episode")
    out: dict[str, dict[str, float]] = {}
    for name in METRIC_NAMES:
        values = np.array([getattr(r, name) for r in rows], dtype=np.float64)
        out[name] = {"mean": float(values.mean()), "std": float(values.std()),
                     "min": float(values.min()), "max": float(values.max())}
    return out
