"""SlungLoadVectorEnv: equivalence with N single envs, autoreset, make_vec, batching, errors."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import TimeLimit

import slungload_gym
from slungload_gym import TERMINATION_CODES, SlungLoadEnv, SlungLoadVectorEnv, dynamics, split_observation
from slungload_gym.control import PaperController, PaperGains

TOL = 1e-12

VARIANTS = {
    "lag-disturbed": dict(attitude_gain=4.0, battery_drain_rate=0.02, wind_force=(0.3, -0.2, 0.0),
                          impulses=[{"time": 0.2, "body": "load", "delta_velocity": (0.6, 0.0, 0.1)},
                                    {"time": 0.5, "body": "quad", "delta_velocity": (0.0, -0.4, 0.0)}],
                          max_cable_angle=0.45, observation_dtype=np.float64),
    "square": dict(task="square", max_cable_angle=0.35),
    "circle": dict(task="circle", max_cable_angle=0.4, observation_dtype=np.float64),
    "velocity": dict(task="velocity", task_kwargs={"velocity": (0.3, 0.1, 0.0)}, initial_position_range=0.0,
                     initial_swing_range=0.0, initial_velocity_range=0.0, max_position_error=0.6),
}


def assert_info_row(vector_info: dict, i: int, single_info: dict) -> None:
    assert set(single_info) <= set(vector_info)
    for key, value in single_info.items():
        got = vector_info[key][i]
        assert np.asarray(got).dtype == np.asarray(value).dtype, key
        np.testing.assert_allclose(got, value, atol=TOL, rtol=0, err_msg=key)
        assert vector_info[f"_{key}"][i]


MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED)


class BatchedVectorEnv(SlungLoadVectorEnv):
    """The numpy engine on its (N,) arrays at every N (by default small N steps row by row)."""

    ROW_BY_ROW_MAX_ENVS = 0


ENGINE_PATHS = {"row_by_row": SlungLoadVectorEnv, "batched": BatchedVectorEnv}


@pytest.mark.parametrize("path, n", [("row_by_row", 1), ("row_by_row", 2), ("row_by_row", 5), ("row_by_row", 8),
                                     ("batched", 5)])
@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_vector_env_equals_n_single_envs_across_terminations_and_autoresets(variant, mode, path, n):
    kwargs = VARIANTS[variant]
    horizon, limit = 160, 70
    # A deterministic start distribution (ranges 0) so autoreset episodes coincide too.
    kwargs = dict(dict(initial_position_range=0.0, initial_swing_range=0.0, initial_velocity_range=0.0), **kwargs)
    venv = ENGINE_PATHS[path](n, max_episode_steps=limit, autoreset_mode=mode, **kwargs)
    assert venv.row_by_row == (path == "row_by_row")
    assert venv.autoreset_mode == mode and venv.metadata["autoreset_mode"] == mode
    singles = [TimeLimit(SlungLoadEnv(**kwargs), max_episode_steps=limit) for _ in range(n)]
    rng = np.random.default_rng(7)
    dim = venv.config.state_dim
    target = np.array([0.0, 0.0, 0.5])
    # Random first-episode states on Ω_x and per-sub-env masses (and gains with the lag).
    angles = rng.uniform(-0.3, 0.3, (n, 2))
    direction = dynamics.direction_from_angles(angles)
    c = rng.normal(0.0, 0.3, (n, 3))
    w = c - np.sum(c * direction, axis=1, keepdims=True) * direction
    p = target + rng.uniform(-0.3, 0.3, (n, 3))
    v = rng.normal(0.0, 0.2, (n, 3))
    states = np.concatenate([p, v, p + venv.params.cable_length * direction, v + w], axis=1)
    if dim == 15:
        r = rng.normal(0.0, 0.1, (n, 3)) + [0.0, 0.0, 1.0]
        states = np.concatenate([states, r / np.linalg.norm(r, axis=1, keepdims=True)], axis=1)
    masses = rng.uniform(0.08, 0.4, n)
    options = {"state": states, "load_mass": masses}
    if dim == 15:
        options["attitude_gain"] = rng.uniform(2.0, 9.0, n)
    obs, info = venv.reset(seed=0, options=options)
    for i, env in enumerate(singles):
        single_options = {key: value[i] for key, value in options.items()}
        o, inf = env.reset(seed=i, options=single_options)
        np.testing.assert_allclose(obs[i], o, atol=TOL, rtol=0)
        assert_info_row(info, i, inf)
    ends = {"terminated": 0, "truncated": 0}
    controller = PaperController(PaperGains(), venv.nominal_params)
    noise = np.array([4.0, 0.0, 2.0, 0.02, 0.6, 4.0, 0.0, 2.0])[:n, None]  # calm sub-envs truncate, noisy ones terminate
    pending = np.zeros(n, dtype=bool)  # NEXT_STEP: ended at the previous step, reset by this one
    for step in range(horizon):
        parts = split_observation(obs.astype(np.float64))
        force = controller.force(parts["position_error"], parts["velocity_error"], parts["cable_direction"],
                                 parts["relative_velocity"])
        actions = venv.action_from_force(force) + noise * rng.uniform(-1.0, 1.0, (n, 3))
        obs, reward, terminated, truncated, info = venv.step(actions)
        assert obs.dtype == venv.single_observation_space.dtype and reward.dtype == np.float64
        done = np.zeros(n, dtype=bool)
        for i, env in enumerate(singles):
            if pending[i]:  # NEXT_STEP: this step only resets sub-env i
                o, inf = env.reset()
                assert (reward[i], terminated[i], truncated[i]) == (0.0, False, False)
            else:
                o, r, te, tr, inf = env.step(actions[i])
                assert (te, tr) == (bool(terminated[i]), bool(truncated[i])), (step, i)
                assert r == pytest.approx(reward[i], abs=TOL)
                done[i] = te or tr
                if done[i]:
                    ends["terminated" if te else "truncated"] += 1
            if done[i] and mode == AutoresetMode.SAME_STEP:
                assert info["_final_obs"][i] and info["final_info"]["_termination"][i]
                np.testing.assert_allclose(info["final_obs"][i], o, atol=TOL, rtol=0)
                assert_info_row(info["final_info"], i, inf)
                o, inf = env.reset()
            else:
                assert "final_obs" not in info or info["final_obs"][i] is None
            np.testing.assert_allclose(obs[i], o, atol=TOL, rtol=0)
            assert_info_row(info, i, inf)
            np.testing.assert_allclose(venv.state[i], env.unwrapped.state, atol=TOL, rtol=0)
        pending = done if mode == AutoresetMode.NEXT_STEP else np.zeros(n, dtype=bool)
        if mode == AutoresetMode.DISABLED and done.any():
            with pytest.raises(RuntimeError, match="reset_mask"):
                venv.step(actions)  # an ended sub-env is never stepped on
            obs, info = venv.reset(options={"reset_mask": done})
            for i in np.flatnonzero(done):
                o, inf = singles[i].reset()
                np.testing.assert_allclose(obs[i], o, atol=TOL, rtol=0)
                assert_info_row(info, i, inf)
            assert not info["_tension"][~done].any()  # only the reset rows are reported
    assert ends["terminated"] > 0 and (n == 1 or ends["truncated"] > 0), ends  # both autoreset paths were exercised


def assert_identical(a, b, where: str) -> None:
    """`a` and `b` equal bit for bit (NaN where NaN), with the same dtypes and shapes, through dicts
    and Gymnasium's object arrays of final observations."""
    if isinstance(a, tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_identical(x, y, f"{where}.{i}")
    elif isinstance(a, dict):
        assert set(a) == set(b), (where, set(a) ^ set(b))
        for key in a:
            assert_identical(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert b.dtype == object and [x is None for x in a] == [y is None for y in b], where
        for i, (x, y) in enumerate(zip(a, b)):
            if x is not None:
                assert_identical(x, y, f"{where}[{i}]")
    else:
        a, b = np.asarray(a), np.asarray(b)
        assert (a.dtype, a.shape) == (b.dtype, b.shape), (where, a.dtype, b.dtype, a.shape, b.shape)
        if a.dtype.kind == "f":  # the bits, so that -0.0 and NaN payloads count too
            a, b = (np.ascontiguousarray(x).reshape(-1).view(np.uint8) for x in (a, b))
        assert np.array_equal(a, b), where


ROW_VARIANTS = {
    "default": {},
    # every disturbance: lag, a mass and gain range, battery, wind on both bodies, random kicks, a task
    # whose reference uses cos/sin, float64 observations
    "lag-everything": dict(attitude_gain=(1.5, 4.0), load_mass=(0.3, 0.8), battery_drain_rate=0.02,
                           wind_force=(0.5, -0.3, 0.1), quad_wind_force=(0.2, 0.1, 0.0), random_impulse_rate=1.0,
                           task="circle", observation_dtype=np.float64),
    "hybrid-kicks": dict(cable_model="hybrid", random_impulse_rate=1.0, restitution=0.3, task="square",
                         impulses=[{"time": 0.5, "body": "load", "delta_velocity": (0.0, 0.0, 1.5)}]),
    # v2: episodes and random kicks from the counter-based draws
    "counter-draws": dict(episode_draws="counter", attitude_gain=(1.5, 4.0), load_mass=(0.3, 0.8),
                          random_impulse_rate=1.0, task="velocity"),
}


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
@pytest.mark.parametrize("variant", sorted(ROW_VARIANTS))
@pytest.mark.parametrize("n", [1, 2, 8])
def test_row_by_row_equals_the_batched_arrays_bitwise(n, variant, mode):
    """Small N is stepped row by row on Python floats: every output, the state and the step
    counters equal the batched (N,) array step's bit for bit, through random draws, kicks and
    autoresets (episodes of random actions end within a few dozen steps, or are truncated at 40)."""
    kwargs = dict(ROW_VARIANTS[variant], max_episode_steps=40, autoreset_mode=mode)  # truncations too
    rows, batched = SlungLoadVectorEnv(n, **kwargs), BatchedVectorEnv(n, **kwargs)
    assert rows.row_by_row and not batched.row_by_row
    assert_identical(rows.reset(seed=11), batched.reset(seed=11), "reset")
    rng, ends, events = np.random.default_rng(5), 0, 0
    for t in range(150):
        actions = rng.uniform(-1.0, 1.0, (n, 3)).astype(np.float32)
        out = rows.step(actions)
        assert_identical(out, batched.step(actions), f"step {t}")
        assert_identical(rows.state, batched.state, f"state {t}")
        assert_identical(rows.elapsed_steps, batched.elapsed_steps, f"steps {t}")
        done = out[2] | out[3]
        ends += int(done.sum())
        events += int(out[4]["jerks"].sum()) if "jerks" in out[4] else 0
        if mode == AutoresetMode.DISABLED and done.any():
            assert_identical(rows.reset(options={"reset_mask": done}), batched.reset(options={"reset_mask": done}),
                             f"reset {t}")
    assert ends >= 3 * n  # autoresets happened
    assert variant != "hybrid-kicks" or events > 0  # and the hybrid cable jerked
    assert_identical(rows.episode_params, batched.episode_params, "params")


def test_one_sub_env_seeded_like_the_single_env_draws_the_same_episodes():
    kwargs = dict(load_mass=(0.1, 0.3), attitude_gain=(2.0, 6.0), random_impulse_rate=3.0, task="velocity")
    venv = SlungLoadVectorEnv(1, **kwargs)
    env = SlungLoadEnv(**kwargs)
    obs_v, info_v = venv.reset(seed=42)
    obs_s, info_s = env.reset(seed=42)
    np.testing.assert_array_equal(obs_v[0], obs_s)
    assert info_v["load_mass"][0] == info_s["load_mass"] and info_v["attitude_gain"][0] == info_s["attitude_gain"]
    action = env.action_from_force([0.1, 0.0, 15.8])
    for _ in range(100):  # random kicks use the same stream
        o_v = venv.step(action[None, :])[0]
        o_s = env.step(action)[0]
        np.testing.assert_allclose(o_v[0], o_s, atol=TOL, rtol=0)


def test_same_seed_same_batch_rollout_and_per_sub_env_sampling():
    kwargs = dict(load_mass=(0.1, 0.3), attitude_gain=(2.0, 6.0), random_impulse_rate=1.0)
    runs = []
    for _ in range(2):
        venv = SlungLoadVectorEnv(16, **kwargs)
        obs, info = venv.reset(seed=3)
        out = [obs]
        for _ in range(30):
            out.append(venv.step(np.full((16, 3), 0.02))[0])
        runs.append((np.array(out), info["load_mass"], info["attitude_gain"]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    masses, gains = runs[0][1], runs[0][2]
    assert len(np.unique(masses)) == 16 and np.all((0.1 <= masses) & (masses <= 0.3))
    assert len(np.unique(gains)) == 16 and np.all((2.0 <= gains) & (gains <= 6.0))
    np.testing.assert_array_equal(venv.load_mass, masses)
    # Each sub-env's physics uses its own mass: hover thrust of sub-env i holds only sub-env i.
    venv = SlungLoadVectorEnv(4, load_mass=(0.1, 0.4))
    venv.reset(seed=0, options={"state": dynamics.hover_state((0.0, 0.0, 0.5))})
    m = venv.load_mass
    force = np.stack([np.zeros(4), np.zeros(4), (venv.params.quad_mass + m) * venv.params.gravity], axis=1)
    for _ in range(50):
        venv.step(venv.action_from_force(force))
    np.testing.assert_allclose(venv.state, np.tile(dynamics.hover_state((0.0, 0.0, 0.5)), (4, 1)), atol=1e-12)


@pytest.mark.parametrize("env_id", sorted(slungload_gym.ENV_IDS))
def test_make_vec_with_vector_entry_point(env_id):
    venv = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(venv.unwrapped, SlungLoadVectorEnv)
    assert venv.metadata["autoreset_mode"] == venv.autoreset_mode == AutoresetMode.NEXT_STEP  # Gymnasium's default
    for mode in MODES:  # chosen through make_vec's kwargs, by enum or by name
        for value in (mode, mode.name.lower()):
            chosen = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode=value)
            assert chosen.autoreset_mode == chosen.metadata["autoreset_mode"] == mode
    with pytest.raises(ValueError, match="autoreset_mode"):
        SlungLoadVectorEnv(2, autoreset_mode="sometimes")
    assert venv.unwrapped.max_episode_steps == gym.spec(env_id).max_episode_steps
    assert venv.unwrapped.task.name == slungload_gym.ENV_IDS[env_id][0]
    obs, info = venv.reset(seed=0)
    assert obs.shape == (3, 12) and venv.observation_space.contains(obs)
    short = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", max_episode_steps=4,
                         attitude_gain=5.0, autoreset_mode="same_step")
    obs, _ = short.reset(seed=1)
    assert obs.shape == (2, 15)
    hover = short.unwrapped.action_from_force([0.0, 0.0, short.unwrapped.nominal_params.hover_force])
    flags = [short.step(np.tile(hover, (2, 1)))[3].tolist() for _ in range(5)]
    assert flags == [[False, False]] * 3 + [[True, True], [False, False]]


def test_make_vec_truncates_at_the_same_step_as_the_single_env():
    venv = gym.make_vec("slungload_gym/SlungLoad-v1", num_envs=3, vectorization_mode="vector_entry_point",
                        autoreset_mode="same_step")
    single = gym.make("slungload_gym/SlungLoad-v1")
    controller = PaperController(PaperGains(), venv.unwrapped.nominal_params)
    obs, _ = venv.reset(seed=5)
    xi = np.zeros(3)
    single.reset(seed=0)
    first_truncation_vector = first_truncation_single = None
    for k in range(1, 502):
        parts = split_observation(obs.astype(np.float64))
        force = controller.force(parts["position_error"], parts["velocity_error"], parts["cable_direction"],
                                 parts["relative_velocity"], xi)
        xi = xi + venv.unwrapped.dt * controller.integral_rate(parts["position_error"])
        obs, _, terminated, truncated, info = venv.step(venv.unwrapped.action_from_force(force))
        assert not terminated.any()
        if truncated.any() and first_truncation_vector is None:
            first_truncation_vector = k
            assert truncated.all() and np.all(info["time"] == 0.0)  # autoreset: the new episodes' t = 0
            xi[:] = 0.0
        _, _, te, tr, _ = single.step(single.unwrapped.action_from_force([0.0, 0.0, 15.57]))
        if tr and first_truncation_single is None:
            first_truncation_single = k
    assert first_truncation_vector == first_truncation_single == 500


def test_autoreset_structure_and_reset_mask():
    venv = SlungLoadVectorEnv(4, max_episode_steps=3, autoreset_mode="same_step")
    obs0, info0 = venv.reset(seed=0)
    assert all(info0[f"_{key}"].all() for key in ("tension", "termination"))
    actions = np.zeros((4, 3))
    for _ in range(2):
        obs, _, terminated, truncated, info = venv.step(actions)
        assert "final_obs" not in info and not (terminated | truncated).any()
    obs, reward, terminated, truncated, info = venv.step(actions)
    assert truncated.all() and not terminated.any()
    assert info["final_obs"].dtype == object and info["_final_obs"].all()
    assert info["final_info"]["_time"].all() and np.allclose(info["final_info"]["time"], 0.06)
    assert np.all(info["time"] == 0.0) and np.all(venv.elapsed_steps == 0)
    # The returned obs after the end is the new episode's first obs, not the final one.
    assert not np.allclose(np.stack(info["final_obs"]), obs)
    # Partial reset.
    venv = SlungLoadVectorEnv(4)
    venv.reset(seed=1)
    for _ in range(5):
        venv.step(np.full((4, 3), 0.1))
    before = venv.state
    mask = np.array([True, False, True, False])
    obs, info = venv.reset(options={"reset_mask": mask})
    after = venv.state
    np.testing.assert_array_equal(after[~mask], before[~mask])
    assert not np.allclose(after[mask], before[mask])
    np.testing.assert_array_equal(info["_tension"], mask)
    np.testing.assert_array_equal(venv.elapsed_steps, [0, 5, 0, 5])


def test_vector_env_bad_input_raises():
    venv = SlungLoadVectorEnv(3)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((3, 3)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"sub-env\(s\) \[1\]"):
        venv.step(np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="allowed keys"):
        venv.reset(options={"target_position": (0, 0, 1)})
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.ones(2, dtype=bool)})
    with pytest.raises(ValueError, match="shape"):
        venv.reset(options={"state": np.zeros((2, 12))})
    bad = np.tile(dynamics.hover_state((0.0, 0.0, 0.5)), (3, 1))
    bad[2, 8] += 0.01
    with pytest.raises(ValueError, match="cable length"):
        venv.reset(options={"state": bad})
    with pytest.raises(ValueError, match="load_mass"):
        venv.reset(options={"load_mass": [0.1, -0.2, 0.3]})
    with pytest.raises(ValueError, match="int seed"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="num_envs"):
        SlungLoadVectorEnv(0)
    with pytest.raises(ValueError, match="max_episode_steps"):
        SlungLoadVectorEnv(2, max_episode_steps=0)


def test_vector_non_finite_rows_keep_their_last_observation():
    # Sub-env 1's attitude gain is far past RK4's stability limit: it overflows in one period.
    venv = SlungLoadVectorEnv(3, max_episode_steps=100, attitude_gain=3.0, autoreset_mode="same_step")
    states = np.tile(dynamics.hover_state((0.0, 0.0, 0.5), augmented=True), (3, 1))
    obs0, _ = venv.reset(seed=0, options={"state": states, "attitude_gain": np.array([3.0, 1e6, 3.0])})
    obs, reward, terminated, _, info = venv.step(np.tile([1.0, -1.0, 1.0], (3, 1)))
    np.testing.assert_array_equal(terminated, [False, True, False])
    assert info["final_info"]["termination"][1] == TERMINATION_CODES["non_finite"] and reward[1] == 0.0
    np.testing.assert_array_equal(info["final_obs"][1], obs0[1])
    for value in list(info.values()) + list(info["final_info"].values()):
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            assert np.all(np.isfinite(value))
    assert np.all(np.isfinite(obs)) and venv.observation_space.contains(obs)


def test_vector_set_state_and_accessors():
    venv = SlungLoadVectorEnv(2, task="circle")
    venv.reset(seed=0)
    x = np.tile(dynamics.hover_state((1.0, 0.0, 0.5)), (2, 1))
    obs = venv.set_state(x)
    np.testing.assert_array_equal(venv.state, x)
    np.testing.assert_allclose(obs[:, 0:3], 0.0, atol=1e-7)  # the circle starts at (1, 0, 0.5)
    p_ref, v_ref = venv.reference()
    assert p_ref.shape == v_ref.shape == (2, 3)
    assert venv.thrust_efficiency.shape == (2,) and np.all(venv.thrust_efficiency == 1.0)
    assert math.isclose(v_ref[0, 1], 2 * math.pi / 10.0)
