"""The team envs (slungload_gym/SlungLoadTeam-v0): n = 1 equals SlungLoad-v1, the numpy vector
env equals N single team envs, the API checkers pass, bad inputs name themselves."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import slungload_gym  # noqa: F401  (registers the ids)
from slungload_gym import PaperController
from slungload_gym.control import controller_force

TEAM = "slungload_gym/SlungLoadTeam-v0"
UNEQUAL = dict(num_quads=3, quad_masses=(1.0, 1.4, 1.8), cable_lengths=(0.7, 0.9, 1.2), load_mass=0.6)

SINGLE_CONFIGS = {
    "default": {},
    "lag": {"attitude_gain": (3.0, 8.0)},
    "wind": {"wind_force": (0.4, -0.2, 0.1), "quad_wind_force": (0.1, 0.2, -0.3)},
    "square": {"task": "square"},
    "mass_range": {"load_mass": (0.1, 0.3), "battery_drain_rate": 0.02},
    # kicks (tests/test_team_disturbances.py): at reset, two at once, one with the team's "index"
    "impulses": {"impulses": [{"time": 0.0, "body": "quad", "delta_velocity": (0.3, 0.0, 0.1)},
                              {"time": 1.0, "body": "load", "delta_velocity": (1.0, 0.0, 0.0)},
                              {"time": 1.0, "body": "quad", "delta_velocity": (0.0, 0.5, 0.0)},
                              {"time": 2.01, "body": "quad", "index": 0, "delta_velocity": (0.0, 1.0, 0.5)}]},
    "random_kicks": {"random_impulse_rate": 2.0, "random_impulse_scale": 0.4},
    "kicks_lag": {"random_impulse_rate": 1.0, "attitude_gain": 5.0, "quad_wind_force": [(0.1, 0.0, 0.2)],
                  "impulses": [{"time": 0.5, "body": "load", "delta_velocity": (0.0, -0.7, 0.2)}]},
}


def _single_kwargs(options):
    """The single env's spelling of the same options (it has no nominal_load_mass: a range's
    nominal is its params.load_mass, 0.145 kg, which is what the team env gets told; no
    impulse ``index``; ``quad_wind_force`` one (3,) vector)."""
    out = dict(options)
    if "impulses" in out:
        out["impulses"] = [{k: v for k, v in item.items() if k != "index"} for item in out["impulses"]]
    if "quad_wind_force" in out:
        out["quad_wind_force"] = np.ravel(out["quad_wind_force"])
    return out


@pytest.mark.parametrize("name", sorted(SINGLE_CONFIGS))
def test_one_quadrotor_equals_slungload_v1(name):
    options = SINGLE_CONFIGS[name]
    team_options = dict(options)
    if isinstance(options.get("load_mass"), tuple):
        team_options["nominal_load_mass"] = 0.145  # the single env's nominal: params.load_mass
    single = gym.make("slungload_gym/SlungLoad-v1", **_single_kwargs(options)).unwrapped
    team = gym.make(TEAM, num_quads=1, **team_options).unwrapped
    controller = PaperController()
    for seed in (0, 1):
        o1, i1 = single.reset(seed=seed)
        o2, i2 = team.reset(seed=seed)
        assert np.max(np.abs(single.state - team.state)) <= 1e-12
        assert np.max(np.abs(o1 - o2)) <= 1e-6 and i1["termination"] == i2["termination"]
        rng = np.random.default_rng(seed)
        for k in range(300):
            u = controller_force(controller, o1.astype(np.float64), 0.0)
            a = np.clip(single.action_from_force(u) + 0.2 * rng.normal(size=3), -1.0, 1.0)
            o1, r1, t1, _, i1 = single.step(a)
            o2, r2, t2, _, i2 = team.step(a[None])
            assert np.max(np.abs(single.state - team.state)) <= 1e-12
            assert np.max(np.abs(o1.astype(np.float64) - o2.astype(np.float64))) <= 1e-6  # float32 observations
            assert abs(r1 - r2) <= 1e-12 and t1 == t2 and i1["termination"] == i2["termination"]
            assert abs(i1["tension"] - i2["tension"][0]) <= 1e-9
            if t1:
                break


def test_float64_observation_equals_single_to_1e12():
    single = gym.make("slungload_gym/SlungLoad-v1", observation_dtype=np.float64).unwrapped
    team = gym.make(TEAM, num_quads=1, observation_dtype=np.float64).unwrapped
    o1, _ = single.reset(seed=5)
    o2, _ = team.reset(seed=5)
    for _ in range(100):
        a = single.action_from_force(controller_force(PaperController(), o1, 0.0))
        o1, r1, *_ = single.step(a)
        o2, r2, *_ = team.step(a[None])
        assert np.max(np.abs(o1 - o2)) <= 1e-12 and abs(r1 - r2) <= 1e-12


def hover_actions(env, rng, scale=0.1):
    """Each quadrotor's share of the weight plus noise, as actions (n, 3)."""
    cfg = env.config
    forces = np.array([(0.0, 0.0, F) for F in cfg.hover_forces])
    return np.clip(cfg.action_from_force(forces) + scale * rng.normal(size=forces.shape), -1.0, 1.0)


@pytest.mark.parametrize("options", [UNEQUAL, dict(UNEQUAL, attitude_gain=(4.0, 9.0), task="circle"),
                                     dict(num_quads=2, cable_lengths=(0.8, 1.0), load_mass=0.3)])
def test_numpy_vector_env_equals_single_team_envs(options):
    N = 4
    vec = gym.make_vec(TEAM, num_envs=N, vectorization_mode="vector_entry_point", **options).unwrapped
    obs, info = vec.reset(seed=3)
    singles = [gym.make(TEAM, **options).unwrapped for _ in range(N)]
    x0 = vec.state
    for i, env in enumerate(singles):
        reset_options = {"state": x0[i], "load_mass": info["load_mass"][i]}
        if "attitude_gain" in options:
            reset_options["attitude_gain"] = info["attitude_gain"][i]
        o, _ = env.reset(seed=0, options=reset_options)
        assert np.max(np.abs(o - obs[i])) == 0.0
    rng = np.random.default_rng(0)
    alive = np.ones(N, dtype=bool)
    for _ in range(80):
        actions = np.stack([hover_actions(env, rng) for env in singles]).astype(np.float32)
        o, r, term, trunc, info = vec.step(actions)
        for i, env in enumerate(singles):
            if not alive[i]:
                continue
            oi, ri, ti, _, ii = env.step(actions[i])
            assert np.max(np.abs(env.state - vec.state[i])) <= 1e-12
            assert np.max(np.abs(oi - o[i])) <= 1e-6 and abs(ri - r[i]) <= 1e-12 and ti == term[i]
            assert np.allclose(ii["tension"], info["tension"][i], rtol=1e-12, atol=1e-12)
            alive[i] = not ti
        if not alive.any():
            break


def test_vector_env_of_one_draws_what_the_single_env_draws():
    vec = gym.make_vec(TEAM, num_envs=1, vectorization_mode="vector_entry_point", **UNEQUAL).unwrapped
    env = gym.make(TEAM, **UNEQUAL).unwrapped
    o1, _ = vec.reset(seed=11)
    o2, _ = env.reset(seed=11)
    assert np.array_equal(vec.state[0], env.state) and np.array_equal(o1[0], o2)


def test_vector_env_autoresets_next_step():
    vec = gym.make_vec(TEAM, num_envs=3, vectorization_mode="vector_entry_point", max_episode_steps=5).unwrapped
    vec.reset(seed=0)
    actions = np.zeros((3, 3, 3), dtype=np.float32)
    for k in range(5):
        _, _, _, trunc, _ = vec.step(actions)
    assert trunc.all()
    _, reward, term, trunc, info = vec.step(actions)
    assert np.all(reward == 0.0) and not term.any() and not trunc.any() and np.all(info["time"] == 0.0)


def test_default_team_formation_and_spaces():
    env = gym.make(TEAM)
    assert env.action_space.shape == (3, 3) and env.observation_space.shape == (24,)
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    assert info["tension"].shape == (3,) and info["cable_angles"].shape == (3, 2) and np.all(info["tension"] > 0)
    f = u.formation
    assert np.allclose(f[:, 2], math.cos(math.radians(30.0))) and np.allclose(f.sum(axis=0)[:2], 0.0, atol=1e-15)
    a = np.zeros((3, 3))
    assert np.allclose(u.action_from_force(u.force_from_action(a)), a)
    forces = u.force_from_action(np.ones((2, 3, 3)))
    F = u.config.hover_forces
    assert forces.shape == (2, 3, 3) and np.allclose(forces[0, :, 2], 2.0 * np.array(F))


def test_hover_at_equilibrium_stays_at_rest():
    """The static equilibrium of the formation (Σ T_i n_i = m g e3, u_i = M_i g e3 + T_i n_i):
    the state stays put and the tensions are the equilibrium's."""
    env = gym.make(TEAM, **UNEQUAL).unwrapped
    cfg = env.config
    f = np.array(cfg.formation)
    m, g = 0.6, 9.81
    T = np.linalg.solve(f.T, m * g * np.array([0.0, 0.0, 1.0]))
    p = np.array([0.0, 0.0, 0.5])
    x = np.concatenate([p, np.zeros(3), (p + np.array(cfg.cable_lengths)[:, None] * f).ravel(), np.zeros(9)])
    env.reset(options={"state": x})
    u = np.array(cfg.quad_masses)[:, None] * g * np.array([0.0, 0.0, 1.0]) + T[:, None] * f
    for _ in range(50):
        _, _, term, _, info = env.step(env.action_from_force(u))
    assert not term and np.max(np.abs(env.state - x)) <= 1e-12 and np.allclose(info["tension"], T, rtol=1e-12)


def test_slack_and_angle_terminations():
    env = gym.make(TEAM, **UNEQUAL).unwrapped
    env.reset(seed=0)
    f = env.formation
    inward = np.stack([-f[:, 0], -f[:, 1], np.zeros(3)], axis=1) * 20.0  # the quadrotors pushed toward the load
    _, _, term, _, info = env.step(np.clip(env.action_from_force(inward), -1.0, 1.0))
    assert term and info["termination"] == slungload_gym.TERMINATION_CODES["slack_cable"]
    env.reset(seed=0)
    for _ in range(200):
        push = np.tile([1.0, 0.0, 0.6], (3, 1))
        _, _, term, _, info = env.step(push)
        if term:
            break
    assert term and info["termination"] > 0


def test_checkers_pass():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(gym.make(TEAM, **UNEQUAL).unwrapped, skip_render_check=True)
    sb3_check_env(gym.make(TEAM, **UNEQUAL).unwrapped)


@pytest.mark.parametrize("options, message", [
    (dict(num_quads=0), "num_quads"),
    (dict(num_quads=2, quad_masses=(1.0, 1.0, 1.0)), "quad_masses"),
    (dict(num_quads=3, cable_lengths=(1.0, 1.0)), "cable_lengths"),
    (dict(quad_masses=(1.0, -1.0, 1.0)), r"quad_masses\[1\]"),
    (dict(cable_lengths=0.0), "cable_lengths"),
    (dict(load_mass=-0.1), "load_mass"),
    (dict(load_mass=(0.3, 0.1)), "load_mass"),
    (dict(formation_angle=1.2), "formation_angle"),
    (dict(attitude_gain=-1.0), "attitude_gain"),
    (dict(nominal_load_mass=0.0), "nominal_load_mass"),
    (dict(impulses=[{"time": 1.0, "body": "quad", "delta_velocity": (1.0, 0.0, 0.0)}]), r"impulses\[0\]\[.index.\]"),
])
def test_bad_options_name_themselves(options, message):
    with pytest.raises(ValueError, match=message):
        gym.make(TEAM, **options)


def test_bad_states_and_actions_name_themselves():
    env = gym.make(TEAM, **UNEQUAL).unwrapped
    env.reset(seed=0)
    x = env.state
    with pytest.raises(ValueError, match="state must have shape"):
        env.reset(options={"state": x[:-1]})
    bad = x.copy()
    bad[6 + 3] += 1e-3  # quadrotor 1 moved: cable 1 too long
    with pytest.raises(ValueError, match="cable 1's length"):
        env.reset(options={"state": bad})
    bad = x.copy()
    bad[6 + 9 + 6:6 + 9 + 9] += (x[6 + 6:6 + 9] - x[0:3])  # quadrotor 2 moving along its cable
    with pytest.raises(ValueError, match="cable 2's velocity"):
        env.reset(options={"state": bad})
    with pytest.raises(ValueError, match=r"action must have shape \(3, 3\)"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"stat": x})
