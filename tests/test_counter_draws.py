"""The counter-based episode draws (``episode_draws="counter"``, the v2 ids; issue 21 item 1).

* numpy vector env and torch eager (float64, CPU) equal each other to 1e-12 over 1000 steps
  through autoresets in all three autoreset modes, for hover, lag with every disturbance and
  each task;
* a single env seeded s + i equals sub-env i of a vector env seeded s (the native engines and
  Gymnasium's SyncVectorEnv of the v2 id), to 1e-12;
* the draws of a row do not depend on N or on when the other rows reset, and episode k is
  the pure function ``counter_episodes(key, sub-env, k)`` of the key of the env's ``np_random``;
* the drawn distributions are v1's (two-sample KS against the legacy draws, one-sample KS
  against the documented ranges, the kick rate and Δv scale);
* the v2 engines never draw from ``np_random`` after the seeding (the torch engine draws on its
  device); same seed, same rollout; v1 keeps the legacy stream.
"""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from scipy import stats

import slungload_gym
from slungload_gym import SlungLoadEnv, SlungLoadVectorEnv, counter_rng, episode_start
from slungload_gym.config import EnvConfig

torch = pytest.importorskip("torch")
from slungload_gym.torch_env import TorchSlungLoadVectorEnv  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TOL = 1e-12
V2_IDS = [i for i in slungload_gym.ENV_IDS if i.endswith("-v2")]
# Every disturbance with the attitude lag: drawn gains and masses, battery drain, wind on both
# bodies, scheduled and random kicks.
LAG_DISTURBED = dict(attitude_gain=(2.0, 6.0), load_mass=(0.1, 0.3), battery_drain_rate=0.02,
                     min_thrust_efficiency=0.5, wind_force=(0.3, -0.2, 0.1), quad_wind_force=(0.1, 0.0, -0.2),
                     impulses=[{"time": 0.1, "body": "load", "delta_velocity": (0.6, 0.0, 0.1)},
                               {"time": 0.3, "body": "quad", "delta_velocity": (0.0, -0.4, 0.0)}],
                     random_impulse_rate=2.0, random_impulse_scale=0.4)
CONFIGS = {
    "hover": dict(task_kwargs={"target_range": 0.5}),
    "lag-disturbed": LAG_DISTURBED,
    "square": dict(task="square", initial_position_range=0.3, initial_swing_range=0.2, initial_velocity_range=0.1),
    "circle": dict(task="circle", initial_position_range=0.3, initial_swing_range=0.2, initial_velocity_range=0.1),
    "velocity": dict(task="velocity", task_kwargs={"max_vertical_speed": 0.2}),
}
MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED)


def _counter(**kwargs):
    """v2 options, float64 observations (so that 1e-12 compares the physics, not float32 rounding)."""
    return dict(episode_draws="counter", observation_dtype=np.float64, **kwargs)


def _actions(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (n, 3)).astype(np.float32)


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.name)
@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_numpy_and_torch_engines_draw_and_step_alike_through_autoresets(name, mode):
    """1000 steps of N = 4 with random actions and short episodes (so that many autoresets and
    terminations happen): states, observations, rewards, flags and every info value agree to
    1e-12 between the numpy vector env and the torch engine (eager, float64, CPU). The three
    tasks' draws differ from hover's only in their task parameters: 400 steps each (suite time)."""
    n, steps = 4, (1000 if name in ("hover", "lag-disturbed") else 400)
    kwargs = _counter(**CONFIGS[name])
    engines = [SlungLoadVectorEnv(n, max_episode_steps=60, autoreset_mode=mode, **kwargs),
               TorchSlungLoadVectorEnv(n, max_episode_steps=60, autoreset_mode=mode, dtype=torch.float64, **kwargs)]
    for env in engines:
        env.reset(seed=11)
    rng, ended, worst = np.random.default_rng(5), 0, 0.0
    for _ in range(steps):
        action = _actions(rng, n)
        out = [env.step(action if k == 0 else torch.as_tensor(action)) for k, env in enumerate(engines)]
        (obs, reward, terminated, truncated, info), torch_out = out[0], [_numpy(v) for v in out[1]]
        torch_state = _numpy(engines[1].state)
        for mine, theirs in zip((obs, reward, engines[0].state), (torch_out[0], torch_out[1], torch_state)):
            worst = max(worst, float(np.max(np.abs(mine - theirs))))
        np.testing.assert_array_equal(terminated, torch_out[2])
        np.testing.assert_array_equal(truncated, torch_out[3])
        for key in ("load_mass", "attitude_gain", "reference_position", "tension", "time"):
            np.testing.assert_allclose(info[key], torch_out[4][key], rtol=0, atol=TOL, err_msg=key)
        done = terminated | truncated
        ended += int(done.sum())
        if mode == AutoresetMode.DISABLED and done.any():
            for k, env in enumerate(engines):
                env.reset(options={"reset_mask": done if k == 0 else torch.as_tensor(done)})
    print(f"\n{name} {mode.name}: max |numpy - torch| {worst:.2e} over {steps} steps, {ended} episode ends")
    assert worst <= TOL, worst
    assert ended >= 4 * n, ended  # the comparison went through autoresets


def _numpy(value):
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    if isinstance(value, dict):
        return {key: _numpy(item) for key, item in value.items()}
    return value


@pytest.mark.parametrize("engine", ["numpy", "torch"])
@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_single_env_seeded_s_plus_i_equals_sub_env_i(name, engine):
    """SAME_STEP (a single env resets in the same call): sub-env i of a vector env seeded s and
    a single env seeded s + i (reset without a seed after each episode) agree to 1e-12 over
    300 steps through several episodes."""
    n, seed, limit = 3, 20, 50
    kwargs = _counter(**CONFIGS[name])
    if engine == "numpy":
        venv = SlungLoadVectorEnv(n, max_episode_steps=limit, autoreset_mode="same_step", **kwargs)
    else:
        venv = TorchSlungLoadVectorEnv(n, max_episode_steps=limit, autoreset_mode="same_step", **kwargs)
    episodes = single_envs_follow_sub_envs(venv, kwargs, seed, limit, numpy_actions=engine == "numpy")
    assert episodes >= 2 * n, episodes


def single_envs_follow_sub_envs(venv, kwargs: dict, seed: int, limit: int, numpy_actions: bool,
                                steps: int = 300, scale: float = 1.0) -> int:
    """Step the SAME_STEP vector env `venv` seeded `seed` and n single envs built with `kwargs`
    (seeded seed + i, TimeLimit `limit`, reset without a seed after each episode) with the same
    random actions; assert rewards, observations and states equal to 1e-12; return the episodes."""
    n = venv.num_envs
    singles = [gym.wrappers.TimeLimit(SlungLoadEnv(**kwargs), limit) for _ in range(n)]
    obs = _numpy(venv.reset(seed=seed)[0])
    for i, env in enumerate(singles):
        np.testing.assert_allclose(env.reset(seed=seed + i)[0], obs[i], rtol=0, atol=TOL)
    rng, episodes = np.random.default_rng(2), 0
    for _ in range(steps):
        action = scale * _actions(rng, n)
        obs, reward, *_ = (_numpy(v) for v in venv.step(action if numpy_actions else torch.as_tensor(action)))
        for i, env in enumerate(singles):
            single_obs, single_reward, terminated, truncated, _ = env.step(action[i])
            np.testing.assert_allclose(single_reward, reward[i], rtol=0, atol=TOL)
            if terminated or truncated:
                single_obs, _ = env.reset()
                episodes += 1
            np.testing.assert_allclose(single_obs, obs[i], rtol=0, atol=TOL)
            np.testing.assert_allclose(env.unwrapped.state, _numpy(venv.state)[i], rtol=0, atol=TOL)
    return episodes


def test_hybrid_cable_draws_alike_on_every_engine():
    """The hybrid cable with restitution and random kicks (slack phases, jerks): the single
    envs seeded s + i, the numpy vector env and the torch engine seeded s agree to 1e-12 over
    200 steps through autoresets (SAME_STEP)."""
    n, limit = 3, 40
    kwargs = _counter(cable_model="hybrid", restitution=0.3, random_impulse_rate=3.0, random_impulse_scale=0.6,
                      initial_swing_range=0.2)
    engines = [SlungLoadVectorEnv(n, max_episode_steps=limit, autoreset_mode="same_step", **kwargs),
               TorchSlungLoadVectorEnv(n, max_episode_steps=limit, autoreset_mode="same_step", **kwargs)]
    singles = [gym.wrappers.TimeLimit(SlungLoadEnv(**kwargs), limit) for _ in range(n)]
    for env in engines:
        env.reset(seed=30)
    for i, env in enumerate(singles):
        env.reset(seed=30 + i)
    rng, slack = np.random.default_rng(3), 0
    for _ in range(200):
        action = _actions(rng, n)
        vector_obs = engines[0].step(action)[0]
        torch_obs = _numpy(engines[1].step(torch.as_tensor(action))[0])
        np.testing.assert_allclose(torch_obs, vector_obs, rtol=0, atol=TOL)
        for i, env in enumerate(singles):
            obs, _, terminated, truncated, info = env.step(action[i])
            slack += int(info["cable_taut"] == 0)
            if terminated or truncated:
                obs, _ = env.reset()
            np.testing.assert_allclose(obs, vector_obs[i], rtol=0, atol=TOL)
    assert slack > 0  # the kicks slackened the cable


@pytest.mark.parametrize("env_id", V2_IDS)
def test_sync_vector_env_of_the_v2_id_equals_the_native_vector_env(env_id):
    """Gymnasium's SyncVectorEnv seeds sub-env i with s + i: its rollout equals the native
    vector env's (NEXT_STEP both) to 1e-12, random kicks included."""
    n, kwargs = 3, dict(observation_dtype=np.float64, random_impulse_rate=2.0, max_episode_steps=40)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", **kwargs)
    native = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    np.testing.assert_allclose(sync.reset(seed=4)[0], native.reset(seed=4)[0], rtol=0, atol=TOL)
    rng = np.random.default_rng(0)
    for _ in range(100):
        action = _actions(rng, n)
        mine, theirs = native.step(action), sync.step(action)
        for a, b in zip(mine[:4], theirs[:4]):
            np.testing.assert_allclose(a, b, rtol=0, atol=TOL)


def test_a_rows_draws_do_not_depend_on_n_or_on_other_rows_resets():
    """Row 0 of N = 2 and of N = 7 (seeded alike): the same first and second episode and the
    same kicks, though the larger env resets its other rows several times in between."""
    kwargs = _counter(**LAG_DISTURBED)
    small, large = SlungLoadVectorEnv(2, **kwargs), SlungLoadVectorEnv(7, **kwargs)
    small.reset(seed=9)
    large.reset(seed=9)
    np.testing.assert_array_equal(small.state, large.state[:2])
    others = np.array([False, False, True, True, False, True, True])
    for _ in range(3):
        large.reset(options={"reset_mask": others})
    rng = np.random.default_rng(1)
    for _ in range(60):  # random kicks on: the kicks too depend only on the row's counters
        action = _actions(rng, 7)
        small.step(action[:2])
        large.step(action)
        np.testing.assert_array_equal(small.state[0], large.state[0])
    first_row = np.array([True, False])
    small.reset(options={"reset_mask": first_row})
    large.reset(options={"reset_mask": np.r_[first_row, np.zeros(5, dtype=bool)]})
    np.testing.assert_array_equal(small.state[0], large.state[0])
    np.testing.assert_array_equal(small.load_mass[0], large.load_mass[0])
    np.testing.assert_array_equal(small.attitude_gain[0], large.attitude_gain[0])
    assert not np.array_equal(large.state[2], small.state[1])  # another row, another episode


def test_episode_k_is_the_pure_function_of_the_np_random_key_and_k():
    """The single env's episode k (the k-th reset after reset(seed=s)) equals
    ``counter_episodes`` of the key of its ``np_random`` (Gymnasium's seeding), sub-env 0 and k;
    after a reset without a first seed the key comes from the generator's fresh entropy."""
    kwargs = _counter(**LAG_DISTURBED, task="velocity")
    cfg = EnvConfig.from_options(kwargs)
    env = SlungLoadEnv(**kwargs)
    env.reset(seed=123)
    key = counter_rng.key_from_generator(env.np_random)
    assert key == counter_rng.key_from_seed(123)
    for k in range(4):
        if k:
            env.reset()
        drawn = episode_start.counter_episodes(cfg, (np.array([key[0]]), np.array([key[1]])), np.array([0]),
                                               np.array([k]), {}, counter_rng.NUMPY_WORDS,
                                               episode_start.ARRAY_OPS)
        np.testing.assert_array_equal(env.state, drawn["state"][0])
        assert env.load_mass == drawn["load_mass"][0] and env.attitude_gain == drawn["attitude_gain"][0]
    unseeded = SlungLoadEnv(**kwargs)
    unseeded.reset()
    entropy = unseeded.np_random.bit_generator.seed_seq.entropy
    seeded = SlungLoadEnv(**kwargs)
    seeded.reset(seed=entropy)
    np.testing.assert_array_equal(unseeded.state, seeded.state)


@pytest.mark.parametrize("engine", ["single", "numpy", "torch"])
def test_v2_engines_never_draw_from_np_random_and_repeat_their_rollout(engine):
    """After the seeding, ``np_random``'s state stays put through 200 steps with autoresets and
    random kicks (the torch engine draws on its device); the same seed gives the same rollout
    bitwise; another seed another one."""
    kwargs = _counter(**LAG_DISTURBED)

    def rollout(seed):
        if engine == "single":
            env = gym.wrappers.TimeLimit(SlungLoadEnv(**kwargs), 30)
        else:
            cls = SlungLoadVectorEnv if engine == "numpy" else TorchSlungLoadVectorEnv
            env = cls(3, max_episode_steps=30, **kwargs)
        env.reset(seed=seed)
        before = copy.deepcopy(env.np_random.bit_generator.state)
        rng, trace = np.random.default_rng(0), []
        for _ in range(200):
            action = _actions(rng, 1)[0] if engine == "single" else _actions(rng, 3)
            obs, reward, terminated, truncated, _ = env.step(action)
            trace.append(np.r_[np.ravel(_numpy(obs)), np.ravel(_numpy(reward))])
            if engine == "single" and (terminated or truncated):
                env.reset()
        assert env.np_random.bit_generator.state == before
        return np.array(trace)

    first = rollout(6)
    np.testing.assert_array_equal(first, rollout(6))
    assert not np.array_equal(first, rollout(7))


def test_torch_engine_draws_on_its_device_with_torch_ops():
    """The draw source of the torch engine holds its keys and counters as tensors on the
    engine's device and returns its episodes and kicks as tensors there (float64, cast to the
    engine's dtype by the engine); a float32 engine starts where the float64 one does, rounded."""
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    for device in devices:
        env = TorchSlungLoadVectorEnv(4, device=device, **_counter(**LAG_DISTURBED))
        env.reset(seed=1)
        draws = env._draws
        assert all(isinstance(word, torch.Tensor) and word.device.type == device for word in draws.key)
        episode = draws.episodes(env.np_random, np.ones(4, dtype=bool), {})
        assert all(isinstance(episode[key], torch.Tensor) and episode[key].device.type == device
                   for key in ("load_mass", "attitude_gain", "task_params", "state"))
        kicked, load_dv, quad_dv = draws.kicks(env.np_random, env._state.step, None)
        assert kicked.device.type == device and load_dv.dtype == torch.float64
    wide = TorchSlungLoadVectorEnv(4, dtype=torch.float64, **_counter(**LAG_DISTURBED))
    narrow = TorchSlungLoadVectorEnv(4, dtype=torch.float32, **_counter(**LAG_DISTURBED))
    wide.reset(seed=3)
    narrow.reset(seed=3)
    assert torch.equal(narrow.state, wide.state.to(torch.float32))


def test_drawn_distributions_are_the_legacy_ones():
    """20000 episodes drawn by v1 (np_random) and by v2 (Philox): every initial-state component,
    the mass, the gain and the task parameters pass a two-sample KS test (p > 1e-3); the masses
    and the load's horizontal start are uniform over their documented ranges (one-sample KS)."""
    n = 20000
    for options in ({"load_mass": (0.1, 0.3), "attitude_gain": (2.0, 6.0), "task_kwargs": {"target_range": 0.4}},
                    {"task": "velocity", "task_kwargs": {"max_vertical_speed": 0.2}}):
        drawn = {}
        for draws in ("legacy", "counter"):
            env = SlungLoadVectorEnv(n, episode_draws=draws, **options)
            env.reset(seed=0)
            drawn[draws] = np.column_stack([env.state, env.load_mass] + (
                [env.attitude_gain] if env.attitude_gain is not None else []) + list(env._params.task_params))
        legacy, counter = drawn["legacy"], drawn["counter"]
        for column in range(legacy.shape[1]):
            if np.ptp(legacy[:, column]) == 0.0:  # a constant (e.g. r = e3, a fixed origin): equal
                np.testing.assert_array_equal(counter[:, column], legacy[:, column])
                continue
            p_value = stats.ks_2samp(legacy[:, column], counter[:, column]).pvalue
            assert p_value > 1e-3, (options, column, p_value)
    env = SlungLoadVectorEnv(n, episode_draws="counter", load_mass=(0.1, 0.3))
    env.reset(seed=1)
    assert stats.kstest(env.load_mass, stats.uniform(0.1, 0.2).cdf).pvalue > 1e-3
    # hover at (0, 0, 0.5), ±0.5 m per axis: the load's x and y (the projection keeps them to rounding)
    for axis in (0, 1):
        assert stats.kstest(env.state[:, axis], stats.uniform(-0.5, 1.0).cdf).pvalue > 1e-3


def test_random_kicks_have_the_legacy_rate_and_scale():
    """The kicks of one period over 200000 rows: the kicked fraction is 1 − exp(−rate·dt)
    (within 5 standard errors), half of them on the load, Δv ~ N(0, scale²) per axis (KS)."""
    n, rate, scale = 200000, 5.0, 0.4
    cfg = EnvConfig(episode_draws="counter", random_impulse_rate=rate, random_impulse_scale=scale)
    draws = episode_start.episode_draws(cfg, n)
    draws.seed(np.random.default_rng(0), 0, np.ones(n, dtype=bool))
    draws.episodes(None, np.ones(n, dtype=bool), {})
    kicked, load_dv, quad_dv = draws.kicks(None, np.full(n, 7), None)
    probability = cfg.disturbances.random_kick_probability(cfg.dt)
    assert abs(kicked.mean() - probability) < 5.0 * np.sqrt(probability * (1 - probability) / n)
    on_load = np.any(load_dv != 0.0, axis=1)
    assert not np.any(on_load & np.any(quad_dv != 0.0, axis=1)) and not np.any(~kicked & on_load)
    count = int(kicked.sum())
    assert abs(on_load.sum() / count - 0.5) < 5.0 * np.sqrt(0.25 / count)
    dv = (load_dv + quad_dv)[kicked]
    for axis in range(3):
        assert stats.kstest(dv[:, axis], stats.norm(0.0, scale).cdf).pvalue > 1e-3
    legacy = cfg.disturbances.sample_random_kicks(np.random.default_rng(0), n, cfg.dt)
    legacy_dv = (legacy[1] + legacy[2])[legacy[0]]
    assert stats.ks_2samp(legacy_dv.ravel(), dv.ravel()).pvalue > 1e-3


def test_the_kicks_of_one_call_equal_those_of_two():
    """``uniform_and_normal`` (one Philox call per period) gives the values of ``uniform`` and
    ``normal`` drawn separately, bitwise; the single env's window of kicks equals the rows'."""
    key = (np.arange(5, dtype=np.uint64), np.arange(5, 10, dtype=np.uint64))
    steps = np.array([0, 3, 7, 1000, 2 ** 20])
    unit, normal = counter_rng.uniform_and_normal(key, 0, 2, 2, 3, stream=2, first_block=3 * steps)
    np.testing.assert_array_equal(unit, counter_rng.uniform(key, 0, 2, 2, stream=2, first_block=3 * steps))
    np.testing.assert_array_equal(normal, counter_rng.normal(key, 0, 2, 3, stream=2, first_block=3 * steps + 1))
    cfg = EnvConfig(episode_draws="counter", random_impulse_rate=30.0)
    single, rows = episode_start.episode_draws(cfg, 1), episode_start.episode_draws(cfg, 1)
    for draws in (single, rows):
        draws.seed(None, 5, np.ones(1, dtype=bool))
        draws.episodes(None, np.ones(1, dtype=bool), {})
    for step in (0, 1, 63, 64, 130):
        for a, b in zip(single.kicks(None, step, None), rows.kicks(None, np.array([step]), None)):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
    # the eager engines' compacted kicks (normals of the kicked rows only) equal the all-rows draw
    n = 5000
    key = counter_rng.keys_from_seeds(3, n)
    step, sub_env, episode = np.arange(n) % 300, np.zeros(n, dtype=np.int64), np.arange(n) % 4
    stepping = np.arange(n) % 7 != 0
    kicks = [episode_start.counter_kicks(cfg, key, sub_env, episode, step, counter_rng.NUMPY_WORDS,
                                         episode_start.ARRAY_OPS, stepping, compact=compact) for compact in (False, True)]
    assert 0 < kicks[0][0].sum() < n and not kicks[0][0][~stepping].any()
    for a, b in zip(*kicks):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)


def test_copies_continue_the_same_draws():
    """pickle and deepcopy of v2 envs (numpy, torch, single) continue the same rollout."""
    rng = np.random.default_rng(0)
    for env in (SlungLoadEnv(**_counter(**LAG_DISTURBED)), SlungLoadVectorEnv(2, **_counter(**LAG_DISTURBED)),
                TorchSlungLoadVectorEnv(2, **_counter(**LAG_DISTURBED))):
        env.reset(seed=2)
        twins = (pickle.loads(pickle.dumps(env)), copy.deepcopy(env))
        n = getattr(env, "num_envs", None)
        for _ in range(80):
            action = _actions(rng, 1)[0] if n is None else _actions(rng, n)
            expected = _numpy(env.step(action)[0])
            for twin in twins:
                np.testing.assert_array_equal(_numpy(twin.step(action)[0]), expected)


def test_the_option_and_the_ids():
    """``episode_draws`` is declared once (EnvConfig), validated with a ValueError naming it;
    the v2 ids set it to "counter", the v1 ids keep their registered kwargs (the legacy stream)."""
    for bad in ("Counter", "philox", "", None, 1, True, ("counter",)):
        with pytest.raises(ValueError, match="episode_draws"):
            SlungLoadEnv(episode_draws=bad)
        with pytest.raises(ValueError, match="episode_draws"):
            SlungLoadVectorEnv(2, episode_draws=bad)
    assert "episode_draws" in EnvConfig.option_names()
    for env_id, (task, steps) in slungload_gym.ENV_IDS.items():
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == steps
        if env_id.endswith("-v2"):
            assert spec.kwargs == {"task": task, "episode_draws": "counter"}
            assert gym.make(env_id).unwrapped.config.episode_draws == "counter"
        else:
            assert spec.kwargs == {"task": task}
            assert gym.make(env_id).unwrapped.config.episode_draws == "legacy"
    assert len(V2_IDS) == 4


def test_v1_still_draws_the_legacy_stream():
    """A v1 env's first episode is :func:`episode_start.sample_episodes` of its seeded
    np_random, as before (the shipped checkpoints' stream; scripts/rollout_hash.py checks all)."""
    env = gym.make("slungload_gym/SlungLoad-v1", load_mass=(0.1, 0.3)).unwrapped
    env.reset(seed=8)
    cfg = EnvConfig.from_options({"load_mass": (0.1, 0.3)})
    legacy = episode_start.sample_episodes(cfg, np.random.Generator(np.random.PCG64(8)), 1, {})
    np.testing.assert_array_equal(env.state, legacy["state"][0])
    assert env.load_mass == legacy["load_mass"][0]
