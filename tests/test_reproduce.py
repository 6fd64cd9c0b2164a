"""Section VII in simulation against the theory: E8's unknown-mass steady state, the battery-drain
integral, the Fig. 5 swing decay against the linearization, and the reference policy's contract."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import slungload_gym  # noqa: F401
from slungload_baselines import reproduce
from slungload_baselines.reference import ReferencePolicy
from slungload_gym.control import PaperController, PaperGains
from slungload_gym.dynamics import SlungLoadParams, hover_state, saturation

pytest.importorskip("matplotlib")

TARGET = reproduce.HOVER_TARGET


def hover_rollout(duration, **env_kwargs):
    steps = int(round(duration / 0.02))
    nominal_mass = env_kwargs.pop("nominal_mass", None)
    if nominal_mass is not None:
        env_kwargs["nominal_params"] = SlungLoadParams(load_mass=nominal_mass)
    env = gym.make("slungload_gym/SlungLoad-v1", max_episode_steps=steps, **env_kwargs)
    policy = ReferencePolicy.from_env(env, nominal_load_mass=nominal_mass)
    traj = reproduce.rollout(env, policy, options={"state": hover_state(TARGET), "target": TARGET})
    return traj.arrays(), policy, traj


def test_unknown_mass_within_authority_converges_to_analytic_integral():
    """Within the authority the load returns to the target and σ(k_i,z ξ*) = g(m − m̂)/(M + m̂)."""
    true_mass, nominal = 0.20, 0.145
    # The saturation's slope at ξ* cuts the effective k_i,z to ~0.1, slowest root ~ −0.11 s⁻¹: 100 s.
    a, policy, traj = hover_rollout(100.0, load_mass=true_mass, nominal_mass=nominal)
    assert traj.termination == "time_limit"
    params = SlungLoadParams()
    delta = params.g * (true_mass - nominal) / (params.M + nominal)
    gains = PaperGains()
    # σ⁻¹ by hand: ξ* = σ_i y / √(σ_i² − y²) / k_i with y = Δ.
    xi_star = gains.sigma_i_z * delta / math.sqrt(gains.sigma_i_z ** 2 - delta ** 2) / gains.ki_z
    assert abs(a["state"][-1, 2] - TARGET[2]) < 1e-4
    assert a["integral"][-1] == pytest.approx(xi_star, rel=1e-3)


@pytest.mark.parametrize("true_mass", [0.25, 0.30])
def test_unknown_mass_beyond_authority_sags_to_analytic_height(true_mass):
    """Beyond the authority the integral saturates, ξ grows without bound (no anti-windup) and the
    load settles where −k_p,z σ(e_z, σ_p,z) = Δ − σ_i,z (E8)."""
    nominal = 0.145
    a, policy, traj = hover_rollout(120.0, load_mass=true_mass, nominal_mass=nominal)
    gains, params = PaperGains(), SlungLoadParams()
    delta = params.g * (true_mass - nominal) / (params.M + nominal)
    assert delta > gains.sigma_i_z  # beyond the integral's reach
    y = -(delta - gains.sigma_i_z) / gains.kp_z
    expected = gains.sigma_p_z * y / math.sqrt(gains.sigma_p_z ** 2 - y ** 2)
    assert expected == pytest.approx(reproduce.unknown_mass_steady_state(true_mass, nominal)["height_error"])
    e_z = a["state"][:, 2] - TARGET[2]
    # σ(k ξ) approaches σ_i only like 1/ξ², so the sag is approached from below, slowly: 2% at 120 s.
    assert e_z[-1] == pytest.approx(expected, rel=0.02)
    xi = a["integral"]
    assert xi[-1] > xi[len(xi) // 2] > xi[len(xi) // 4] > 0  # windup: ξ keeps growing


def test_anti_windup_bounds_the_integral():
    controller = PaperController(anti_windup=True)
    gains = controller.gains
    xi = 10.0 / gains.ki_z  # deep in saturation
    low_load = np.array([0.0, 0.0, -0.5])
    assert controller.integral_rate(low_load, xi) == 0.0  # would push further: clamped
    assert controller.integral_rate(-low_load, xi) == pytest.approx(-0.5)  # unwinding is allowed
    assert PaperController().integral_rate(low_load, xi) == pytest.approx(0.5)  # default: winds up


def test_battery_drain_integral_tracks_quasi_static_balance():
    """With η(t) = e^{−rt}, ηu_z = (M+m)g needs σ(k_i ξ) − k_p,z σ(e_z) − k_v,z σ(v_z) = g(1/η − 1)."""
    a, policy, traj = hover_rollout(60.0, battery_drain_rate=5e-4)
    gains = policy.controller.gains
    t, eta = a["time"], a["thrust_efficiency"]
    np.testing.assert_allclose(eta, np.exp(-5e-4 * t), rtol=1e-12)
    x = a["state"]
    integral_term = saturation(gains.ki_z * a["integral"], gains.sigma_i_z)
    position_term = -gains.kp_z * saturation(x[:, 2] - TARGET[2], gains.sigma_p_z)
    velocity_term = -gains.kv_z * saturation(x[:, 5], gains.sigma_v_z)
    late = t > 30
    balance = integral_term + position_term + velocity_term
    np.testing.assert_allclose(balance[late], 9.81 * (1 / eta[late] - 1), atol=2e-3)
    assert np.all(np.diff(integral_term[t > 5]) > 0)  # grows as the battery drains (Fig. 7a)


def test_fig5_swing_decays_at_the_linearization_rate(tmp_path):
    metrics = reproduce.study_fig5(tmp_path)
    assert metrics["termination"] == "time_limit"
    assert metrics["swing_decay_rate_measured_1_s"] == pytest.approx(metrics["swing_decay_rate_linearization_1_s"],
                                                                     rel=0.1)
    assert metrics["final_position_error_m"] < 0.02
    assert (tmp_path / "fig5.png").stat().st_size > 10_000


def test_reproduce_cli_writes_metrics(tmp_path):
    assert reproduce.main(["fig7", "--out", str(tmp_path)]) == 0
    metrics = json.loads((tmp_path / "fig7" / "metrics.json").read_text())
    assert metrics["integral_action_end"] > metrics["integral_action_start"]
    assert (tmp_path / "fig7" / "fig7.png").exists()


def test_reference_policy_matches_controller_on_state_and_batches():
    env = gym.make("slungload_gym/SlungLoad-v1")
    policy = ReferencePolicy.from_env(env)
    obs, _ = env.reset(seed=3)
    action, state = policy.predict(obs, episode_start=True)
    base = env.unwrapped
    p_ref, v_ref = base.reference()
    force = PaperController(nominal=base.nominal_params).force_from_state(base.state, p_ref, v_ref, 0.0)
    np.testing.assert_allclose(base.force_from_action(action), force, rtol=1e-5, atol=1e-4)  # float32 action
    assert state.shape == (1,) and state[0] == pytest.approx(-0.02 * (obs[2]))
    batch = np.stack([obs, obs])
    batch_action, batch_state = policy.predict(batch, state=np.array([0.0, 5.0]), episode_start=[True, False])
    np.testing.assert_allclose(batch_action[0], action)
    assert batch_action[1, 2] > batch_action[0, 2]  # ξ > 0 adds thrust
    with pytest.raises(ValueError, match="observation"):
        policy.predict(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        policy.predict(np.full(12, np.nan))


def test_constant_wind_on_the_quad_gives_the_analytic_hover_offset():
    """No horizontal integral in (14): at rest the cable is vertical and −M k_p σ(e, σ_p) balances
    the wind F, so the load settles at e = σ⁻¹(F/(M k_p), σ_p) downwind, at the target height."""
    wind = 1.0
    a, policy, traj = hover_rollout(60.0, quad_wind_force=(wind, 0.0, 0.0))
    gains, params = PaperGains(), SlungLoadParams()
    y = wind / (params.M * gains.kp_h)
    expected = gains.sigma_p_h * y / math.sqrt(gains.sigma_p_h ** 2 - y ** 2)
    final = a["state"][-1]
    assert final[0] - TARGET[0] == pytest.approx(expected, rel=1e-3)
    assert abs(final[1] - TARGET[1]) < 1e-6 and abs(final[2] - TARGET[2]) < 1e-3
    assert abs(final[6] - final[0]) < 1e-6  # cable vertical


def test_demo_flies_the_reference_and_reports_the_suite_metrics(tmp_path):
    from slungload_baselines import demo

    assert demo.main(["--out", str(tmp_path)]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["ended_by"] == "time_limit" and metrics["length"] == 500
    # The paper's controller brings a 0.5 m offset back within 0.1 m in 10 s.
    assert metrics["initial_position_error_m"] > 0.3 and metrics["final_error"] < 0.1
    assert metrics["success"] == 1.0
    assert (tmp_path / "demo.png").stat().st_size > 10_000


# --------------------------------------------------------------------------------------------
# Figures: the Figure objects themselves (titles, axis labels, legend handles, reference styles)
# --------------------------------------------------------------------------------------------


def _synthetic_trajectory(reference):
    """A Trajectory whose load follows ``reference`` (N×3) with a small offset; everything else zero."""
    n = len(reference)
    traj = reproduce.Trajectory()
    for k in range(n):
        load = reference[k] + np.array([0.05, 0.0, 0.0])
        traj.time.append(0.02 * k)
        traj.state.append(np.concatenate([load, np.zeros(3), load + [0.0, 0.0, 0.9], np.zeros(3)]))
        traj.reference.append(np.asarray(reference[k], dtype=float))
        traj.cable_angles.append(np.zeros(2))
        traj.force.append(np.array([0.0, 0.0, 15.56]))
    return traj


def _circle_reference(laps=3, steps_per_lap=500, radius=1.0):
    t = np.arange(laps * steps_per_lap) / steps_per_lap * 2 * np.pi
    return np.stack([radius * np.cos(t), radius * np.sin(t), np.full_like(t, 0.5)], axis=1)


def _legend_entry(ax, prefix):
    legend = ax.get_legend()
    for handle, text in zip(legend.legend_handles, legend.get_texts()):
        if text.get_text().startswith(prefix):
            return handle
    raise AssertionError(f"no legend entry starting with {prefix!r} in {[t.get_text() for t in legend.get_texts()]}")


def _assert_every_legend_handle_visible(fig):
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is None:
            continue
        for handle, text in zip(legend.legend_handles, legend.get_texts()):
            line_visible = handle.get_linestyle() not in ("None", "none", " ", "") and handle.get_linewidth() > 0
            marker_visible = handle.get_marker() not in (None, "None", "none", "", " ")
            assert line_visible or marker_visible, (ax.get_title(), text.get_text())


@pytest.mark.parametrize("kind", ["hover", "circle"])
def test_standard_panels_reference_is_drawn_as_its_legend_says(kind):
    """(a)'s reference is dashed in the plot and in the legend; a fixed target is visible; a
    periodic reference is drawn once (retraced dashes look solid); (d)'s title is mathtext."""
    import matplotlib.pyplot as plt

    reference = np.tile([0.0, 0.0, 0.5], (500, 1)) if kind == "hover" else _circle_reference()
    fig, _ = reproduce._standard_panels_figure(_synthetic_trajectory(reference), "test")
    try:
        fig.canvas.draw()  # the mathtext must parse
        ax_a, ax_b, _, ax_d = fig.axes[:4]
        handle = _legend_entry(ax_a, "reference")
        assert handle.get_linestyle() == "--" and handle.get_linewidth() >= 1.0
        dashed = [line for line in ax_a.get_lines() if line.get_linestyle() == "--"]
        assert len(dashed) == 1 and dashed[0].get_color() == handle.get_color()
        path = dashed[0].get_xydata()
        if kind == "circle":
            # One lap: no point of the drawn path lies on the path twice (besides closing the loop).
            assert len(path) <= 500 + 1
            gaps = np.linalg.norm(path[:, None, :] - path[None, :-1, :], axis=-1)
            np.fill_diagonal(gaps[:-1], np.inf)
            gaps[-1, 0] = np.inf
            assert gaps.min() > 1e-3
            np.testing.assert_allclose(np.linalg.norm(path, axis=1), 1.0, atol=1e-12)
        else:
            # A single point: invisible as a line, so the target is marked and the legend shows the marker.
            markers = [line for line in ax_a.get_lines() if line.get_marker() not in (None, "None", "")]
            assert any(np.allclose(line.get_xydata(), [[0.0, 0.0]]) for line in markers)
            assert handle.get_marker() not in (None, "None", "")
        assert _legend_entry(ax_b, "reference").get_linestyle() == "--"
        title = ax_d.get_title()
        assert "u_ξ^cl" not in title and r"$u_{\xi}^{cl}$" in title
        assert ax_d.get_ylabel() == "force [N]"
        _assert_every_legend_handle_visible(fig)
    finally:
        plt.close(fig)


def test_fig7_has_labelled_axes_panel_letters_and_a_title():
    import matplotlib.pyplot as plt

    t = np.linspace(0.0, 60.0, 301)
    eta = np.exp(-5e-4 * t)
    fig, _ = reproduce._fig7_figure(t, 0.9 * 9.81 * (1 / eta - 1), 9.81 * (1 / eta - 1), eta, 0.5, 5e-4)
    try:
        fig.canvas.draw()
        (ax_a, ax_b) = fig.axes[:2]
        assert ax_a.get_title().startswith("(a)") and ax_b.get_title().startswith("(b)")
        assert fig.get_suptitle().startswith("Fig. 7")
        # Each y label names its quantity, not only a unit.
        assert "integral action" in ax_a.get_ylabel() and "[m/s²]" in ax_a.get_ylabel()
        assert "efficiency" in ax_b.get_ylabel()
        assert _legend_entry(ax_a, "$g").get_linestyle() == "--"
        _assert_every_legend_handle_visible(fig)
    finally:
        plt.close(fig)


def test_learning_curves_explain_the_faint_lines(tmp_path, monkeypatch):
    """The faint training-episode lines get a legend entry (they used to be unexplained)."""
    import matplotlib.figure

    from slungload_train.train import plot_learning_curves

    runs = []
    for k in range(2):
        run = tmp_path / f"run{k}"
        run.mkdir()
        rows = "\n".join(f"{-100 + i + k},{50},{0.1 * i}" for i in range(200))
        (run / "monitor.csv").write_text('#{"t_start": 0}\nr,l,t\n' + rows + "\n")
        np.savez(run / "evaluations.npz", timesteps=np.array([2000, 4000, 8000]),
                 results=np.array([[-90.0, -80.0], [-60.0, -50.0], [-20.0, -30.0]]))
        runs.append(run)
    figures = []
    original = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda self, *a, **kw: (figures.append(self), original(self, *a, **kw))[1])
    png = plot_learning_curves(runs, tmp_path / "curve.png", title="test", reference_return=-10.0)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (fig,) = figures
    ax = fig.axes[0]
    faint_lines = [line for line in ax.get_lines() if line.get_alpha() is not None and line.get_alpha() < 0.5]
    assert len(faint_lines) == 2  # one per run
    handle = _legend_entry(ax, "faint")
    assert any(t.get_text().startswith("faint: training-episode return") for t in ax.get_legend().get_texts())
    assert handle.get_linestyle() == "-" and handle.get_alpha() < 1.0
    _assert_every_legend_handle_visible(fig)
