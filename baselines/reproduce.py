"""Section VII of the paper, reproduced in simulation with the package's env and reference policy.

``slungload reproduce <study> [--out DIR]`` runs one study (or ``all``) and writes matplotlib PNGs
and a ``metrics.json`` per study under ``DIR/<study>/``:

* ``fig5``: hover at 0.5·e3 m; the load is kicked in x at 8 s, in y at 18 s, the quad in x at 28 s.
* ``fig6``: the square of waypoints, 10 s each; the cable-angle standard deviation against the
  paper's ≈ 3.2°.
* ``fig7``: the integral action under battery drain, against its quasi-static value g(1/η − 1).
* ``circle``: the circle of the companion video.
* ``unknown-mass``: Remark 2 corrected (E8): the load converges while the mass error lies within
  the integral's authority g|m − m̂|/(M + m̂) < σ_i,z and sags to the analytic height beyond it.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np

import slungload_gym  # noqa: F401  (registers the env ids)
from slungload_gym import termination_name
from slungload_gym.analysis import closed_loop_jacobian
from slungload_gym.cli import make_output_dir, output_dir
from slungload_gym.control import PaperGains
from slungload_gym.dynamics import SlungLoadParams, hover_state

from .reference import ReferencePolicy

__all__ = ["Trajectory", "rollout", "STUDIES", "unknown_mass_steady_state", "main"]

HOVER_TARGET = (0.0, 0.0, 0.5)


@dataclass
class Trajectory:
    """Per-step records of one closed-loop episode."""

    time: list[float] = field(default_factory=list)
    state: list[np.ndarray] = field(default_factory=list)
    reference: list[np.ndarray] = field(default_factory=list)
    cable_angles: list[np.ndarray] = field(default_factory=list)
    force: list[np.ndarray] = field(default_factory=list)
    integral: list[float] = field(default_factory=list)
    thrust_efficiency: list[float] = field(default_factory=list)
    tension: list[float] = field(default_factory=list)
    observation: list[np.ndarray] = field(default_factory=list)  # the one each action was chosen on
    reward: list[float] = field(default_factory=list)
    final_observation: np.ndarray | None = None
    termination: str = ""

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.__dict__.items() if isinstance(v, list)}


def rollout(env: gym.Env, policy: ReferencePolicy, *, seed: int = 0, options: dict | None = None,
            max_steps: int | None = None) -> Trajectory:
    """Run one episode of ``policy`` in ``env`` and record what the figures need."""
    base = env.unwrapped
    obs, info = env.reset(seed=seed, options=options)
    traj = Trajectory()
    state, start = None, True
    steps = 0

    def record(info: dict[str, Any], force: np.ndarray, xi: float) -> None:
        traj.time.append(float(info["time"]))
        traj.state.append(np.array(base.state))
        traj.reference.append(np.array(info["reference_position"], dtype=float))
        traj.cable_angles.append(np.array(info["cable_angles"], dtype=float))
        traj.force.append(np.asarray(force, dtype=float))
        traj.integral.append(float(xi))
        traj.thrust_efficiency.append(float(info["thrust_efficiency"]))
        traj.tension.append(float(info["tension"]))

    while max_steps is None or steps < max_steps:
        xi_used = 0.0 if start or state is None else float(np.asarray(state).reshape(-1)[0])  # ξ of this force
        action, state = policy.predict(obs, state=state, episode_start=start)
        force = base.force_from_action(np.clip(action, -1.0, 1.0))
        record(info, force, xi_used)
        traj.observation.append(np.asarray(obs, dtype=float))
        obs, reward, terminated, truncated, info = env.step(action)
        traj.reward.append(float(reward))
        start = False
        steps += 1
        if terminated or truncated:
            traj.termination = termination_name(info["termination"]) if terminated else "time_limit"
            break
    traj.final_observation = np.asarray(obs, dtype=float)
    return traj


def _figure(rows: int, cols: int, size=(11, 7.5)):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, figsize=size, constrained_layout=True)
    return fig, np.atleast_1d(axes).ravel(), plt


def _reference_path(xy: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """The reference's top-view path up to its first return to the start (one period of a circle).

    A periodic reference retraces itself; drawn dashed several times over with shifted dash
    phases it looks solid, so only the first lap is drawn.
    """
    xy = np.asarray(xy, dtype=float)
    scale = max(1.0, float(np.max(np.abs(xy)))) * tol
    dist = np.linalg.norm(xy - xy[0], axis=1)
    left = np.flatnonzero(dist > 1e3 * scale)
    if left.size:
        back = np.flatnonzero(dist[left[0]:] <= scale)
        if back.size:
            return xy[:left[0] + back[0] + 1]
    return xy


def _held_points(xy: np.ndarray) -> np.ndarray:
    """Distinct points where the reference stays put for at least two steps (targets, waypoints)."""
    xy = np.asarray(xy, dtype=float)
    still = np.all(np.abs(np.diff(xy, axis=0)) <= 1e-12, axis=1)
    points = xy[:-1][still]
    if not points.size:
        return points.reshape(0, 2)
    _, first = np.unique(np.round(points, 9), axis=0, return_index=True)
    return points[np.sort(first)]


REFERENCE_STYLE = dict(color="k", ls="--", lw=1.3)


def _standard_panels_figure(traj: Trajectory, title: str, events: list[float] = ()):
    """The paper's four panels: (a) trajectory, (b) load position, (c) cable angles, (d) force.

    Returns ``(fig, plt)``; :func:`_standard_panels` saves it.
    """
    from matplotlib.lines import Line2D

    a = traj.arrays()
    t, x, ref = a["time"], a["state"], a["reference"]
    fig, axes, plt = _figure(2, 2)
    ax = axes[0]
    ax.plot(x[:, 0], x[:, 1], label="load")
    ax.plot(x[:, 6], x[:, 7], alpha=0.6, label="quad")
    path = _reference_path(ref[:, 0:2])
    ax.plot(path[:, 0], path[:, 1], zorder=3, **REFERENCE_STYLE)
    held = _held_points(ref[:, 0:2])  # a fixed target is a single point: mark it
    ax.plot(held[:, 0], held[:, 1], ls="none", marker="+", ms=11, mew=1.6, color="k", zorder=4)
    handles, _ = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], marker="+" if len(held) else None, ms=9, mew=1.4,
                          label="reference" + (" (+: target held)" if len(held) else ""), **REFERENCE_STYLE))
    ax.set(xlabel="x [m]", ylabel="y [m]", title="(a) trajectory, top view")
    ax.axis("equal")
    ax.legend(handles=handles, fontsize=8)
    ax = axes[1]
    for i, name in enumerate("xyz"):
        line, = ax.plot(t, x[:, i], label=f"load {name}")
        ax.plot(t, ref[:, i], "--", color=line.get_color(), lw=1.3)
    handles, _ = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], color="0.35", ls="--", lw=1.3, label="reference (same colour)"))
    ax.set(xlabel="t [s]", ylabel="position [m]", title="(b) load position (dashed: reference)")
    ax.legend(handles=handles, fontsize=8)
    ax = axes[2]
    ax.plot(t, np.degrees(a["cable_angles"][:, 0]), label=r"$\varphi$")
    ax.plot(t, np.degrees(a["cable_angles"][:, 1]), label=r"$\theta$")
    ax.set(xlabel="t [s]", ylabel="angle [deg]", title="(c) cable angles (8)")
    ax.legend(fontsize=8)
    ax = axes[3]
    for i, name in enumerate("xyz"):
        ax.plot(t, a["force"][:, i], label=f"$u_{name}$")
    ax.set(xlabel="t [s]", ylabel="force [N]", title=r"(d) control input $u_{\xi}^{cl}$ (15)")
    ax.legend(fontsize=8)
    for ax in axes[1:]:
        for event in events:
            ax.axvline(event, color="gray", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return fig, plt


def _standard_panels(traj: Trajectory, title: str, path: Path, events: list[float] = ()) -> None:
    """Write :func:`_standard_panels_figure` to ``path``."""
    fig, plt = _standard_panels_figure(traj, title, events)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _swing_deg(traj: Trajectory) -> np.ndarray:
    x = traj.arrays()["state"]
    n = x[:, 6:9] - x[:, 0:3]
    return np.degrees(np.arccos(np.clip(n[:, 2] / np.linalg.norm(n, axis=1), -1.0, 1.0)))


def _envelope_decay_rate(t: np.ndarray, signal: np.ndarray) -> float:
    """Slope of log|peaks| of an oscillation, i.e. its exponential decay rate [1/s]."""
    s = np.abs(signal)
    peaks = [i for i in range(1, len(s) - 1) if s[i] >= s[i - 1] and s[i] > s[i + 1] and s[i] > 1e-6]
    if len(peaks) < 3:
        return float("nan")
    slope = np.polyfit(t[peaks], np.log(s[peaks]), 1)[0]
    return float(slope)


# --------------------------------------------------------------------------------------------
# Studies
# --------------------------------------------------------------------------------------------


def study_fig5(out: Path, kick: float = 0.8) -> dict[str, Any]:
    """Fig. 5: impulse disturbances while hovering at 0.5·e3."""
    impulses = [
        {"time": 8.0, "body": "load", "delta_velocity": (kick, 0.0, 0.0)},
        {"time": 18.0, "body": "load", "delta_velocity": (0.0, kick, 0.0)},
        {"time": 28.0, "body": "quad", "delta_velocity": (kick, 0.0, 0.0)},
    ]
    env = gym.make("slungload_gym/SlungLoad-v1", impulses=impulses, max_episode_steps=2000)
    policy = ReferencePolicy.from_env(env)
    traj = rollout(env, policy, options={"state": hover_state(HOVER_TARGET), "target": HOVER_TARGET})
    a = traj.arrays()
    t, angles = a["time"], a["cable_angles"]
    # Decay of the swing after the x kick on the load, against the linearization's dominant mode.
    window = (t > 9.0) & (t < 18.0)
    measured = _envelope_decay_rate(t[window], angles[window, 1])
    eigs = np.linalg.eigvals(closed_loop_jacobian(SlungLoadParams(), PaperGains()))
    oscillatory = eigs[np.abs(eigs.imag) > 1.0]
    predicted = float(np.max(oscillatory.real))
    metrics = {
        "kick_delta_velocity_m_s": kick,
        "peak_swing_deg_after_each_kick": [float(_swing_deg(traj)[(t >= s) & (t < s + 10)].max()) for s in (8, 18, 28)],
        "final_position_error_m": float(np.linalg.norm(a["state"][-1, 0:3] - a["reference"][-1])),
        "swing_decay_rate_measured_1_s": measured,
        "swing_decay_rate_linearization_1_s": predicted,
        "termination": traj.termination,
    }
    _standard_panels(traj, "Fig. 5 reproduced: impulses on load (x at 8 s, y at 18 s) and quad (x at 28 s)",
                     out / "fig5.png", events=[8, 18, 28])
    env.close()
    return metrics


def study_fig6(out: Path, lag_gains: tuple[float, ...] = (2.5, 5.0)) -> dict[str, Any]:
    """Fig. 6: the square of waypoints; the paper reports a larger cable-angle std of ≈ 3.2°."""
    env = gym.make("slungload_gym/SlungLoadSquare-v1")
    policy = ReferencePolicy.from_env(env)
    traj = rollout(env, policy, seed=0)
    a = traj.arrays()
    angles_deg = np.degrees(a["cable_angles"])
    std = angles_deg.std(axis=0)
    metrics = {
        "cable_angle_std_deg": {"phi": float(std[0]), "theta": float(std[1])},
        "larger_cable_angle_std_deg": float(std.max()),
        "paper_larger_cable_angle_std_deg": 3.2,
        "max_swing_deg": float(_swing_deg(traj).max()),
        "load_position_rmse_m": float(np.sqrt(np.mean(np.sum((a["state"][:, 0:3] - a["reference"]) ** 2, axis=1)))),
        "duration_s": float(a["time"][-1]),
        "termination": traj.termination,
    }
    _standard_panels(traj, "Fig. 6 reproduced: square of side 2.4 m, 10 s per corner", out / "fig6.png",
                     events=list(range(10, 60, 10)))
    env.close()
    # The flight in the paper had an attitude inner loop; the same square with the lag of (21).
    for gain in lag_gains:
        lag_env = gym.make("slungload_gym/SlungLoadSquare-v1", attitude_gain=gain)
        lag_traj = rollout(lag_env, ReferencePolicy.from_env(lag_env), seed=0)
        lag_std = np.degrees(lag_traj.arrays()["cable_angles"]).std(axis=0)
        metrics.setdefault("larger_cable_angle_std_deg_with_attitude_lag", {})[f"{gain:g}"] = float(lag_std.max())
        lag_env.close()
    return metrics


def _fig7_figure(t: np.ndarray, sigma: np.ndarray, quasi_static: np.ndarray, eta: np.ndarray, sigma_bound: float,
                 drain_rate: float):
    """Fig. 7: (a) the integral action against g(1/η − 1), (b) the thrust efficiency; returns (fig, plt)."""
    fig, axes, plt = _figure(1, 2, size=(11, 4.3))
    axes[0].plot(t, sigma, label=r"$\sigma(k_{i,z}\,\xi,\ \sigma_{i,z})$ (simulated)")
    axes[0].plot(t, quasi_static, "--", lw=1.5, label=r"$g\,(1/\eta - 1)$ (quasi-static)")
    axes[0].axhline(sigma_bound, color="gray", ls=":", label=r"$\sigma_{i,z}$ (authority)")
    axes[0].set(xlabel="t [s]", ylabel=r"integral action $\sigma(k_{i,z}\xi)$ [m/s²]",
                title="(a) integral action under battery drain")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, eta)
    axes[1].set(xlabel="t [s]", ylabel=r"thrust efficiency $\eta$ [–]", title=r"(b) thrust efficiency $\eta(t)$")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(rf"Fig. 7 reproduced: hover at {HOVER_TARGET[2]:g} m with the delivered force $\eta u$, "
                 rf"$\eta(t) = e^{{-rt}}$, r = {drain_rate:g} 1/s")
    return fig, plt


def study_fig7(out: Path, drain_rate: float = 5.0e-4, duration: float = 60.0) -> dict[str, Any]:
    """Fig. 7(a): the integral action σ(k_i,z ξ, σ_i,z) grows as the thrust efficiency η falls.

    With the delivered force η·u and the nominal mass exact, the quasi-static balance
    η(M+m)(g + σ) = (M+m)g gives σ = g(1/η − 1), reachable while that stays below σ_i,z.
    """
    steps = int(round(duration / 0.02))
    env = gym.make("slungload_gym/SlungLoad-v1", battery_drain_rate=drain_rate, max_episode_steps=steps)
    policy = ReferencePolicy.from_env(env)
    traj = rollout(env, policy, options={"state": hover_state(HOVER_TARGET), "target": HOVER_TARGET})
    a = traj.arrays()
    gains = policy.controller.gains
    g = policy.controller.gravity
    t, eta = a["time"], a["thrust_efficiency"]
    sigma = gains.sigma_i_z * gains.ki_z * a["integral"] / np.sqrt(gains.sigma_i_z ** 2 + (gains.ki_z * a["integral"]) ** 2)
    quasi_static = g * (1.0 / eta - 1.0)
    late = t > duration / 2
    fig, plt = _fig7_figure(t, sigma, quasi_static, eta, gains.sigma_i_z, drain_rate)
    fig.savefig(out / "fig7.png", dpi=110)
    plt.close(fig)
    metrics = {
        "battery_drain_rate_1_s": drain_rate,
        "final_thrust_efficiency": float(eta[-1]),
        "integral_action_start": float(sigma[0]),
        "integral_action_end": float(sigma[-1]),
        "integral_action_monotone_increase_fraction": float(np.mean(np.diff(sigma) >= -1e-9)),
        "max_abs_gap_to_quasi_static_second_half": float(np.max(np.abs(sigma[late] - quasi_static[late]))),
        "final_height_error_m": float(a["state"][-1, 2] - a["reference"][-1, 2]),
        "termination": traj.termination,
    }
    env.close()
    return metrics


def study_circle(out: Path) -> dict[str, Any]:
    """The circle of the companion video."""
    env = gym.make("slungload_gym/SlungLoadCircle-v1")
    policy = ReferencePolicy.from_env(env)
    traj = rollout(env, policy, seed=0)
    a = traj.arrays()
    error = np.linalg.norm(a["state"][:, 0:3] - a["reference"], axis=1)
    late = a["time"] > a["time"][-1] / 2
    metrics = {
        "load_position_rmse_m": float(np.sqrt(np.mean(error ** 2))),
        "load_position_rmse_second_half_m": float(np.sqrt(np.mean(error[late] ** 2))),
        "cable_angle_std_deg": np.degrees(a["cable_angles"]).std(axis=0).tolist(),
        "max_swing_deg": float(_swing_deg(traj).max()),
        "termination": traj.termination,
    }
    _standard_panels(traj, "Circle (companion video)", out / "circle.png")
    env.close()
    return metrics


def unknown_mass_steady_state(true_mass: float, nominal_mass: float, params: SlungLoadParams = SlungLoadParams(),
                              gains: PaperGains = PaperGains()) -> dict[str, float]:
    """E8's analytic steady state of the load height error under a mass error.

    The vertical balance (M+m)g = (M+m̂)(g + u_z + σ(k_i,z ξ)) needs Δ = g(m − m̂)/(M + m̂) from the
    integral and position terms together. Within the authority |Δ| < σ_i,z the integral supplies it
    all and the error is 0; beyond, the integral saturates at ±σ_i,z (ξ → ±∞) and the position term
    makes up the rest: −k_p,z σ(e_z, σ_p,z) = Δ ∓ σ_i,z.
    """
    delta = params.gravity * (true_mass - nominal_mass) / (params.quad_mass + nominal_mass)
    if abs(delta) < gains.sigma_i_z:
        return {"delta": delta, "within_authority": True, "height_error": 0.0}
    remainder = (delta - math.copysign(gains.sigma_i_z, delta)) / gains.kp_z  # = −σ(e_z, σ_p,z)
    if abs(remainder) >= gains.sigma_p_z:
        return {"delta": delta, "within_authority": False, "height_error": -math.copysign(math.inf, delta)}
    y = -remainder
    height_error = gains.sigma_p_z * y / math.sqrt(gains.sigma_p_z ** 2 - y ** 2)  # σ⁻¹
    return {"delta": delta, "within_authority": False, "height_error": height_error}


def study_unknown_mass(out: Path, duration: float = 120.0,
                       true_masses: tuple[float, ...] = (0.10, 0.145, 0.20, 0.25, 0.30),
                       nominal_mass: float = 0.145) -> dict[str, Any]:
    """Remark 2, corrected (E8): converge within the integral's authority, sag beyond it."""
    steps = int(round(duration / 0.02))
    results = []
    fig, axes, plt = _figure(1, 2, size=(11, 4))
    for m in true_masses:
        env = gym.make("slungload_gym/SlungLoad-v1", load_mass=m,
                       nominal_params=SlungLoadParams(load_mass=nominal_mass), max_episode_steps=steps)
        policy = ReferencePolicy.from_env(env, nominal_load_mass=nominal_mass)
        traj = rollout(env, policy, options={"state": hover_state(HOVER_TARGET), "target": HOVER_TARGET})
        a = traj.arrays()
        e_z = a["state"][:, 2] - a["reference"][:, 2]
        theory = unknown_mass_steady_state(m, nominal_mass, gains=policy.controller.gains)
        results.append({"true_mass_kg": m, "nominal_mass_kg": nominal_mass, "final_height_error_m": float(e_z[-1]),
                        "analytic_height_error_m": theory["height_error"], "mass_error_authority": theory["delta"],
                        "within_authority": theory["within_authority"], "final_integral": float(a["integral"][-1]),
                        "termination": traj.termination})
        axes[0].plot(a["time"], e_z, label=f"m = {m:.3f} kg")
        axes[1].plot(a["time"], a["integral"], label=f"m = {m:.3f} kg")
        if math.isfinite(theory["height_error"]):
            axes[0].axhline(theory["height_error"], ls=":", lw=0.8, color=axes[0].lines[-1].get_color())
        env.close()
    axes[0].set(xlabel="t [s]", ylabel="p_z − p_ref,z [m]", title=f"height error, nominal m̂ = {nominal_mass} kg "
                "(dotted: analytic steady state, E8)")
    axes[1].set(xlabel="t [s]", ylabel="ξ [m·s]", title="integral state ξ (no anti-windup)")
    for ax in axes:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.savefig(out / "unknown_mass.png", dpi=110)
    plt.close(fig)
    return {"cases": results, "integral_authority_m_s2": PaperGains().sigma_i_z}


STUDIES: dict[str, Callable[[Path], dict[str, Any]]] = {
    "fig5": study_fig5,
    "fig6": study_fig6,
    "fig7": study_fig7,
    "circle": study_circle,
    "unknown-mass": study_unknown_mass,
}


def main(argv: list[str] | None = None, prog: str = "slungload reproduce") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("study", choices=[*STUDIES, "all"], help="which study to run")
    parser.add_argument("--out", type=output_dir, default="outputs/reproduce", help="output directory")
    args = parser.parse_args(argv)
    names = list(STUDIES) if args.study == "all" else [args.study]
    for name in names:
        out = make_output_dir(Path(args.out) / name)
        metrics = STUDIES[name](out)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
        print(f"== {name} -> {out}")
        print(json.dumps(metrics, indent=2))
    return 0
