"""Bad input is refused at the boundary with a ValueError that names the parameter, and nothing
non-finite ever leaves the envs (observations, rewards, infos), whatever the magnitudes."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import slungload_gym
from slungload_gym import SlungLoadEnv, SlungLoadParams, SlungLoadVectorEnv, dynamics

HOVER_ID = next(iter(slungload_gym.ENV_IDS))


def assert_all_finite_numeric(obs, reward, info, space) -> None:
    assert np.all(np.isfinite(obs)) and space.contains(obs)
    assert np.all(np.isfinite(reward))
    for key, value in info.items():
        if isinstance(value, dict):  # final_info
            assert_all_finite_numeric(obs, reward, {k: v for k, v in value.items()}, space)
            continue
        if key in ("final_obs",):
            continue
        assert isinstance(value, (np.ndarray, np.generic)), (key, type(value))
        assert value.dtype.kind in "fiub", (key, value.dtype)
        assert np.all(np.isfinite(value)), key


# --- each reproduction from the issue --------------------------------------------------------

CONSTRUCTOR_CASES = [
    # (kwargs, the parameter the message must name)
    ({"initial_position_range": 1e16}, "initial_position_range"),
    ({"task_kwargs": {"target": (1e16,) * 3}}, "target"),
    ({"initial_velocity_range": 1e308}, "initial_velocity_range"),
    ({"load_mass": 1e300}, "load_mass"),
    ({"effort_weight": 1e308}, "effort_weight"),
    ({"observation_velocity_bound": 1e39}, "observation_velocity_bound"),
    ({"max_position_error": 6.7e153}, "max_position_error"),
    ({"max_position_error": 1e300}, "max_position_error"),
    ({"vertical_force_ratio": 1.0}, "vertical_force_ratio"),
    ({"vertical_force_ratio": "ab"}, "vertical_force_ratio"),
    ({"impulses": [{"time": None, "delta_velocity": (1, 0, 0)}]}, r"impulses\[0\]\['time'\]"),
    ({"impulses": [{"time": "abc", "delta_velocity": (1, 0, 0)}]}, r"impulses\[0\]\['time'\]"),
    ({"impulses": [{"time": True, "delta_velocity": (1, 0, 0)}]}, r"impulses\[0\]\['time'\]"),
    ({"impulses": [{"time": 1.0, "delta_velocity": (1e300, 0, 0)}]}, r"impulses\[0\]\['delta_velocity'\]"),
    ({"render_fps": "abc"}, "render_fps"),
    ({"render_fps": True}, "render_fps"),
    ({"task_kwargs": "str"}, "task_kwargs"),
    ({"control_period": 5e-324}, "control_period"),
    ({"load_mass": "0.2"}, "load_mass"),
    ({"load_mass": True}, "load_mass"),
    ({"load_mass": (0.1, "0.3")}, "load_mass high"),
    ({"observation_dtype": None}, "observation_dtype"),
    ({"attitude_gain": 1e300}, "attitude_gain"),
    ({"wind_force": (1e300, 0.0, 0.0)}, "wind_force"),
    ({"wind_force": (1j, 0.0, 0.0)}, "wind_force"),
    ({"random_impulse_scale": 1e300}, "random_impulse_scale"),
    ({"substeps": True}, "substeps"),
    ({"task": 3}, "task"),
    ({"params": SlungLoadParams}, "params"),
]


@pytest.mark.parametrize("kwargs, name", CONSTRUCTOR_CASES, ids=[str(c[0])[:60] for c in CONSTRUCTOR_CASES])
@pytest.mark.parametrize("make", [SlungLoadEnv, lambda **kw: SlungLoadVectorEnv(2, **kw)], ids=["single", "vector"])
def test_constructor_refuses_bad_values_by_name(make, kwargs, name):
    with pytest.raises(ValueError, match=name):
        make(**kwargs)


@pytest.mark.parametrize("field, value", [("cable_length", 1e-20), ("cable_length", 1e300), ("load_mass", 1e300),
                                          ("quad_mass", 1e-30), ("gravity", 1e300), ("load_mass", "0.2"),
                                          ("gravity", True), ("quad_mass", 1 + 2j)])
def test_params_refuse_values_whose_derived_quantities_break(field, value):
    with pytest.raises(ValueError, match=f"SlungLoadParams.{field}"):
        SlungLoadParams(**{field: value})


@pytest.mark.parametrize("options, name", [
    ({"target": [1e16] * 3}, "target"),
    ({"target": ["0", "0", "1"]}, "target"),
    ({"load_mass": True}, "load_mass"),
    ({"load_mass": 1e300}, "load_mass"),
    ({"load_mass": "0.2"}, "load_mass"),
    ({"attitude_gain": 2.0}, "attitude_gain"),
    ({"state": np.full(12, 1e16)}, "state"),
    ("str", "reset options"),
    ([("target", (0, 0, 1))], "reset options"),
])
def test_reset_options_refused_by_name(options, name):
    env = SlungLoadEnv()
    venv = SlungLoadVectorEnv(2)
    with pytest.raises(ValueError, match=name):
        env.reset(seed=0, options=options)
    with pytest.raises(ValueError, match=name):
        venv.reset(seed=0, options=options)


@pytest.mark.parametrize("action", [
    ["0.1", "0.2", "0.3"],
    np.array([0.1, 0.2, 0.3]) + 1j,
    np.ma.masked_array([0.1, 0.2, 0.3], mask=[False, True, False]),
    [True, False, True],
    np.array([0.1, np.nan, 0.0]),
    [0.0, math.inf, 0.0],
    "abc",
    None,
    [object(), 0.0, 0.0],
])
def test_non_real_actions_refused(action):
    env = SlungLoadEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)
    venv = SlungLoadVectorEnv(2)
    venv.reset(seed=0)
    batched = action if action is None or isinstance(action, str) else np.ma.stack([action, action]) \
        if isinstance(action, np.ma.MaskedArray) else [action, action]
    with pytest.raises(ValueError, match="action"):
        venv.step(batched)


def test_longdouble_and_integer_actions_become_float64():
    ref, env = SlungLoadEnv(), SlungLoadEnv()
    ref.reset(seed=3)
    env.reset(seed=3)
    action = np.array([0.25, -0.5, 0.125])
    for kind in (np.longdouble, np.float16, np.int64):
        a = (action * 8).astype(kind) / 8 if kind is not np.int64 else np.zeros(3, dtype=np.int64)
        expected = ref.step(np.asarray(a, dtype=np.float64))
        got = env.step(a)
        np.testing.assert_array_equal(got[0], expected[0])
        assert got[1] == expected[1]
        # the state stays Python floats (a longdouble state would run 3x slower and leak its dtype)
        assert all(type(c) is float for c in env.unwrapped.episode_state.x)
    venv = SlungLoadVectorEnv(2)
    venv.reset(seed=0)
    venv.step(np.zeros((2, 3), dtype=np.longdouble))
    assert all(c.dtype == np.float64 for c in venv.episode_state.x)


def test_masked_array_without_masked_entries_is_its_data():
    env, ref = SlungLoadEnv(), SlungLoadEnv()
    env.reset(seed=1)
    ref.reset(seed=1)
    data = np.array([0.1, -0.2, 0.3])
    np.testing.assert_array_equal(env.step(np.ma.masked_array(data))[0], ref.step(data)[0])


# --- nothing non-finite leaves: extreme but accepted values -------------------------------------

def test_large_kick_with_large_velocity_bound_stays_finite_and_inside_the_box():
    env = SlungLoadEnv(observation_velocity_bound=1e3,
                       impulses=[{"time": 0.04, "body": "quad", "delta_velocity": (1e3, 0.0, 0.0)}])
    obs, info = env.reset(seed=0)
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert_all_finite_numeric(obs, reward, info, env.observation_space)
        if terminated:
            break


def test_infos_are_numeric_numpy_values_in_both_envs():
    env = gym.make(HOVER_ID, attitude_gain=3.0, battery_drain_rate=0.01)
    obs, info = env.reset(seed=0)
    assert_all_finite_numeric(obs, 0.0, info, env.observation_space)
    assert info["termination"].dtype == np.int64
    venv = gym.make_vec(HOVER_ID, num_envs=3, vectorization_mode="vector_entry_point", max_episode_steps=5,
                        autoreset_mode="same_step")
    obs, info = venv.reset(seed=0)
    ended = 0
    for _ in range(6):
        obs, reward, terminated, truncated, info = venv.step(venv.action_space.sample())
        assert_all_finite_numeric(obs, reward, info, venv.observation_space)
        assert info["termination"].dtype == np.int64
        ended += "final_info" in info
    assert ended  # the final infos were checked too


@pytest.mark.parametrize("options", [{}, {"cable_model": "hybrid"}], ids=["taut", "hybrid"])
def test_info_entries_follow_info_spec_in_every_shell(options):
    """The single env builds its info as a dict display (its hot path) and the vector env from
    the same values: both must have info_spec's names, in its order, with its kinds."""
    from slungload_gym import functional
    from slungload_gym.core import EnvConfig

    spec = functional.info_spec(EnvConfig.from_options(dict(options)))
    env = gym.make(HOVER_ID, **options)
    env.reset(seed=0)
    *_, info = env.step(env.action_space.sample())
    assert [(key, type(value)) for key, value in info.items()] == \
        [(key, {"f": np.float64, "i": np.int64, "v": np.ndarray}[kind]) for key, kind in spec]
    assert info["cable_angles"].shape == (2,) and info["reference_position"].shape == (3,)
    venv = gym.make_vec(HOVER_ID, num_envs=2, vectorization_mode="vector_entry_point", **options)
    venv.reset(seed=0)
    *_, vinfo = venv.step(venv.action_space.sample())
    assert [key for key in vinfo if not key.startswith("_")] == [key for key, _ in spec]
    for key, kind in spec:
        assert vinfo[key].dtype == (np.int64 if kind == "i" else np.float64), key
        assert vinfo[key].shape == (2,) + np.shape(info[key]), key


EXTREMES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 5e-324, 1e-300, 1e-20, 1e-6, 1e3, 1e4, 1e6, 1e16, 1e39, 1e154, 1e300, 1.8e308,
                     -1e300, -1.0]),
)
SCALAR_OPTIONS = ["control_period", "battery_drain_rate", "min_thrust_efficiency", "random_impulse_rate",
                  "random_impulse_scale", "initial_position_range", "initial_swing_range", "initial_velocity_range",
                  "position_weight", "velocity_weight", "swing_weight", "effort_weight", "alive_bonus",
                  "max_cable_angle", "max_position_error", "horizontal_force_ratio", "observation_velocity_bound",
                  "load_mass", "attitude_gain", "render_fps"]
VECTOR_OPTIONS = ["wind_force", "quad_wind_force", "task_target"]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(SCALAR_OPTIONS + VECTOR_OPTIONS), value=EXTREMES, seed=st.integers(0, 2**16))
def test_extreme_magnitudes_are_refused_or_stay_finite(name, value, seed):
    if name in VECTOR_OPTIONS:
        kwargs = {"task_kwargs": {"target": (value, 0.0, 0.5)}} if name == "task_target" else {name: (value, 0.0, 0.0)}
    else:
        kwargs = {name: value}
    try:
        env = SlungLoadEnv(**kwargs)
    except ValueError as error:
        assert name.split("_target")[0].replace("task", "target") in str(error) or name in str(error)
        return
    obs, info = env.reset(seed=seed)
    assert_all_finite_numeric(obs, 0.0, info, env.observation_space)
    env.action_space.seed(seed)
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert_all_finite_numeric(obs, reward, info, env.observation_space)
        if terminated:
            obs, info = env.reset()


@settings(max_examples=40, deadline=None)
@given(scale=st.sampled_from([1e3, 1e4, 1e6, 1e16, 1e300]), axis=st.integers(0, 11))
def test_extreme_states_are_refused_or_stay_finite(scale, axis):
    x = dynamics.hover_state((0.0, 0.0, 0.5))
    x[axis] += scale
    env = SlungLoadEnv()
    env.reset(seed=0)
    try:
        obs = env.set_state(x)
    except ValueError as error:
        assert "state" in str(error)
        return
    assert np.all(np.isfinite(obs))


def test_unknown_options_are_refused_by_name_in_every_engine():
    import inspect

    from slungload_gym.core import EnvConfig

    # The options are declared once (EnvConfig) and the env's signature is built from them.
    assert [p for p in inspect.signature(SlungLoadEnv).parameters][:-2] == list(EnvConfig.option_names())
    for make in (SlungLoadEnv, lambda **kw: SlungLoadVectorEnv(2, **kw),
                 lambda **kw: gym.make(HOVER_ID, **kw)):
        with pytest.raises(ValueError, match="load_mas"):
            make(load_mas=0.2)
        with pytest.raises(TypeError, match="unexpected keyword argument 'frameskip'"):  # clients rely on it
            make(frameskip=2)
