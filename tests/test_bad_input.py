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
from slungload_gym.bodies import flatten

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
        assert all(type(c) is float for c in flatten(env.unwrapped.episode_state.x))
    venv = SlungLoadVectorEnv(2)
    venv.reset(seed=0)
    venv.step(np.zeros((2, 3), dtype=np.longdouble))
    assert all(c.dtype == np.float64 for c in flatten(venv.episode_state.x))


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
    from slungload_gym.config import EnvConfig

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

    from slungload_gym.config import EnvConfig

    # The options are declared once (EnvConfig) and the env's signature is built from them.
    assert [p for p in inspect.signature(SlungLoadEnv).parameters][:-2] == list(EnvConfig.option_names())
    for make in (SlungLoadEnv, lambda **kw: SlungLoadVectorEnv(2, **kw),
                 lambda **kw: gym.make(HOVER_ID, **kw)):
        with pytest.raises(ValueError, match="load_mas"):
            make(load_mas=0.2)
        with pytest.raises(TypeError, match="unexpected keyword argument 'frameskip'"):  # clients rely on it
            make(frameskip=2)


# =============================================================================================
# The table: every option, reset option, action and torch-specific input, each against the bad
# values of every kind (NaN, inf, negative, zero, wrong type, bool, wrong shape, 0-d array, numpy
# scalar, huge, tiny) and the valid edge values. A refusal must be a ValueError naming the
# parameter; a valid input must be accepted, and nothing the env returns (observation, reward,
# info) may be non-finite. Built systematically below; the counts are checked at the end.
# =============================================================================================

import decimal
import fractions
import re
from typing import Any, Callable, NamedTuple

from gymnasium.vector import AutoresetMode

from slungload_gym.disturbances import Impulse
from slungload_gym.vectorize import make_vector_env

try:
    import torch

    from slungload_gym.torch_env import TorchSlungLoadVectorEnv
except ModuleNotFoundError:  # the numpy part of the table still runs
    torch = None

TINY = 5e-324
N_ENVS = 2


class Case(NamedTuple):
    family: str
    label: str
    run: Callable[[], Any]  # returns the outputs to check, or raises
    name: str | None  # the parameter a refusal must name (a regex); None: the input is valid


def _numpy(value: Any) -> Any:
    if torch is not None and isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    return value


def _assert_finite(value: Any, where: str) -> None:
    value = _numpy(value)
    if isinstance(value, dict):
        for key, item in value.items():
            _assert_finite(item, f"{where}[{key!r}]")
    elif isinstance(value, np.ndarray) and value.dtype == object:
        for item in value.ravel():
            if item is not None:
                _assert_finite(item, where)
    else:
        array = np.asarray(value)
        assert array.dtype.kind in "fiub", (where, array.dtype)
        assert np.all(np.isfinite(array)), where


def _check_outputs(outputs: list) -> None:
    for i, (obs, reward, info, space) in enumerate(outputs):
        _assert_finite(obs, f"obs {i}")
        _assert_finite(reward, f"reward {i}")
        _assert_finite(info, f"info {i}")
        obs = _numpy(obs)
        assert np.all(obs >= space.low) and np.all(obs <= space.high), f"obs {i} outside its Box"


def _rollout(env: Any, steps: int = 3, seed: Any = 0, options: Any = None, actions: Any = None) -> list:
    obs, info = env.reset(seed=seed, options=options)
    space = env.observation_space
    out = [(obs, 0.0, info, space)]
    env.action_space.seed(0)
    for k in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample() if actions is None
                                                              else actions)
        out.append((obs, reward, info, space))
        if isinstance(env, SlungLoadEnv) and terminated:
            obs, info = env.reset()
            out.append((obs, 0.0, info, space))
    return out


def _single(**kw):
    return SlungLoadEnv(**kw)


def _vector(**kw):
    return SlungLoadVectorEnv(N_ENVS, **kw)


def _torch(**kw):
    return TorchSlungLoadVectorEnv(N_ENVS, **kw)  # eager (compile=False): the table must run fast


ENV_KINDS = {"single": _single, "vector": _vector}
if torch is not None:
    ENV_KINDS["torch"] = _torch


def _construct(kind: str, kwargs: dict, steps: int = 3) -> Callable[[], list]:
    return lambda: _rollout(ENV_KINDS[kind](**kwargs), steps)


# --- the kinds of bad value --------------------------------------------------------------------

class _Opaque:
    def __repr__(self) -> str:
        return "<object>"


def _bad_numbers(typical: float, lo: float | None, lo_incl: bool, hi: float | None, hi_incl: bool,
                 none_valid: bool) -> list:
    """Bad values of every kind for a real-number option with the range (lo, hi)."""
    bad = [math.nan, math.inf, -math.inf, np.float64(math.nan), np.array(math.inf), np.float32("nan"),
           "0.5", b"1", "nan", 1j, complex(typical, 0.0), True, False, np.True_, [typical] * 3,
           np.array([typical] * 3), np.ones((2, 2)) * typical, {}, _Opaque(), set(),
           np.ma.masked_array(typical, mask=True), np.timedelta64(1, "s"), decimal.Decimal("0.5"), 10 ** 400,
           np.str_("1"), np.array([])]
    if not none_valid:
        bad.append(None)
    if lo is not None:
        bad += [lo] if not lo_incl else []
        bad += [-1.0, -1e300, np.float64(-1.0)] if lo >= 0.0 else []
        bad += [lo / 2.0, TINY] if lo > 0.0 else [-TINY]
    if hi is not None:
        bad += [hi] if not hi_incl else []
        bad += [hi * 2.0, 1e300, 1.7e308, np.float64(1e300)]
    return bad


def _valid_numbers(typical: float, lo: float | None, lo_incl: bool, hi: float | None, hi_incl: bool) -> list:
    valid = [typical, np.float64(typical), np.float32(typical), np.array(typical), np.array(typical, np.float32),
             np.longdouble(typical)]
    if float(typical) == int(typical):
        valid += [int(typical), np.int64(int(typical)), np.array(int(typical))]
    if lo is not None and hi is not None and lo <= 0.5 <= hi:
        valid.append(fractions.Fraction(1, 2))
    if lo is not None:
        valid += [lo] if lo_incl else [TINY if lo == 0.0 else lo * (1 + 1e-12)]
    if hi is not None:
        valid += [hi] if hi_incl else [hi * (1 - 1e-9)]
    return valid


# name: (typical, lo, lo inclusive, hi, hi inclusive, None valid, extra kwargs, extra bad, extra valid)
NUMBER_OPTIONS = {
    "control_period": (0.02, 1e-6, True, 10.0, True, False, {}, [], [0.05]),
    "battery_drain_rate": (0.1, 0.0, True, 1e6, True, False, {}, [], []),
    "min_thrust_efficiency": (0.5, 0.0, True, 1.0, True, False, {"battery_drain_rate": 1.0}, [], []),
    "random_impulse_rate": (1.0, 0.0, True, 1e6, True, False, {}, [], []),
    "random_impulse_scale": (0.5, 0.0, True, 1e3, True, False, {"random_impulse_rate": 5.0}, [], []),
    "initial_position_range": (0.5, 0.0, True, 1e4, True, True, {}, [], []),
    "initial_swing_range": (0.3, 0.0, True, math.pi / 2, False, True, {}, [], []),
    "initial_velocity_range": (0.1, 0.0, True, 1e3, True, True, {}, [], []),
    "position_weight": (1.0, 0.0, True, 1e6, True, False, {}, [], []),
    "velocity_weight": (0.1, 0.0, True, 1e6, True, False, {}, [], []),
    "swing_weight": (1.0, 0.0, True, 1e6, True, False, {}, [], []),
    "effort_weight": (0.1, 0.0, True, 1e6, True, False, {}, [], []),
    "alive_bonus": (1.0, 0.0, False, 1e6, True, False, {}, [], []),
    "max_cable_angle": (1.0, 0.0, False, math.pi, True, False, {}, [], []),
    "max_position_error": (3.0, 0.0, False, 1e4, True, False, {}, [], []),
    # Its lower end is the paper controller's range (0.584·F̂), checked with the force box.
    "horizontal_force_ratio": (0.75, None, False, 1e3, True, False, {}, [0.0, -1.0, 0.5, TINY], [0.6]),
    "observation_velocity_bound": (50.0, 0.0, False, 1e3, True, False, {}, [], []),
    "restitution": (0.5, 0.0, True, 1.0, True, False, {"cable_model": "hybrid"}, [], []),
    "load_mass": (0.2, 1e-4, True, 1e4, True, True, {}, [], []),
    "attitude_gain": (3.0, 0.0, False, 1e6, True, True, {}, [], []),
    "render_fps": (30.0, 0.0, False, 1e4, True, True, {}, [], []),
}

# task_kwargs numbers: (task, typical, lo, lo inclusive, hi, hi inclusive, the name in messages)
TASK_NUMBERS = {
    "target_range": ("hover", 0.5, 0.0, True, 1e4 - 0.5, True, "target_range"),  # the default target's z = 0.5
    "radius": ("circle", 1.0, 0.0, True, 1e4 / 10.0, True, "radius"),
    "period": ("circle", 10.0, 2 * math.pi * 1.0 / 1e3, True, None, False, "period"),
    "segment_duration": ("square", 10.0, 1e-6, True, None, False, "segment_duration"),
    "max_speed": ("velocity", 0.5, 0.0, True, 1e3, True, "max_speed"),
    "max_vertical_speed": ("velocity", 0.2, 0.0, True, 1e3, True, "max_vertical_speed"),
}


def _bad_vectors(max_abs: float, none_valid: bool = False) -> list:
    bad = [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, -math.inf), (1e300, 0.0, 0.0),
           (max_abs * 1.01, 0.0, 0.0), (0.0, -max_abs * 1.01, 0.0), (True, 0.0, 0.0), (0.0, False, 0.0),
           (np.True_, 0, 0), [np.array(True), 0.0, 0.0], ("1", 0.0, 0.0), "abc", (1j, 0.0, 0.0),
           np.array([0.0, 0.0, 1j]), (0.0, 0.0), (0.0, 0.0, 0.0, 0.0), [[0.0, 0.0, 0.0]], 0.0, np.array(0.0),
           np.float64(1.0), {}, np.array([True, False, True]), np.array([0.0, None, 0.0], dtype=object),
           np.ma.masked_array([0.0, 0.0, 0.0], mask=[False, True, False]), (_Opaque(), 0.0, 0.0)]
    if not none_valid:
        bad.append(None)
    return bad


def _valid_vectors(max_abs: float, typical: tuple) -> list:
    return [typical, list(typical), np.array(typical), np.array(typical, np.float32), np.array([1, 0, 1]),
            tuple(np.float64(c) for c in typical), (max_abs, 0.0, 0.0), (0.0, -max_abs, 0.0),
            np.ma.masked_array(typical), np.array(typical, np.longdouble), np.array([0, 0, 1], np.int8)]


VECTOR_OPTIONS = {  # name: (where, max_abs, typical, the name in messages, None valid)
    "wind_force": (None, 1e5, (0.5, 0.0, 0.0), "wind_force", False),
    "quad_wind_force": (None, 1e5, (0.0, 0.3, 0.0), "quad_wind_force", False),
    "target": ("hover", 1e4, (0.0, 0.0, 1.0), "target", False),
    "center": ("circle", 1e4 - 1.0, (0.0, 0.0, 1.0), "center|radius", False),  # center ± the default radius 1
    "origin": ("velocity", 1e4, (0.0, 0.0, 1.0), "origin", False),
    "velocity": ("velocity", 1e3, (0.1, 0.0, 0.0), "velocity", True),
}


def _option_kwargs(name: str, where: str | None, value: Any) -> dict:
    if where is None:
        return {name: value}
    return {"task": where, "task_kwargs": {name: value}}


def constructor_cases() -> list[Case]:
    cases = []

    def add(family, label, kwargs, name, kinds=tuple(ENV_KINDS), steps=3):
        for kind in kinds:
            cases.append(Case(f"constructor/{kind}/{family}", f"{kind}:{label}", _construct(kind, kwargs, steps),
                              name))

    for option, (typical, lo, lo_incl, hi, hi_incl, none_valid, base, extra_bad, extra_valid) in NUMBER_OPTIONS.items():
        for value in _bad_numbers(typical, lo, lo_incl, hi, hi_incl, none_valid) + extra_bad:
            add("numbers", f"{option}={value!r}", {**base, option: value}, option)
        for value in _valid_numbers(typical, lo, lo_incl, hi, hi_incl) + extra_valid + ([None] if none_valid else []):
            add("numbers", f"{option}={value!r}", {**base, option: value}, None)
    for option, (task, typical, lo, lo_incl, hi, hi_incl, name) in TASK_NUMBERS.items():
        for value in _bad_numbers(typical, lo, lo_incl, hi, hi_incl, False):
            add("task_kwargs", f"{task}.{option}={value!r}", {"task": task, "task_kwargs": {option: value}}, name)
        for value in _valid_numbers(typical, lo, lo_incl, hi, hi_incl):
            add("task_kwargs", f"{task}.{option}={value!r}", {"task": task, "task_kwargs": {option: value}}, None)
    for option, (where, max_abs, typical, name, none_valid) in VECTOR_OPTIONS.items():
        for value in _bad_vectors(max_abs, none_valid):
            add("vectors", f"{option}={value!r}", _option_kwargs(option, where, value), name)
        for value in _valid_vectors(max_abs, typical) + ([None] if none_valid else []):
            add("vectors", f"{option}={value!r}", _option_kwargs(option, where, value), None)

    # Ranges: vertical_force_ratio (low, high), and the per-episode draws of load_mass / attitude_gain.
    for value in [1.0, (2.0, 0.05), (0.05,), (0.05, 2.0, 3.0), (math.nan, 2.0), (0.05, math.inf), (True, 2.0),
                  (0.05, "2"), (0.0, 2.0), (-1.0, 2.0), (0.05, 1e300), "ab", None, (0.9, 2.0), (0.05, 1.0),
                  np.array(1.0), (1j, 2.0), {0.05, 2.0}, [[0.05, 2.0]]]:
        add("ranges", f"vertical_force_ratio={value!r}", {"vertical_force_ratio": value}, "vertical_force_ratio")
    for value in [(0.05, 2.0), [0.05, 2.0], np.array([0.05, 2.0]), (0.01, 1e3), (np.float32(0.05), 2),
                  (0.8, 1.2), (0.5, 2.0)]:
        add("ranges", f"vertical_force_ratio={value!r}", {"vertical_force_ratio": value}, None)
    for option, (low, high, top) in {"load_mass": (0.1, 0.3, 1e4), "attitude_gain": (2.0, 5.0, 1e6)}.items():
        for value in [(high, low), (low,), (low, high, high), (low, math.nan), (low, 1e300), (True, high),
                      (low, str(high)), (0.0, high), (-low, high), ((low,), high), np.array([[low, high]]),
                      (low, 1j), (low, top * 2)]:
            add("ranges", f"{option}={value!r}", {option: value}, option)
        for value in [(low, high), [low, high], np.array([low, high]), (low, low), (np.float32(low), high),
                      (1e-4 if option == "load_mass" else TINY, top)]:
            add("ranges", f"{option}={value!r}", {option: value}, None)

    # Names and flags.
    for value in ["TAUT", "rigid", "", 1, None, True, ("taut",)]:
        add("choices", f"cable_model={value!r}", {"cable_model": value}, "cable_model")
    for value in ["taut", "hybrid"]:
        add("choices", f"cable_model={value!r}", {"cable_model": value}, None)
    for value in ["Counter", "philox", "", 1, None, True, ("counter",)]:
        add("choices", f"episode_draws={value!r}", {"episode_draws": value}, "episode_draws")
    for value in ["legacy", "counter"]:
        add("choices", f"episode_draws={value!r}", {"episode_draws": value}, None)
    for value in ["Hover", "spiral", "", 3, None, True, object]:
        add("choices", f"task={value!r}", {"task": value}, "task")
    for value in ["hover", "square", "circle", "velocity"]:
        add("choices", f"task={value!r}", {"task": value}, None)
    for value in [np.float16, "int32", None, int, "half", bool, np.int64, "complex64", 3, "float32x"]:
        add("choices", f"observation_dtype={value!r}", {"observation_dtype": value}, "observation_dtype")
    for value in [np.float32, np.float64, "float32", "float64", np.dtype("float64"), float, "float"] + \
            ([torch.float32, torch.float64] if torch is not None else []):
        add("choices", f"observation_dtype={value!r}", {"observation_dtype": value}, None)
    if torch is not None:
        add("choices", "observation_dtype=torch.float16", {"observation_dtype": torch.float16}, "observation_dtype")
    for value in [1, 0, "yes", 1.0, np.array([True])]:
        add("choices", f"terminate_on_slack={value!r}", {"cable_model": "hybrid", "terminate_on_slack": value},
            "terminate_on_slack")
    add("choices", "terminate_on_slack=False (taut)", {"terminate_on_slack": False}, "terminate_on_slack")
    add("choices", "restitution=0.5 (taut)", {"restitution": 0.5}, "restitution")
    for value in [None, True, False, np.False_, np.True_]:
        add("choices", f"terminate_on_slack={value!r}", {"cable_model": "hybrid", "terminate_on_slack": value}, None)
    for value in ["rgb", "RGB_ARRAY", 1, True, ("rgb_array",)]:
        add("choices", f"render_mode={value!r}", {"render_mode": value}, "render_mode")
    for value in [None, "rgb_array"]:
        add("choices", f"render_mode={value!r}", {"render_mode": value}, None)

    # Objects: params, nominal_params, task_kwargs, impulses.
    for option in ("params", "nominal_params"):
        for value in [SlungLoadParams, {"quad_mass": 1.0}, "default", 1.0, (1.442, 0.145, 0.9, 9.81)]:
            add("objects", f"{option}={value!r}", {option: value}, option)
        for value in [SlungLoadParams(), SlungLoadParams(quad_mass=2.0, load_mass=0.3, cable_length=1.5),
                      SlungLoadParams(cable_length=1e-3), SlungLoadParams(gravity=20.0)]:
            add("objects", f"{option}={value!r}", {option: value}, None)
        # A force box (in units of F̂) too small for the paper controller's range.
        add("objects", f"{option}=SlungLoadParams(gravity=1e-3)", {option: SlungLoadParams(gravity=1e-3)}, "params")
    add("objects", "params=None", {"params": None}, None)
    for value in ["str", [("target", (0, 0, 1))], 5, {"foo": 1}, {"target": (0, 0, 1), "radius": 1.0}]:
        add("objects", f"task_kwargs={value!r}", {"task_kwargs": value}, "task_kwargs")
    for value in [None, {}, {"target": (0, 0, 1)}]:
        add("objects", f"task_kwargs={value!r}", {"task_kwargs": value}, None)
    for value, name in [
            (5, "impulses"), ("abc", "impulses"), (1.0, "impulses"), (True, "impulses"), (np.array(5), "impulses"),
            (np.ma.masked, "impulses"),
            ({"time": 0.04, "delta_velocity": (1, 0, 0)}, "impulses"), ([5], r"impulses\[0\]"),
            (["time"], r"impulses\[0\]"), ([{"time": 1.0}], r"impulses\[0\]"),
            ([{"time": 1.0, "delta_velocity": (1, 0, 0), "foo": 1}], r"impulses\[0\]"),
            ([{"time": 1.0, "delta_velocity": (1, 0, 0)}, {"delta_velocity": (1, 0, 0)}], r"impulses\[1\]")] + [
            ([{"time": t, "delta_velocity": (1, 0, 0)}], r"impulses\[0\]\['time'\]")
            for t in (None, math.nan, math.inf, -math.inf, True, "1", 1j, [1.0])] + [
            ([{"time": 1.0, "body": b, "delta_velocity": (1, 0, 0)}], r"impulses\[0\]\['body'\]")
            for b in ("Load", "cable", 1, None, True)] + [
            ([{"time": 1.0, "delta_velocity": dv}], r"impulses\[0\]\['delta_velocity'\]")
            for dv in ((True, 0, 0), (math.nan, 0, 0), (1e3 * 1.01, 0, 0), (1.0, 0.0), 1.0, "abc", None,
                       (1j, 0, 0))]:
        add("impulses", f"impulses={value!r}", {"impulses": value}, name)
    for value in [None, [], (), [{"time": 0.04, "delta_velocity": (1, 0, 0)}],
                  ({"time": 0.0, "body": "quad", "delta_velocity": [0, 1, 0]},),
                  [{"time": -1.0, "delta_velocity": np.array([0.0, 0.0, 1e3])}],
                  [Impulse(0.02, "load", (0.5, 0.0, 0.0))],
                  [{"time": np.float32(0.04), "delta_velocity": np.array([1, 0, 0])}],
                  [{"time": 0.02 * k, "delta_velocity": (0.2, 0.0, 0.0)} for k in range(5)]]:
        add("impulses", f"impulses={value!r}", {"impulses": value}, None)

    # Combinations whose reach leaves the position bound (or the speed bound) though each value is in range.
    for kwargs, name in [({"task_kwargs": {"target": (1e4, 0.0, 0.0), "target_range": 1.0}}, "target_range"),
                         ({"task_kwargs": {"target": (0.0, -9e3, 0.0), "target_range": 2e3}}, "target_range"),
                         ({"task": "circle", "task_kwargs": {"center": (9.5e3, 0.0, 0.5), "radius": 600.0,
                                                             "period": 1e3}}, "radius"),
                         ({"task": "circle", "task_kwargs": {"radius": 1e3, "period": 6.0}}, "radius"),
                         ({"task": "circle", "task_kwargs": {"period": 1e-300}}, "period"),
                         ({"load_mass": 2 ** 1100}, "load_mass"), ({"wind_force": (2 ** 1100, 0, 0)}, "wind_force")]:
        add("combinations", f"{kwargs}", kwargs, name)
    for kwargs in [{"task_kwargs": {"target": (9e3, 0.0, 0.0), "target_range": 1e3}},
                   {"task": "circle", "task_kwargs": {"center": (9e3, 0.0, 0.5), "radius": 1e3, "period": 2 * math.pi}},
                   {"task": "circle", "task_kwargs": {"radius": 0.0, "period": 2 * math.pi * (1e-6 + 1e-15)}},
                   {"load_mass": 2 ** 10}, {"wind_force": (2 ** 10, 0, 0)}]:
        add("combinations", f"{kwargs}", kwargs, None)

    # Integers.
    for value in [0, -1, 1.5, 3.0, "3", True, False, math.nan, math.inf, None, [3], np.array([3]), 100_001, 3j,
                  np.float64(3.0), np.array(3.0), np.timedelta64(3, "s"), 2 ** 100, np.bool_(True)]:
        add("integers", f"substeps={value!r}", {"substeps": value}, "substeps")
    for value in [1, 3, np.int64(3), np.int32(2), np.uint8(4), np.array(3), 50]:
        add("integers", f"substeps={value!r}", {"substeps": value}, None)
    return cases


def vector_cases() -> list[Case]:
    """num_envs, max_episode_steps, autoreset_mode and backend of the vector envs."""
    cases = []
    kinds = {"vector": SlungLoadVectorEnv}
    if torch is not None:
        kinds["torch"] = TorchSlungLoadVectorEnv
    for kind, cls in kinds.items():
        def add(label, make, name, kind=kind):
            cases.append(Case(f"vector/{kind}", f"{kind}:{label}", lambda: _rollout(make(), 2), name))

        for value in [0, -1, 1.5, "2", True, False, None, math.nan, [2], np.array([2]), 2 ** 62, 10 ** 30, 2j,
                      np.float64(2.0)]:
            add(f"num_envs={value!r}", lambda value=value: cls(value), "num_envs")
        for value in [1, 2, np.int64(3), np.array(2), np.uint16(2)]:
            add(f"num_envs={value!r}", lambda value=value: cls(value), None)
        for value in [0, -5, 1.5, "10", True, math.inf, [10], 1j, np.float64(10.0)]:
            add(f"max_episode_steps={value!r}", lambda value=value: cls(2, max_episode_steps=value),
                "max_episode_steps")
        for value in [None, 1, 2, np.int64(5), 10 ** 12]:
            add(f"max_episode_steps={value!r}", lambda value=value: cls(2, max_episode_steps=value), None)
        for value in ["next", "reset", 1, None, True, ("same_step",)]:
            add(f"autoreset_mode={value!r}", lambda value=value: cls(2, autoreset_mode=value), "autoreset_mode")
        for value in ["next_step", "same_step", "disabled", "SAME_STEP", "NextStep", AutoresetMode.SAME_STEP,
                      AutoresetMode.DISABLED]:
            add(f"autoreset_mode={value!r}", lambda value=value: cls(2, autoreset_mode=value, max_episode_steps=2),
                None)
        add("load_mas=0.2 (unknown option)", lambda: cls(2, load_mas=0.2), "load_mas")
    for value in ["jax", None, 1, "Numpy", ("numpy",)]:
        cases.append(Case("vector/backend", f"vector:backend={value!r}",
                          lambda value=value: _rollout(make_vector_env(2, backend=value)), "backend"))
    cases.append(Case("vector/backend", "vector:backend='numpy'", lambda: _rollout(make_vector_env(2, backend="numpy")),
                      None))
    for option in ("device", "dtype", "compile", "differentiable"):
        cases.append(Case("vector/backend", f"vector:{option} on numpy",
                          lambda option=option: make_vector_env(2, **{option: "cpu"}), option))
    if torch is not None:
        cases.append(Case("vector/backend", "vector:backend='torch'",
                          lambda: _rollout(make_vector_env(2, backend="torch")), None))
    return cases


def torch_cases() -> list[Case]:
    """device, dtype, compile and differentiable of the torch engine; set_episode_params."""
    if torch is None:
        return []
    cases = []

    def add(family, label, make, name):
        cases.append(Case(f"torch/{family}", f"torch:{label}", make, name))

    unavailable = ["mps", "meta", "xla", "cuda:99", "bogus", 3.5, None, True, "cuda" * (not torch.cuda.is_available())
                   or "cuda:99", torch.device("meta")]
    for value in unavailable:
        add("device", f"device={value!r}", lambda value=value: _rollout(_torch(device=value)), "device")
    for value in ["cpu", torch.device("cpu"), "cpu:0"]:
        add("device", f"device={value!r}", lambda value=value: _rollout(_torch(device=value)), None)
    for value in [torch.float16, torch.bfloat16, torch.int64, "float16", int, None, "double", np.int32,
                  torch.complex64, [torch.float32]]:
        add("dtype", f"dtype={value!r}", lambda value=value: _rollout(_torch(dtype=value)), "dtype")
    for value in [torch.float64, torch.float32, "float32", "float64", np.float64, np.float32, np.dtype("float32")]:
        add("dtype", f"dtype={value!r}", lambda value=value: _rollout(_torch(dtype=value)), None)
    add("dtype", "dtype=float32 with the hybrid cable",
        lambda: _rollout(_torch(dtype=torch.float32, cable_model="hybrid")), "dtype")
    for option in ("compile", "differentiable"):
        for value in [1, 0, "yes", None, 1.0, np.array([True])]:
            add("flags", f"{option}={value!r}", lambda option=option, value=value: _rollout(_torch(**{option: value})),
                option)
    for value in [False, np.False_]:
        add("flags", f"compile={value!r}", lambda value=value: _rollout(_torch(compile=value)), None)
    for value in [False, True, np.True_]:
        add("flags", f"differentiable={value!r}", lambda value=value: _rollout(_torch(differentiable=value)), None)

    # set_episode_params: each value as the constructor takes it, on a fresh env (they persist).
    limits = {"quad_mass": (1.442, 1e-4, 1e4), "load_mass": (0.145, 1e-4, 1e4), "cable_length": (0.9, 1e-3, 1e3),
              "attitude_gain": (3.0, 0.0, 1e6)}

    def episode_params(name, value, lagged):
        def run():
            env = _torch(**({"attitude_gain": 3.0} if lagged else {}))
            env.reset(seed=0)
            env.set_episode_params(**{name: value})
            if name == "cable_length":  # the state is moved onto the new Ω_x
                length = torch.linalg.vector_norm(env.state[:, 6:9] - env.state[:, 0:3], dim=1)
                assert torch.allclose(length, torch.broadcast_to(torch.as_tensor(value, dtype=length.dtype)
                                                                 if not isinstance(value, torch.Tensor)
                                                                 else value.detach().to(length.dtype), length.shape),
                                      rtol=1e-12, atol=1e-12)
            out = []
            for _ in range(3):
                obs, reward, terminated, truncated, info = env.step(np.full((N_ENVS, 3), 0.1))
                out.append((obs, reward, info, env.observation_space))
            return out
        return run

    for name, (typical, low, high) in limits.items():
        lagged = name == "attitude_gain"
        bad = [math.nan, math.inf, -math.inf, -1.0, 0.0, -TINY, 1e300, high * 2.0, True, False, np.True_, "0.2",
               1j, [typical] * 3, np.full((2, 2), typical), {}, _Opaque(), [True, False],
               torch.tensor([True, True]), torch.tensor(typical + 1j), torch.full((3,), typical),
               torch.full((N_ENVS, 1), typical), torch.tensor(math.nan), torch.tensor([typical, math.inf]),
               np.array(math.nan), torch.tensor(1e300, dtype=torch.float64)]
        if low > 0.0:
            bad += [low / 2.0, TINY, torch.tensor(low / 2.0, dtype=torch.float64)]
        for value in bad:
            add("set_episode_params", f"{name}={value!r}", episode_params(name, value, lagged), name)
        valid = [typical, np.float64(typical), np.float32(typical), np.array(typical), [typical] * N_ENVS,
                 torch.tensor(typical, dtype=torch.float64), torch.tensor(typical, dtype=torch.float32),
                 torch.full((N_ENVS,), typical, dtype=torch.float64), torch.full((1,), typical, dtype=torch.float64),
                 torch.tensor(typical, dtype=torch.float64, requires_grad=True), torch.tensor(typical * 1.2),
                 torch.tensor([typical, typical * 1.1], dtype=torch.float64), high,
                 low if low > 0.0 else TINY, np.array([typical, typical * 0.9])]
        if float(typical) == int(typical):
            valid += [int(typical), torch.tensor(int(typical))]
        else:
            valid += [torch.tensor(1)] if name != "attitude_gain" else []
        for value in valid:
            add("set_episode_params", f"{name}={value!r}", episode_params(name, value, lagged), None)
    def hybrid_length(value, slack):
        def run():
            env = _torch(cable_model="hybrid")
            env.reset(seed=0)
            if slack:  # the load 0.3 m inside the sphere, at rest: |P - p| = 0.6
                x = _hover_state()
                x[8] -= 0.3
                env.set_state(x)
            env.set_episode_params(cable_length=value)
            taut = env.episode_state.cable_taut
            length = torch.linalg.vector_norm(env.state[:, 6:9] - env.state[:, 0:3], dim=1)
            assert bool(torch.all(torch.where(taut, (length - value).abs() < 1e-12, length <= value)))
            obs, reward, terminated, truncated, info = env.step(np.full((N_ENVS, 3), 0.1))
            return [(obs, reward, info, env.observation_space)]
        return run

    for value, slack, name in [(1.2, False, None), (0.5, False, None), (0.6, True, None), (1.5, True, None),
                               (0.5, True, "cable_length"), (13.0, True, "cable_length")]:
        add("set_episode_params", f"hybrid cable_length={value} ({'slack' if slack else 'taut'})",
            hybrid_length(value, slack), name)
    add("set_episode_params", "attitude_gain without the lag", episode_params("attitude_gain", 3.0, False),
        "attitude_gain")
    add("set_episode_params", "load_mass=None (kept)", episode_params("load_mass", None, False), None)
    return cases


# --- reset options and seeds (one env of each kind, shared, reset before each case) ------------

_SHARED: dict = {}


def _shared(kind: str, **kwargs) -> Any:
    key = (kind, tuple(sorted(kwargs.items())))
    if key not in _SHARED:
        _SHARED[key] = ENV_KINDS[kind](**kwargs)
    return _SHARED[key]


def _hover_state(n: int | None = None) -> np.ndarray:
    x = dynamics.hover_state((0.0, 0.0, 0.5))
    return x if n is None else np.tile(x, (n, 1))


def reset_cases() -> list[Case]:
    cases = []
    for kind in ENV_KINDS:
        n = None if kind == "single" else N_ENVS

        def add(family, label, options, name, seed=0, env_kwargs=None, kind=kind):
            def run():
                env = _shared(kind, **(env_kwargs or {}))
                env.reset(seed=0)  # a clean start whatever the case before did
                return _rollout(env, 2, seed=seed, options=options)
            cases.append(Case(f"reset/{kind}/{family}", f"{kind}:{label}", run, name))

        batch = (lambda v: v) if n is None else (lambda v: np.stack([v] * n))
        for value in [(math.nan, 0, 1), (0, math.inf, 1), (1e16, 0, 1), (1e4 * 1.01, 0, 0), (True, 0, 1),
                      [np.True_, 0.0, 1.0], ["0", "0", "1"], (0, 0), (0, 0, 0, 1), "abc", np.array([1j, 0, 1]),
                      np.zeros((3, 3)), 1.0, np.array(1.0), {}, np.array([True, True, False]), _Opaque()]:
            add("target", f"target={value!r}", {"target": value}, "target")
        for value in [(0, 0, 1), [0.0, 0.0, 1.0], np.array([0.5, -0.5, 1.0], np.float32), np.array([0, 0, 1]),
                      (1e4, 0.0, 0.0), batch(np.array([0.0, 0.0, 1.0])), None]:
            add("target", f"target={value!r}", {"target": value}, None)
        add("target", "target on the square task", {"target": (0, 0, 1)}, "target", env_kwargs={"task": "square"})
        for value in [math.nan, math.inf, 0.0, -0.2, 1e300, 1e-5, 2e4, True, np.True_, "0.2", 1j, [0.2] * 3,
                      np.full((2, 2), 0.2), {}, [True, False], _Opaque(), np.array(math.nan)]:
            add("load_mass", f"load_mass={value!r}", {"load_mass": value}, "load_mass")
        for value in [0.2, np.float32(0.2), np.float64(0.2), np.array(0.2), 1e-4, 1e4, 1, None] + \
                ([[0.2, 0.3], np.array([0.2, 0.3])] if n else []):
            add("load_mass", f"load_mass={value!r}", {"load_mass": value}, None)
        add("attitude_gain", "attitude_gain without the lag", {"attitude_gain": 3.0}, "attitude_gain")
        for value in [math.nan, math.inf, 0.0, -3.0, 1e300, 2e6, True, "3", 3j, [3.0] * 3, np.array([True])]:
            add("attitude_gain", f"attitude_gain={value!r}", {"attitude_gain": value}, "attitude_gain",
                env_kwargs={"attitude_gain": 3.0})
        for value in [3.0, np.float32(3.0), np.array(3.0), 1e6, 3, TINY, None]:
            add("attitude_gain", f"attitude_gain={value!r}", {"attitude_gain": value}, None,
                env_kwargs={"attitude_gain": 3.0})
        x = _hover_state()
        off_length = x.copy()
        off_length[8] += 1e-3
        off_velocity = x.copy()
        off_velocity[11] += 1e-3
        above = x.copy()
        above[6:9], above[8] = x[0:3], x[2] - 0.9
        for label, value in [("nan", np.where(np.arange(12) == 3, np.nan, x)), ("1e16", np.full(12, 1e16)),
                             ("shape (11,)", x[:11]), ("shape (13,)", np.r_[x, 0.0]),
                             ("shape (3, 12)", np.tile(x, (3, 1))),
                             ("off |P - p| = L", off_length), ("off the velocity constraint", off_velocity),
                             ("load above the quad", above), ("bools", np.ones(12, dtype=bool)), ("str", "x"),
                             ("list with a bool", [True] + list(x[1:])), ("complex", x + 0j), ("0-d", np.array(1.0)),
                             ("speed 2e3", np.r_[x[:3], 2e3, 0.0, 0.0, x[6:9], 2e3, 0.0, 0.0]),
                             ("15 values without the lag", np.r_[x, 0.0, 0.0, 1.0])]:
            add("state", f"state {label}", {"state": value}, "state")
        for label, value in [("hover", x), ("list", list(x)), ("batched", batch(x)),
                             ("moving", np.r_[x[:3], 1e3, 0.0, 0.0, x[6:9], 1e3, 0.0, 0.0])]:
            add("state", f"state {label}", {"state": value}, None)
        # set_state takes what the "state" option takes.
        def set_state(value, kind=kind):
            def run():
                env = _shared(kind)
                env.reset(seed=0)
                obs = env.set_state(value)
                return [(obs, 0.0, {}, env.observation_space)] + _rollout(env, 1)[1:]
            return run
        states = [("nan", np.where(np.arange(12) == 3, np.nan, x), "state"), ("1e16", np.full(12, 1e16), "state"),
                  ("shape (11,)", x[:11], "state"), ("off |P - p| = L", off_length, "state"),
                  ("off the velocity constraint", off_velocity, "state"), ("load above the quad", above, "state"),
                  ("bools", np.ones(12, dtype=bool), "state"), ("list with a bool", [True] + list(x[1:]), "state"),
                  ("str", "x", "state"), ("None", None, "state"), ("hover", x, None), ("list", list(x), None),
                  ("batched", batch(x), None)]
        if torch is not None:
            states += [("bfloat16 tensor", torch.tensor(x, dtype=torch.bfloat16), "state"),
                       ("bool tensor", torch.ones(12, dtype=torch.bool), "state"),
                       ("complex tensor", torch.tensor(x) + 1j, "state"),
                       ("float64 tensor", torch.tensor(x), None),
                       ("tensor that requires grad", torch.tensor(x, requires_grad=True), None)]
        for label, value, name in states:
            cases.append(Case(f"reset/{kind}/set_state", f"{kind}:set_state {label}", set_state(value), name))
            if torch is not None and isinstance(value, torch.Tensor):
                add("state", f"state {label}", {"state": value}, name)
        for label, value in [("str", "str"), ("list of pairs", [("target", (0, 0, 1))]), ("unknown key", {"foo": 1}),
                             ("int", 3)]:
            add("options", f"options {label}", value, "reset options|foo")
        if n is None:
            add("options", "reset_mask on the single env", {"reset_mask": [True]}, "reset_mask")
        for value in [-1, 1.5, "0", True, np.True_, math.nan, 1j, np.array([1]), np.float64(1.0), [0] if n is None
                      else [0, 1], (0,)]:
            add("seed", f"seed={value!r}", None, "seed", seed=value)
        for value in [0, None, 3, np.int64(3), np.uint32(7), np.int8(1), np.array(5), 2 ** 63, 2 ** 200]:
            add("seed", f"seed={value!r}", None, None, seed=value)
        if n is not None:
            def masked(mask, kind=kind):
                def run():
                    env = _shared(kind)
                    env.reset(seed=0)
                    obs, info = env.reset(options={"reset_mask": mask})
                    return [(obs, 0.0, info, env.observation_space)] + _rollout(env, 1)[1:]
                return run
            for value in [[True], [1, 0], "ab", np.array([1.0, 0.0]), [True, 1], np.ones((2, 1), bool), 1, True,
                          np.array([True, False, True])]:
                cases.append(Case(f"reset/{kind}/reset_mask", f"{kind}:reset_mask={value!r}", masked(value),
                                  "reset_mask"))
            masks = [[True, False], np.array([False, True]), np.zeros(2, bool), (True, True)]
            if kind == "torch":
                masks.append(torch.tensor([False, True]))
            for value in masks:
                cases.append(Case(f"reset/{kind}/reset_mask", f"{kind}:reset_mask={value!r}", masked(value), None))
    return cases


# --- actions --------------------------------------------------------------------------------------

def action_cases() -> list[Case]:
    cases = []
    one = [0.25, -0.5, 0.125]
    for kind in ENV_KINDS:
        n = None if kind == "single" else N_ENVS
        name = "action" if kind == "single" else "actions"

        def batch(value, n=n):
            if n is None:
                return value
            if isinstance(value, np.ma.MaskedArray):
                return np.ma.stack([value] * n)
            if torch is not None and isinstance(value, torch.Tensor):
                return torch.stack([value] * n)
            if isinstance(value, np.ndarray):
                return np.stack([value] * n)
            return [value] * n

        def add(label, action, refused, kind=kind):
            def run():
                env = _shared(kind)
                obs, info = env.reset(seed=0)
                out = [(obs, 0.0, info, env.observation_space)]
                for _ in range(2):
                    obs, reward, terminated, truncated, info = env.step(action)
                    out.append((obs, reward, info, env.observation_space))
                return out
            cases.append(Case(f"actions/{kind}", f"{kind}:{label}", run, name if refused else None))

        bad = {
            "nan": [math.nan, 0.0, 0.0], "inf": [0.0, math.inf, 0.0], "-inf": np.array([0.0, 0.0, -math.inf]),
            "float32 nan": np.array([0.0, np.nan, 0.0], np.float32), "strings": ["0.1", "0.2", "0.3"],
            "str": "abc", "complex": np.array(one) + 1j, "complex list": [1j, 0.0, 0.0],
            "masked entries": np.ma.masked_array(one, mask=[False, True, False]), "bools": [True, False, True],
            "bool mixed": [True, 0.0, 0.0], "numpy bool mixed": [np.True_, 0.0, 0.0],
            "bool array": np.array([True, False, True]), "objects": [_Opaque(), 0.0, 0.0],
            "object array": np.array(one, dtype=object), "dict": {}, "shape (2,)": [0.0, 0.0],
            "shape (4,)": [0.0] * 4, "scalar": 0.5, "0-d": np.array(0.5), "shape (3, 3)": np.zeros((3, 3)),
            "nested bool": [[True, 0.0, 0.0]] if n is None else [[0.0, 0.0, 0.0], [True, 0.0, 0.0]],
        }
        if n is None:
            bad.update({"shape (1, 3)": np.zeros((1, 3)), "None": None})
        else:
            bad.update({"one row": np.zeros(3), "rows (3, 3)": np.zeros((3, 3)), "shape (2, 2)": np.zeros((2, 2)),
                        "transposed": np.zeros((3, 2)), "None": None})
        if torch is not None:
            bad.update({"torch bool": torch.tensor([True, False, True]), "torch complex": torch.tensor(one) + 1j,
                        "torch nan": torch.tensor([math.nan, 0.0, 0.0]),
                        "torch inf requires_grad": torch.tensor([math.inf, 0.0, 0.0], requires_grad=True),
                        "torch bfloat16 inf": torch.tensor([math.inf, 0.0, 0.0], dtype=torch.bfloat16)})
        for label, value in bad.items():
            add(label, value if label in ("str", "dict", "None", "scalar", "0-d") or label.startswith(
                ("shape", "rows", "one", "transposed", "nested")) else batch(value), True)
        valid = {
            "float32": np.array(one, np.float32), "float64": np.array(one), "ints": np.array([1, 0, -1]),
            "list": list(one), "tuple": tuple(one), "float16": np.array(one, np.float16),
            "longdouble": np.array(one, np.longdouble), "huge (clipped)": np.array([1e300, -1e300, 0.0]),
            "max float (clipped)": [np.finfo(np.float64).max, 0.0, 0.0], "tiny": [TINY, -TINY, 0.0],
            "unmasked masked array": np.ma.masked_array(one), "numpy scalars": [np.float32(0.1), np.float64(0.2), 1],
            "int8": np.array([1, 0, -1], np.int8), "non-contiguous": np.array([one, one]).T[:, 0] if n is None
            else np.array([one] * 3).T.T[:, :],
        }
        if torch is not None:
            valid.update({"torch float32": torch.tensor(one), "torch float64": torch.tensor(one, dtype=torch.float64),
                          "torch requires_grad": torch.tensor(one, requires_grad=True),
                          "torch bfloat16": torch.tensor(one, dtype=torch.bfloat16),
                          "torch float16": torch.tensor(one, dtype=torch.float16),
                          "torch int64": torch.tensor([1, 0, -1])})
        if torch is not None and n is not None:
            add("list of tensor rows that require grad", [torch.tensor(one, requires_grad=True)] * n, False)
            add("list of tensor rows with a bool row", [torch.tensor(one), torch.tensor([True, False, True])], True)
        for label, value in valid.items():
            if label == "non-contiguous" and n is not None:
                value = np.array([one] * N_ENVS * 2)[::2]
                add(label, value, False)
                continue
            add(label, batch(value), False)
    return cases


TABLE = constructor_cases() + vector_cases() + torch_cases() + reset_cases() + action_cases()


@pytest.mark.parametrize("case", TABLE, ids=[f"{c.family}|{c.label}"[:150] for c in TABLE])
def test_table(case: Case) -> None:
    if case.name is None:
        _check_outputs(case.run())
        return
    with pytest.raises(ValueError) as error:
        case.run()
    assert re.search(case.name, str(error.value)), f"the message does not name {case.name!r}: {error.value}"


def test_table_covers_every_family():
    """The table's size (the issue asks for at least 900 cases) and its coverage: every family
    has refusals and valid inputs, and every constructor option appears."""
    from slungload_gym.config import EnvConfig

    families = {}
    for case in TABLE:
        refused, accepted = families.get(case.family, (0, 0))
        families[case.family] = (refused + (case.name is not None), accepted + (case.name is None))
    assert len(TABLE) >= 900
    assert sum(r for r, _ in families.values()) >= 600 and sum(a for _, a in families.values()) >= 300
    covered = {label.split(":", 1)[1].split("=")[0] for label in (c.label for c in TABLE)}
    missing = [name for name in EnvConfig.option_names() if name not in covered and name != "task_kwargs"]
    assert not missing, missing
    top = {}
    for family, counts in families.items():
        key = family.split("/")[0]
        top[key] = tuple(a + b for a, b in zip(top.get(key, (0, 0)), counts))
    print(f"\n{len(TABLE)} cases: "
          + ", ".join(f"{k} {r + a} ({r} refused, {a} accepted)" for k, (r, a) in top.items()))


# --- the inputs that main refused behave as their plain equivalents -------------------------------

def _trajectory(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [_numpy(obs)]
    for action in actions:
        obs, reward, *_ = env.step(action)
        out += [_numpy(obs), np.atleast_1d(_numpy(reward))]
    return np.concatenate([np.ravel(np.asarray(x, dtype=np.float64)) for x in out])


def test_newly_accepted_inputs_behave_as_their_plain_equivalents():
    rng = np.random.default_rng(4)
    actions = rng.uniform(-1.0, 1.0, (20, 3))
    plain = _trajectory(SlungLoadEnv(load_mass=0.2, attitude_gain=3.0), 5, actions)
    assert np.array_equal(_trajectory(SlungLoadEnv(load_mass=np.array(0.2), attitude_gain=np.array(3.0)),
                                      np.int64(5), actions), plain)
    vector = [np.stack([a, -a]) for a in actions]
    plain = _trajectory(SlungLoadVectorEnv(2), 5, vector)
    assert np.array_equal(_trajectory(SlungLoadVectorEnv(2), np.uint8(5), vector), plain)
    if torch is None:
        return
    grad = [torch.tensor(a, requires_grad=True) for a in vector]
    assert np.array_equal(_trajectory(SlungLoadVectorEnv(2), 5, grad), plain)
    assert np.array_equal(_trajectory(SlungLoadEnv(), 5, [torch.tensor(a, requires_grad=True) for a in actions]),
                          _trajectory(SlungLoadEnv(), 5, actions))
    bf16 = [torch.tensor(a, dtype=torch.bfloat16) for a in vector]
    assert np.array_equal(_trajectory(_torch(), np.int64(5), bf16),
                          _trajectory(_torch(), 5, [a.to(torch.float64) for a in bf16]))


def test_set_episode_params_with_the_current_length_changes_nothing():
    """A parameter made a tensor (to take gradients) with its current value leaves the state as
    it is, bit for bit; a new length moves it onto its own Ω_x."""
    env = _torch(differentiable=True)
    env.reset(seed=2)
    before = env.state.detach().clone()
    length = torch.tensor(env.params.cable_length, dtype=torch.float64, requires_grad=True)
    env.set_episode_params(cable_length=length, quad_mass=torch.tensor(env.params.quad_mass))
    assert torch.equal(env.state.detach(), before)
    (grad,) = torch.autograd.grad(env.state[:, 6:9].sum(), length)  # the quad moves with L along n
    assert float(grad.abs()) > 0.0
    env.set_episode_params(cable_length=1.3)
    residuals = dynamics.manifold_residuals(env.state.detach().numpy(), SlungLoadParams(cable_length=1.3))
    assert np.abs(residuals["cable_length"]).max() < 1e-12 and np.abs(residuals["cable_velocity"]).max() < 1e-12
