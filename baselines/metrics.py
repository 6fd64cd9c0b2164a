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

__all__ = ["EpisodeMetrics", "EpisodeRecorder", "episode_metrics", "summarize", "METRIC_NAMES", "SETTLE_RADIUS"]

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


def episode_metrics(position_errors: np.ndarray, nz: np.ndarray, forces: np.ndarray, rewards: np.ndarray, *,
                    dt: float, hover_force: float, success_threshold: float, terminated: bool,
                    termination: str | int = "", settle_radius: float = SETTLE_RADIUS) -> EpisodeMetrics:
    """The metrics of one episode from its recorded arrays (the definitions above, in one place).

    ``position_errors`` (T + 1, 3): e_p of every observation, the final one included; ``nz``
    (T + 1,): the cable direction's z component of the same observations; ``forces`` (T, 3): the
    commanded forces [N]; ``rewards`` (T,). Both :class:`EpisodeRecorder` and the batched
    evaluator (:func:`baselines.evaluate.evaluate_scenario_batched`) call this function, so the
    two give identical numbers for identical trajectories.
    """
    if dt <= 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    e_p = np.ascontiguousarray(position_errors, dtype=np.float64).reshape(-1, 3)
    errors = np.sqrt(np.sum(e_p * e_p, axis=1))
    swing = np.degrees(np.arccos(np.clip(np.ascontiguousarray(nz, dtype=np.float64).reshape(-1), -1.0, 1.0)))
    forces = np.ascontiguousarray(forces, dtype=np.float64).reshape(-1, 3)
    rewards = np.ascontiguousarray(rewards, dtype=np.float64).reshape(-1)
    hover = np.array([0.0, 0.0, float(hover_force)])
    steps = rewards.size
    if forces.shape[0] != steps or errors.size != steps + 1 or swing.size != steps + 1:
        raise ValueError(f"episode arrays disagree: {errors.size} observations, {forces.shape[0]} forces, "
                         f"{steps} rewards (expected T + 1, T, T)")
    last = max(1, int(round(1.0 / dt)))
    final_error = float(np.mean(errors[-last:]))
    outside = np.flatnonzero(errors >= settle_radius)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == errors.size - 1:
        settling = steps * dt  # never settled: censored at the episode duration
    else:
        settling = float((outside[-1] + 1) * dt)
    if steps:
        effort = float(np.mean(np.sum((forces - hover) ** 2, axis=1)))
        mean_force = float(np.mean(np.sqrt(np.sum(forces * forces, axis=1))))
    else:
        effort = mean_force = 0.0
    success = float((not terminated) and final_error < success_threshold)
    metrics = EpisodeMetrics(
        rmse=float(np.sqrt(np.mean(errors ** 2))), final_error=final_error,
        max_swing_deg=float(np.max(swing)), rms_swing_deg=float(np.sqrt(np.mean(swing ** 2))),
        settling_time=settling, effort=effort, mean_force=mean_force, success=success,
        episode_return=float(np.sum(rewards)), length=steps, terminated=float(bool(terminated)),
        termination=termination_name(termination))
    for name in METRIC_NAMES:
        value = getattr(metrics, name)
        if not math.isfinite(value):
            raise FloatingPointError(f"metric {name} is not finite ({value}); the episode data has NaN/inf")
    return metrics


class EpisodeRecorder:
    """Collects per-step quantities of one episode and turns them into :class:`EpisodeMetrics`.

    ``record(obs_before, force, reward)`` once per step: ``obs_before`` is the observation the
    action was chosen on (its first 12 entries are e_p, e_v, n, w), ``force`` the commanded force [N].
    ``finish(final_obs, ...)`` adds the last observation and computes the metrics
    (:func:`episode_metrics`).
    """

    def __init__(self, dt: float, hover_force: float, success_threshold: float,
                 settle_radius: float = SETTLE_RADIUS) -> None:
        if dt <= 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.dt = float(dt)
        self.hover_force = float(hover_force)
        self.success_threshold = float(success_threshold)
        self.settle_radius = float(settle_radius)
        self._errors: list[np.ndarray] = []
        self._nz: list[float] = []
        self._forces: list[np.ndarray] = []
        self._rewards: list[float] = []

    def _add_obs(self, obs: np.ndarray) -> None:
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)
        self._errors.append(obs[0:3].copy())
        self._nz.append(float(obs[8]))

    def record(self, obs_before: np.ndarray, force: Sequence[float], reward: float) -> None:
        self._add_obs(obs_before)
        self._forces.append(np.asarray(force, dtype=np.float64).reshape(3))
        self._rewards.append(float(reward))

    def finish(self, final_obs: np.ndarray, terminated: bool, termination: str | int = "") -> EpisodeMetrics:
        self._add_obs(final_obs)
        return episode_metrics(np.asarray(self._errors).reshape(-1, 3), np.asarray(self._nz),
                               np.asarray(self._forces).reshape(-1, 3), np.asarray(self._rewards),
                               dt=self.dt, hover_force=self.hover_force, success_threshold=self.success_threshold,
                               terminated=terminated, termination=termination, settle_radius=self.settle_radius)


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
