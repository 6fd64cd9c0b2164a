"""Property tests of the single environment SlungLoadEnv (API, physics hooks, disturbances)."""

from __future__ import annotations

import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import slungload_gym
from slungload_gym import TERMINATION_CODES, SlungLoadEnv, dynamics, split_observation, termination_name
from slungload_gym.control import PaperController, PaperGains
from slungload_gym.dynamics import SlungLoadParams
from slungload_gym.tasks import SQUARE_WAYPOINTS, make_task

PARAMS = SlungLoadParams()
TARGET = np.array([0.0, 0.0, 0.5])


def swung_state(angle_x: float, angle_y: float = 0.0, load_position=TARGET, swing_rate=(0.0, 0.0, 0.0),
                load_velocity=(0.0, 0.0, 0.0), params: SlungLoadParams = PARAMS) -> np.ndarray:
    """A state on Ω_x: cable at chart angles (φ=angle_y, θ=angle_x), relative velocity ⊥ n."""
    n = dynamics.direction_from_angles([angle_y, angle_x])
    c = np.asarray(swing_rate, dtype=float)
    w = c - (c @ n) * n
    p = np.asarray(load_position, dtype=float)
    v = np.asarray(load_velocity, dtype=float)
    return np.concatenate([p, v, p + params.cable_length * n, v + w])


def hover_action(env: SlungLoadEnv, mass: float | None = None) -> np.ndarray:
    m = env.load_mass if mass is None else mass
    return env.action_from_force([0.0, 0.0, (PARAMS.quad_mass + m) * PARAMS.gravity])


def controller_action(env: SlungLoadEnv, controller: PaperController, obs: np.ndarray, xi: float) -> np.ndarray:
    parts = split_observation(np.asarray(obs, dtype=np.float64))
    force = controller.force(parts["position_error"], parts["velocity_error"], parts["cable_direction"],
                             parts["relative_velocity"], xi)
    return env.action_from_force(force)


ENV_VARIANTS = {
    "hover": {},
    "lag": {"attitude_gain": 5.0},
    "lag-range": {"attitude_gain": (2.0, 8.0), "load_mass": (0.1, 0.3)},
    "square": {"task": "square"},
    "circle": {"task": "circle"},
    "velocity": {"task": "velocity"},
    "disturbed": {"battery_drain_rate": 0.01, "wind_force": (0.2, -0.1, 0.0), "random_impulse_rate": 0.5,
                  "impulses": [{"time": 0.04, "body": "quad", "delta_velocity": (0.3, 0.0, 0.0)}]},
    "float64": {"observation_dtype": np.float64},
}


@pytest.mark.parametrize("variant", sorted(ENV_VARIANTS))
def test_gymnasium_env_checker_passes_without_warnings(variant):
    env = gym.make("slungload_gym/SlungLoad-v1", **ENV_VARIANTS[variant]).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
        env.close()


@pytest.mark.parametrize("variant", ["hover", "lag", "square"])
def test_sb3_env_checker_passes(variant):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = SlungLoadEnv(**ENV_VARIANTS[variant])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env, warn=True)


def test_registered_ids_make_and_truncate_at_max_episode_steps():
    expected = {f"slungload_gym/SlungLoad{name}-v{version}": steps for version in (1, 2)
                for name, steps in (("", 500), ("Square", 3000), ("Circle", 1500), ("Velocity", 1000))}
    assert set(slungload_gym.ENV_IDS) == set(expected)
    for env_id, steps in expected.items():
        assert gym.spec(env_id).max_episode_steps == steps
        assert gym.spec(env_id).vector_entry_point is not None
    # Full-length hover episode under the paper's controller: truncated exactly at step 500.
    env = gym.make("slungload_gym/SlungLoad-v1")
    controller = PaperController(PaperGains(), env.unwrapped.nominal_params)
    obs, _ = env.reset(seed=3)
    xi = 0.0
    for k in range(1, 501):
        action = controller_action(env.unwrapped, controller, obs, xi)
        xi += env.unwrapped.dt * float(controller.integral_rate(split_observation(obs)["position_error"]))
        obs, reward, terminated, truncated, info = env.step(action)
        assert type(terminated) is bool and type(truncated) is bool
        assert not terminated, info["termination"]
        assert truncated == (k == 500)
    # The other ids with a short override.
    for env_id in expected:
        env = gym.make(env_id, max_episode_steps=7)
        env.reset(seed=0)
        flags = []
        for _ in range(7):
            _, _, terminated, truncated, _ = env.step(hover_action(env.unwrapped))
            flags.append((terminated, truncated))
        assert flags == [(False, False)] * 6 + [(False, True)]


def rollout(env: SlungLoadEnv, seed: int, steps: int, action_seed: int = 1):
    rng = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs.copy(), 0.0, info["load_mass"], info["attitude_gain"])]
    for _ in range(steps):
        action = hover_action(env, 0.2) + rng.uniform(-0.05, 0.05, 3)
        obs, reward, terminated, truncated, info = env.step(action)
        out.append((obs.copy(), reward, info["load_mass"], info["attitude_gain"]))
        if terminated:
            obs, info = env.reset()
    return out


def test_same_seed_same_rollout_and_pickle_round_trip():
    kwargs = dict(load_mass=(0.1, 0.3), attitude_gain=(3.0, 9.0), random_impulse_rate=2.0,
                  impulses=[{"time": 0.1, "body": "load", "delta_velocity": (0.5, 0.0, 0.0)}])
    a = rollout(SlungLoadEnv(**kwargs), seed=11, steps=60)
    b = rollout(SlungLoadEnv(**kwargs), seed=11, steps=60)
    c = rollout(SlungLoadEnv(**kwargs), seed=12, steps=60)
    for (oa, ra, ma, ga), (ob, rb, mb, gb) in zip(a, b):
        assert np.array_equal(oa, ob) and ra == rb and ma == mb and ga == gb
    assert a[0][2] != c[0][2] and a[0][3] != c[0][3]  # mass and gain are drawn from the seed
    # Pickle mid-episode: the copy continues identically (state and random stream).
    env = SlungLoadEnv(**kwargs)
    env.reset(seed=5)
    for _ in range(20):
        env.step(hover_action(env, 0.2))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(40):
        action = hover_action(env, 0.2) + 0.03
        r1 = env.step(action)
        r2 = clone.step(action)
        assert np.array_equal(r1[0], r2[0]) and r1[1] == r2[1] and r1[2] == r2[2]
    assert np.array_equal(env.state, clone.state)


def test_reset_option_errors_name_the_problem():
    env = SlungLoadEnv()
    good = dynamics.hover_state(TARGET)
    longer = good.copy()
    longer[8] += 1e-6
    with pytest.raises(ValueError, match="cable length"):
        env.reset(options={"state": longer})
    moving = good.copy()
    moving[11] += 1e-3  # radial relative velocity
    with pytest.raises(ValueError, match="cable velocity"):
        env.reset(options={"state": moving})
    below = good.copy()
    below[6:9] = good[0:3] - np.array([0.0, 0.0, PARAMS.cable_length])
    with pytest.raises(ValueError, match="outside the angle chart"):
        env.reset(options={"state": below})
    with pytest.raises(ValueError, match="shape"):
        env.reset(options={"state": good[:11]})
    with pytest.raises(ValueError, match="shape"):
        env.reset(options={"state": np.concatenate([good, [0.0, 0.0, 1.0]])})  # 15 without the lag
    with pytest.raises(ValueError, match="allowed keys"):
        env.reset(options={"stat": good})
    with pytest.raises(ValueError, match="target"):
        SlungLoadEnv(task="square").reset(options={"target": TARGET})
    with pytest.raises(ValueError, match="attitude_gain"):
        env.reset(options={"attitude_gain": 3.0})
    with pytest.raises(ValueError, match="thrust direction"):
        SlungLoadEnv(attitude_gain=4.0).reset(options={"state": np.concatenate([good, [0.0, 0.0, 1.1]])})


def test_bad_actions_and_constructor_arguments_raise():
    env = SlungLoadEnv()
    env.reset(seed=0)
    for bad in ([np.nan, 0.0, 0.0], [0.0, np.inf, 0.0]):
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array(bad))
    for bad in (np.zeros(2), np.zeros((1, 3)), np.zeros(4)):
        with pytest.raises(ValueError, match="shape"):
            env.step(bad)
    for kwargs, word in [({"load_mass": -0.1}, "load_mass"), ({"load_mass": (0.3, 0.1)}, "low <= high"),
                         ({"attitude_gain": 0.0}, "attitude_gain"), ({"task": "spiral"}, "unknown task"),
                         ({"control_period": 0.0}, "control_period"), ({"substeps": 0}, "substeps"),
                         ({"battery_drain_rate": -1.0}, "battery_drain_rate"),
                         ({"impulses": [{"time": 1.0, "body": "cable", "delta_velocity": (1, 0, 0)}]}, "body"),
                         ({"horizontal_force_ratio": 0.3}, "force box"), ({"render_mode": "ascii"}, "render_mode"),
                         ({"wind_force": (1.0, 2.0)}, "wind_force"), ({"observation_dtype": np.int32}, "dtype")]:
        with pytest.raises(ValueError, match=word):
            SlungLoadEnv(**kwargs)


def test_action_map_is_an_affine_bijection_containing_the_controller_range():
    env = SlungLoadEnv(load_mass=(0.1, 0.3))
    nominal = env.nominal_params
    assert nominal == SlungLoadParams()  # the unknown mass's draw never reaches the nominal model (E8)
    low, high = PaperController(PaperGains(), nominal).force_bounds()
    box_low, box_high = env.force_from_action(-np.ones(3)), env.force_from_action(np.ones(3))
    assert np.all(box_low < low) and np.all(high < box_high)
    assert box_low[2] > 0.0  # |u| > 0 keeps (21) defined
    a = np.random.default_rng(0).uniform(-1, 1, (50, 3))
    np.testing.assert_allclose(env.action_from_force(env.force_from_action(a)), a, atol=1e-14)
    np.testing.assert_array_equal(env.force_from_action(3 * np.ones(3)), box_high)  # clipped
    # step clips too: an out-of-box action gives the same trajectory as the clipped one.
    e1, e2 = SlungLoadEnv(), SlungLoadEnv()
    e1.reset(seed=1)
    e2.reset(seed=1)
    np.testing.assert_array_equal(e1.step(np.array([5.0, -7.0, 2.0]))[0], e2.step(np.array([1.0, -1.0, 1.0]))[0])


def test_hover_equilibrium_stays_put():
    # (With the true mass known, so that the effort term, relative to the nominal hover force, is 0.)
    for kwargs in ({}, {"attitude_gain": 3.0}, {"load_mass": 0.3, "nominal_params": SlungLoadParams(load_mass=0.3)}):
        env = SlungLoadEnv(**kwargs)
        x0 = dynamics.hover_state(TARGET, augmented="attitude_gain" in kwargs)
        obs, info = env.reset(seed=0, options={"state": x0})
        np.testing.assert_array_equal(env.state, x0)
        action = hover_action(env)
        for _ in range(500):
            obs, reward, terminated, _, info = env.step(action)
            assert not terminated
        np.testing.assert_allclose(env.state, x0, atol=1e-12, rtol=0)
        assert info["tension"] == pytest.approx(env.load_mass * PARAMS.gravity, abs=1e-9)
        assert reward == pytest.approx(1.0, abs=1e-12)  # every cost term is zero at the target


def independent_tension(x, u, m, params=PARAMS):
    """(6) corrected by E1, written out by hand: T = m/(M+m)·(uᵀn + (M/L)|V − v|²)."""
    M, L = params.quad_mass, params.cable_length
    n = (x[6:9] - x[0:3]) / L
    w = x[9:12] - x[3:6]
    return m / (M + m) * (u @ n + M / L * (w @ w))


def test_slack_cable_terminates():
    # Cable tilted 45° towards +x (quad at +x of the load); push the quad back at the load.
    env = SlungLoadEnv()
    env.reset(options={"state": swung_state(math.radians(45.0))})
    force = np.array([-0.75, 0.0, 0.05]) * env.nominal_params.hover_force
    x0 = env.state
    assert independent_tension(x0, force, env.load_mass) < 0
    obs, reward, terminated, truncated, info = env.step(env.action_from_force(force))
    assert terminated and info["termination"] == TERMINATION_CODES["slack_cable"]
    assert info["tension"] == pytest.approx(independent_tension(env.state, force, env.load_mass), rel=1e-12)
    assert info["tension"] <= 0.0 and reward > 0.0


def test_cable_angle_out_of_chart_position_and_non_finite_terminations():
    # Swinging out: 55° and growing past max_cable_angle = 60°.
    env = SlungLoadEnv()
    env.reset(options={"state": swung_state(math.radians(55.0), swing_rate=(3.0, 0.0, 0.0))})
    for _ in range(100):
        _, _, terminated, _, info = env.step(hover_action(env))
        if terminated:
            break
    assert info["termination"] == TERMINATION_CODES["cable_angle"]
    n = (env.state[6:9] - env.state[0:3]) / PARAMS.cable_length
    assert math.acos(n[2]) > math.radians(60.0)

    # With the angle limit off, the load reaches the quad's height: out of the chart.
    env = SlungLoadEnv(max_cable_angle=math.pi, max_position_error=50.0)
    env.reset(options={"state": swung_state(math.radians(80.0), swing_rate=(0.0, 0.0, -5.0))})
    for _ in range(200):
        _, _, terminated, _, info = env.step(hover_action(env))
        if terminated:
            break
    assert info["termination"] == TERMINATION_CODES["out_of_chart"]
    assert env.state[8] - env.state[2] <= 0.0

    # A far target: position error on the first step.
    env = SlungLoadEnv()
    env.reset(options={"target": (4.0, 0.0, 0.5), "state": dynamics.hover_state(TARGET)})
    _, _, terminated, _, info = env.step(hover_action(env))
    assert terminated and info["termination"] == TERMINATION_CODES["position_error"]

    # An attitude gain far past RK4's stability limit (k̄·h ≈ 7e3) overflows inside the first
    # period: last finite obs, reward 0, no NaN.
    env = SlungLoadEnv(attitude_gain=1e6)
    obs0, _ = env.reset(options={"state": dynamics.hover_state(TARGET, augmented=True)})
    x0 = env.state
    obs, reward, terminated, _, info = env.step(np.array([1.0, -1.0, 1.0]))
    assert terminated and termination_name(info["termination"]) == "non_finite" and reward == 0.0
    np.testing.assert_array_equal(obs, obs0)
    np.testing.assert_array_equal(env.state, x0)
    assert all(np.all(np.isfinite(v)) for v in info.values() if not isinstance(v, str))


def test_no_nan_anywhere_under_random_actions():
    env = SlungLoadEnv(attitude_gain=(0.5, 10.0), load_mass=(0.01, 1.0), random_impulse_rate=1.0,
                       random_impulse_scale=2.0, battery_drain_rate=0.05, wind_force=(0.5, 0.5, 0.0))
    env.action_space.seed(0)
    obs, info = env.reset(seed=0)
    reasons = set()
    for _ in range(3000):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and math.isfinite(reward) and env.observation_space.contains(obs)
        for key, value in info.items():
            assert isinstance(value, (np.ndarray, np.generic)) and np.all(np.isfinite(value)), key
        if terminated:
            reasons.add(termination_name(info["termination"]))
            obs, info = env.reset()
    assert reasons  # random forces do end episodes
    assert reasons <= {"slack_cable", "cable_angle", "position_error", "out_of_chart"}


def com_momentum(x, m, M=PARAMS.quad_mass):
    return M * x[9:12] + m * x[3:6]


def test_scheduled_impulse_jumps_momentum_by_m_dv_and_keeps_the_cable():
    kick = np.array([0.8, -0.3, 0.2])
    kicked = SlungLoadEnv(impulses=[{"time": 0.1, "body": "load", "delta_velocity": kick}])
    plain = SlungLoadEnv()
    start = swung_state(0.4, 0.2, swing_rate=(0.5, 0.2, 0.0), load_velocity=(0.1, 0.0, 0.0))
    kicked.reset(options={"state": start})
    plain.reset(options={"state": start})
    action = hover_action(plain)
    for k in range(1, 6):  # t = 0.1 s is the 5th control instant
        kicked.step(action)
        plain.step(action)
        if k < 5:
            np.testing.assert_array_equal(kicked.state, plain.state)
    xa, xb = kicked.state, plain.state
    m, M, L = PARAMS.load_mass, PARAMS.quad_mass, PARAMS.cable_length
    np.testing.assert_allclose(com_momentum(xa, m) - com_momentum(xb, m), m * kick, atol=1e-12)
    np.testing.assert_allclose(M * xa[6:9] + m * xa[0:3], M * xb[6:9] + m * xb[0:3], atol=1e-12)
    assert np.linalg.norm(xa[6:9] - xa[0:3]) == pytest.approx(L, abs=1e-12)
    n = (xb[6:9] - xb[0:3]) / L
    assert abs((xa[6:9] - xa[0:3]) @ (xa[9:12] - xa[3:6])) < 1e-12
    # The load keeps the kick minus what the cable takes: M/(M+m)·(Δvᵀn)·n (derived by hand).
    np.testing.assert_allclose(xa[3:6] - xb[3:6], kick - M / (M + m) * (kick @ n) * n, atol=1e-12)
    # Quad kick: the quad keeps Δv minus m/(M+m)·(Δvᵀn)·n.
    quad = SlungLoadEnv(impulses=[{"time": 0.0, "body": "quad", "delta_velocity": kick}])
    quad.reset(options={"state": start})
    xq = quad.state
    n0 = (start[6:9] - start[0:3]) / L
    np.testing.assert_allclose(xq[9:12] - start[9:12], kick - m / (M + m) * (kick @ n0) * n0, atol=1e-12)


def test_battery_efficiency_and_delivered_force():
    rate = 0.05
    env = SlungLoadEnv(battery_drain_rate=rate)
    obs, info = env.reset(seed=2)
    assert info["thrust_efficiency"] == 1.0
    action = np.array([0.05, -0.02, 0.1])
    force = env.force_from_action(action)
    for _ in range(30):
        x0, eta = env.state, info["thrust_efficiency"]
        assert eta == pytest.approx(math.exp(-rate * info["time"]), rel=1e-14)
        obs, _, _, _, info = env.step(action)
        expected = dynamics.integrate(x0, eta * force, env.dt, PARAMS, substeps=dynamics.DEFAULT_SUBSTEPS)
        np.testing.assert_allclose(env.state, expected, atol=1e-12, rtol=0)
        not_drained = dynamics.integrate(x0, force, env.dt, PARAMS, substeps=dynamics.DEFAULT_SUBSTEPS)
        assert np.max(np.abs(env.state - not_drained)) > 1e-9 or info["time"] < 0.05
    floor = SlungLoadEnv(battery_drain_rate=10.0, min_thrust_efficiency=0.6)
    floor.reset(seed=0)
    for _ in range(10):
        info = floor.step(hover_action(floor))[4]
    assert info["thrust_efficiency"] == 0.6


def test_attitude_lag_direction_converges_at_the_section_vi_rate():
    gain = 4.0
    env = SlungLoadEnv(attitude_gain=gain)
    x0 = dynamics.hover_state(TARGET, augmented=True)
    obs, info = env.reset(options={"state": x0})
    assert obs.shape == (15,) and env.observation_space.shape == (15,)
    assert info["attitude_gain"] == gain
    force = np.array([4.0, -3.0, 14.0])
    r_star = force / np.linalg.norm(force)
    action = env.action_from_force(force)
    c0 = float(x0[12:15] @ r_star)
    for k in range(1, 101):
        obs, _, terminated, _, _ = env.step(action)
        r = env.state[12:15]
        assert np.linalg.norm(r) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(obs[12:15], r, atol=1e-7)
        # V = 1 − rᵀr* obeys V̇ = −k̄V(2 − V)  ⇔  rᵀr* = tanh(k̄t + atanh(c0)).
        assert r @ r_star == pytest.approx(math.tanh(gain * k * env.dt + math.atanh(c0)), abs=1e-9)
    # The delivered force is (uᵀr)r of (21): the state matches an independent f_xbar integration.
    x1 = env.state
    env.step(action)
    expected = dynamics.integrate(x1, force, env.dt, PARAMS, substeps=dynamics.DEFAULT_SUBSTEPS, attitude_gain=gain)
    np.testing.assert_allclose(env.state, expected, atol=1e-12, rtol=0)


@pytest.mark.parametrize("task", ["hover", "circle", "velocity", "square"])
def test_observation_suffices_for_the_paper_controller(task):
    env = SlungLoadEnv(task=task, observation_dtype=np.float64, initial_position_range=0.4,
                       initial_swing_range=0.3, initial_velocity_range=0.3)
    env32 = SlungLoadEnv(task=task, initial_position_range=0.4, initial_swing_range=0.3,
                         initial_velocity_range=0.3)
    controller = PaperController(PaperGains(), env.nominal_params)
    rng = np.random.default_rng(4)
    for episode in range(4):
        obs, _ = env.reset(seed=episode)
        obs32, _ = env32.reset(seed=episode)
        for _ in range(25):
            xi = rng.normal()
            p_ref, v_ref = env.reference()
            expected = controller.force_from_state(env.state, p_ref, v_ref, xi)
            for o, tol in ((obs, 1e-9), (obs32, 1e-4)):
                parts = split_observation(o.astype(np.float64))
                got = controller.force(parts["position_error"], parts["velocity_error"], parts["cable_direction"],
                                       parts["relative_velocity"], xi)
                np.testing.assert_allclose(got, expected, atol=tol, rtol=0)
            action = env.action_from_force(expected)
            obs = env.step(action)[0]
            obs32 = env32.step(action)[0]


def test_observation_layout_and_reward_terms_from_the_state():
    env = SlungLoadEnv(task="circle", observation_dtype=np.float64, initial_position_range=0.3,
                       initial_swing_range=0.2, position_weight=2.0, velocity_weight=0.3, swing_weight=1.5,
                       effort_weight=0.7, alive_bonus=2.0)
    env.reset(seed=9)
    action = np.array([0.2, -0.1, 0.05])
    for _ in range(10):
        obs, reward, _, _, info = env.step(action)
    x = env.state
    task = make_task("circle")
    p_ref, v_ref = task.reference_array(info["time"], task.center)
    L = PARAMS.cable_length
    n = (x[6:9] - x[0:3]) / L
    np.testing.assert_allclose(obs, np.concatenate([x[0:3] - p_ref, x[3:6] - v_ref, n, x[9:12] - x[3:6]]), atol=1e-12)
    np.testing.assert_allclose(info["reference_position"], p_ref, atol=1e-12)
    F = env.nominal_params.hover_force
    u = env.force_from_action(action)
    terms = {"position": -2.0 * np.sum((x[0:3] - p_ref) ** 2), "velocity": -0.3 * np.sum((x[3:6] - v_ref) ** 2),
             "swing": -1.5 * (1 - n[2]), "effort": -0.7 * np.sum((u - [0, 0, F]) ** 2) / F**2}
    for key, value in terms.items():
        assert info[f"reward_{key}"] == pytest.approx(value, abs=1e-12)
    assert reward == pytest.approx(2.0 * math.exp(sum(terms.values())), rel=1e-12)
    phi, theta = info["cable_angles"]
    np.testing.assert_allclose(dynamics.direction_from_angles([phi, theta]), n, atol=1e-12)
    assert set(info) == set(env.reset(seed=1)[1])


def test_task_references():
    square = make_task("square")
    for t, index in [(0.0, 0), (9.99, 0), (10.0, 1), (25.0, 2), (49.9, 4), (55.0, 5), (100.0, 5)]:
        p, v = square.reference_array(t)
        np.testing.assert_array_equal(p, SQUARE_WAYPOINTS[index])
        np.testing.assert_array_equal(v, 0.0)
    circle = make_task("circle", radius=1.0, period=10.0)
    t = np.linspace(0.0, 20.0, 41)
    p, v = circle.reference_array(t, circle.center)
    np.testing.assert_allclose(np.linalg.norm(p[:, :2] - circle.center[:2], axis=1), 1.0, atol=1e-12)
    h = 1e-6
    fd = (circle.reference_array(t + h, circle.center)[0] - circle.reference_array(t - h, circle.center)[0]) / (2 * h)
    np.testing.assert_allclose(v, fd, atol=1e-7)
    np.testing.assert_allclose(p[20], p[0], atol=1e-12)  # period 10 s
    velocity = make_task("velocity", velocity=(0.3, -0.2, 0.0))
    q = velocity.sample_params(np.random.default_rng(0), 1)[0]
    p, v = velocity.reference_array(t, q)
    np.testing.assert_allclose(p, velocity.origin + t[:, None] * np.array([0.3, -0.2, 0.0]), atol=1e-12)
    # A tracking run of the velocity task under the paper's controller: e_p stays bounded (Remark 1).
    env = SlungLoadEnv(task="velocity", task_kwargs={"velocity": (0.4, 0.0, 0.0)})
    controller = PaperController(PaperGains(), env.nominal_params)
    obs, _ = env.reset(seed=0)
    xi = 0.0
    for _ in range(1000):
        action = controller_action(env, controller, obs, xi)
        xi += env.dt * float(controller.integral_rate(split_observation(obs)["position_error"]))
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
    assert info["reference_position"][0] == pytest.approx(0.4 * 20.0, abs=1e-9)
    assert np.linalg.norm(obs[0:3]) < 0.3


def test_reset_options_target_mass_gain_and_state_accessors():
    env = SlungLoadEnv(attitude_gain=(1.0, 2.0), load_mass=(0.1, 0.2))
    obs, info = env.reset(seed=0, options={"target": (1.0, 2.0, 3.0), "load_mass": 0.5, "attitude_gain": 7.0})
    assert info["load_mass"] == 0.5 == env.load_mass == env.params.load_mass
    assert info["attitude_gain"] == 7.0 == env.attitude_gain
    np.testing.assert_array_equal(env.reference()[0], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(obs[0:3], env.state[0:3] - [1.0, 2.0, 3.0], atol=1e-6)
    assert env.time == 0.0 and env.dt == 0.02
    env.step(np.zeros(3))
    assert env.time == pytest.approx(0.02)
    state = env.state
    state[0] = 99.0  # a copy
    assert env.state[0] != 99.0
    assert SlungLoadEnv().attitude_gain is None
