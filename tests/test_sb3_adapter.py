"""SB3VecEnvAdapter: SB3 VecEnv conventions on top of a SAME_STEP Gymnasium vector env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv

pytest.importorskip("stable_baselines3")
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize  # noqa: E402

from slungload_baselines.sb3_vec_env import SB3VecEnvAdapter, make_sb3_vec_env, vector_info_row  # noqa: E402


class CounterEnv(gym.Env):
    """Tiny env with known episode structure: terminates when the running sum of actions reaches +3,
    truncates (itself) after `limit` steps; the reset info carries a per-env reset counter."""

    def __init__(self, limit: int = 5):
        self.observation_space = spaces.Box(-100.0, 100.0, (2,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.limit = limit
        self.resets = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.resets += 1
        self.total = float(self.np_random.uniform(-0.5, 0.5))
        self.t = 0
        return self._obs(), {"reset_count": self.resets, "start_total": self.total}

    def _obs(self):
        return np.array([self.total, self.t], dtype=np.float32)

    def step(self, action):
        self.total += float(action[0])
        self.t += 1
        terminated = self.total >= 3.0
        truncated = (not terminated) and self.t >= self.limit
        info = {"step_total": self.total, "t": self.t, "pair": np.array([self.total, self.t])}
        return self._obs(), float(self.total), terminated, truncated, info


def counter_vector_env(n: int, limit: int = 5) -> SyncVectorEnv:
    return SyncVectorEnv([lambda: CounterEnv(limit) for _ in range(n)], autoreset_mode=AutoresetMode.SAME_STEP)


def cartpole_vector_env(n: int, limit: int) -> SyncVectorEnv:
    return SyncVectorEnv(
        [lambda: gym.make("CartPole-v1", max_episode_steps=limit) for _ in range(n)],
        autoreset_mode=AutoresetMode.SAME_STEP,
    )


@pytest.mark.parametrize("writable_infos", [False, True])
def test_matches_dummy_vec_env_across_terminations_and_truncations(writable_infos):
    n, limit, steps = 6, 14, 120
    adapter = SB3VecEnvAdapter(cartpole_vector_env(n, limit), writable_infos=writable_infos)
    dummy = DummyVecEnv([lambda: gym.make("CartPole-v1", max_episode_steps=limit) for _ in range(n)])
    adapter.seed(11)
    dummy.seed(11)
    np.testing.assert_array_equal(adapter.reset(), dummy.reset())
    actions = np.random.default_rng(0).integers(0, 2, size=(steps, n))
    seen_terminated = seen_truncated = 0
    for t in range(steps):
        obs_a, rew_a, done_a, info_a = adapter.step(actions[t])
        obs_d, rew_d, done_d, info_d = dummy.step(actions[t])
        np.testing.assert_array_equal(obs_a, obs_d)
        np.testing.assert_array_equal(rew_a, rew_d)
        np.testing.assert_array_equal(done_a, done_d)
        assert rew_a.dtype == np.float32 and done_a.dtype == np.bool_ and len(info_a) == n
        for ia, id_ in zip(info_a, info_d):
            assert ia["TimeLimit.truncated"] == id_["TimeLimit.truncated"]
            assert ("terminal_observation" in ia) == ("terminal_observation" in id_)
            if "terminal_observation" in ia:
                np.testing.assert_array_equal(ia["terminal_observation"], id_["terminal_observation"])
                seen_truncated += ia["TimeLimit.truncated"]
                seen_terminated += not ia["TimeLimit.truncated"]
    assert seen_terminated > 0 and seen_truncated > 0  # both branches exercised


def test_done_info_carries_final_step_info_and_reset_infos_update():
    n = 4
    vec = counter_vector_env(n, limit=5)
    adapter = SB3VecEnvAdapter(vec)
    adapter.seed(0)
    adapter.reset()
    assert [d["reset_count"] for d in adapter.reset_infos] == [1] * n
    starts = [d["start_total"] for d in adapter.reset_infos]
    # sub-env 0 pushes +1 (terminates at step 3 or 4), the others push 0 (truncate at step 5)
    action = np.zeros((n, 1), np.float32)
    action[0, 0] = 1.0
    history = []
    for t in range(1, 6):
        obs, rewards, dones, infos = adapter.step(action)
        history.append((obs.copy(), dones.copy(), infos))
    first_done = [next(k for k, (_, d, _) in enumerate(history) if d[i]) for i in range(n)]
    expected_len0 = next(k for k in range(1, 6) if starts[0] + k >= 3.0)
    assert first_done[0] + 1 == expected_len0
    assert first_done[1:] == [4, 4, 4]
    for i in range(n):
        obs, dones, infos = history[first_done[i]]
        info = infos[i]
        steps = first_done[i] + 1
        # final obs = [running total, t] of the finished episode; obs[i] is already the new episode's first
        np.testing.assert_allclose(info["terminal_observation"], [starts[i] + action[i, 0] * steps, steps], rtol=1e-6)
        assert obs[i, 1] == 0.0
        assert info["TimeLimit.truncated"] == (i != 0)
        assert info["t"] == steps and info["step_total"] == pytest.approx(starts[i] + action[i, 0] * steps)
        assert adapter.reset_infos[i]["reset_count"] == 2
        assert "final_obs" not in adapter.reset_infos[i] and "step_total" not in adapter.reset_infos[i]


@pytest.mark.parametrize("select", ["scalars", "all", ("t",), ()])
def test_done_info_keys_selects_final_step_entries(select):
    adapter = SB3VecEnvAdapter(counter_vector_env(2, limit=2), done_info_keys=select)
    adapter.reset()
    adapter.step(np.zeros((2, 1), np.float32))
    _, _, dones, infos = adapter.step(np.zeros((2, 1), np.float32))
    assert dones.all()
    expected = {"scalars": {"step_total", "t"}, "all": {"step_total", "t", "pair"}}.get(select, set(select))
    for i, info in enumerate(infos):
        assert set(info) == expected | {"terminal_observation", "TimeLimit.truncated"}
        if "pair" in info:
            np.testing.assert_allclose(info["pair"], info["terminal_observation"], rtol=1e-6)
        reset_expected = {"scalars": {"reset_count", "start_total"}, "all": {"reset_count", "start_total"}}
        assert set(adapter.reset_infos[i]) == reset_expected.get(select, set())
    with pytest.raises(ValueError, match="done_info_keys"):
        SB3VecEnvAdapter(counter_vector_env(2), done_info_keys="everything")


def test_info_keys_copied_for_every_sub_env():
    adapter = SB3VecEnvAdapter(counter_vector_env(3), info_keys=("t",))
    adapter.reset()
    _, _, _, infos = adapter.step(np.zeros((3, 1), np.float32))
    assert [d["t"] for d in infos] == [1, 1, 1]


def test_shared_not_done_info_is_read_only_and_copies_are_plain_dicts():
    import copy
    import pickle

    adapter = SB3VecEnvAdapter(counter_vector_env(3))
    adapter.reset()
    action = np.array([[1.0], [0.0], [0.0]], np.float32)
    _, _, dones, infos = adapter.step(action)
    assert not dones.any()
    with pytest.raises(TypeError, match="writable_infos"):
        infos[1]["x"] = 1
    for clone in (infos[1].copy(), copy.copy(infos[1]), copy.deepcopy(infos)[1], pickle.loads(pickle.dumps(infos))[1]):
        assert type(clone) is dict and clone == {"TimeLimit.truncated": False}
        clone["x"] = 1  # writable
    writable = SB3VecEnvAdapter(counter_vector_env(3), writable_infos=True)
    writable.reset()
    _, _, _, infos = writable.step(action)
    infos[0]["x"] = 1
    assert "x" not in infos[1] and all(type(d) is dict for d in infos)
    for _ in range(3):  # sub-env 0 terminates (total >= 3) within 4 steps; its info is a fresh dict
        _, _, dones, infos = adapter.step(action)
        if dones[0]:
            infos[0]["x"] = 1
            break
    assert dones[0]


def test_seed_handling_matches_vector_env_and_is_used_once():
    n = 3
    adapter = SB3VecEnvAdapter(counter_vector_env(n))
    raw = counter_vector_env(n)
    assert adapter.seed(7) == [7, 8, 9]
    obs_a = adapter.reset()
    obs_r, _ = raw.reset(seed=7)
    np.testing.assert_array_equal(obs_a, obs_r)
    assert adapter._seeds == [None] * n
    adapter._seeds = [5, None, 2]
    obs_a = adapter.reset()
    obs_r, _ = raw.reset(seed=[5, None, 2])
    np.testing.assert_array_equal(obs_a[[0, 2]], obs_r[[0, 2]])


def test_options_and_mode_errors():
    adapter = SB3VecEnvAdapter(counter_vector_env(2))
    adapter.set_options([{"a": 1}, {"a": 2}])
    with pytest.raises(ValueError, match="options"):
        adapter.reset()
    next_step = SyncVectorEnv([lambda: CounterEnv() for _ in range(2)])
    with pytest.raises(ValueError, match="SAME_STEP"):
        SB3VecEnvAdapter(next_step)
    with pytest.raises(TypeError, match="VectorEnv"):
        SB3VecEnvAdapter(CounterEnv())
    with pytest.raises(RuntimeError, match="step_async"):
        adapter.step_wait()


def test_attr_and_method_access():
    adapter = SB3VecEnvAdapter(counter_vector_env(3))
    assert adapter.get_attr("num_envs") == [3, 3, 3]
    assert adapter.get_attr("num_envs", indices=1) == [3]
    adapter.set_attr("custom_flag", 4.5)
    assert adapter.get_attr("custom_flag", indices=[0, 2]) == [4.5, 4.5]
    adapter.set_attr("per_env", np.arange(3.0))
    adapter.set_attr("per_env", -1.0, indices=[1])
    assert adapter.get_attr("per_env") == [0.0, -1.0, 2.0]
    with pytest.raises(ValueError, match="subset"):
        adapter.set_attr("custom_flag", 1.0, indices=[0])
    with pytest.raises(AttributeError, match="no_such_attr"):
        adapter.get_attr("no_such_attr")
    assert adapter.has_attr("num_envs") and not adapter.has_attr("no_such_attr")
    assert len(adapter.env_method("call", "resets")) == 3  # SyncVectorEnv.call -> tuple of per-env values
    assert adapter.env_is_wrapped(gym.wrappers.TimeLimit) == [False] * 3
    wrapped = SB3VecEnvAdapter(cartpole_vector_env(2, 10))
    assert wrapped.env_is_wrapped(gym.wrappers.TimeLimit) == [True, True]


def test_vec_monitor_episode_returns_and_vec_normalize():
    n = 4
    monitor = VecMonitor(SB3VecEnvAdapter(counter_vector_env(n, limit=5)))
    monitor.seed(3)
    monitor.reset()
    returns = np.zeros(n)
    lengths = np.zeros(n, int)
    episodes = 0
    rng = np.random.default_rng(1)
    for _ in range(30):
        _, rewards, dones, infos = monitor.step(rng.uniform(-1, 1, (n, 1)).astype(np.float32))
        returns += rewards
        lengths += 1
        for i in np.flatnonzero(dones):
            assert infos[i]["episode"]["r"] == pytest.approx(returns[i], abs=1e-5)
            assert infos[i]["episode"]["l"] == lengths[i]
            returns[i], lengths[i] = 0.0, 0
            episodes += 1
    assert episodes >= n * 5
    norm = VecNormalize(SB3VecEnvAdapter(counter_vector_env(n, limit=3)), norm_reward=True)
    norm.reset()
    for _ in range(6):
        obs, _, dones, infos = norm.step(np.zeros((n, 1), np.float32))
        assert np.all(np.isfinite(obs))
        for i in np.flatnonzero(dones):
            raw = norm.unnormalize_obs(infos[i]["terminal_observation"])
            assert raw[1] == pytest.approx(3.0, abs=1e-4)  # the final obs, normalised in place by VecNormalize


def test_vector_info_row_masks_and_nesting():
    info = {"a": np.array([1.0, 2.0]), "_a": np.array([False, True]), "b": {"c": np.array([3, 4])}, "s": 5}
    assert vector_info_row(info, 0) == {"b": {"c": 3}, "s": 5}
    assert vector_info_row(info, 1) == {"a": 2.0, "b": {"c": 4}, "s": 5}


def test_ppo_smoke_on_adapter():
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    env = SB3VecEnvAdapter(
        SyncVectorEnv([lambda: gym.make("Pendulum-v1") for _ in range(8)], autoreset_mode=AutoresetMode.SAME_STEP)
    )
    model = PPO("MlpPolicy", VecMonitor(env), n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512


# --- the real slung-load vector env (skipped until slungload_gym.vector_env exists) -----------------

def _slungload_available() -> bool:
    try:
        import slungload_gym  # noqa: F401

        return "slungload_gym/SlungLoad-v1" in gym.registry
    except Exception:  # pragma: no cover - env package incomplete
        return False


needs_slungload = pytest.mark.skipif(not _slungload_available(), reason="slungload_gym env not registered yet")


@needs_slungload
def test_slungload_terminal_observation_is_vector_final_obs():
    n, steps = 8, 60
    adapter = make_sb3_vec_env("slungload_gym/SlungLoad-v1", n, max_episode_steps=25)
    raw = gym.make_vec("slungload_gym/SlungLoad-v1", num_envs=n, vectorization_mode="vector_entry_point",
                       max_episode_steps=25, autoreset_mode="same_step")
    assert adapter.observation_space == raw.single_observation_space
    adapter.seed(4)
    obs_a = adapter.reset()
    obs_r, _ = raw.reset(seed=4)
    np.testing.assert_array_equal(obs_a, obs_r)
    rng = np.random.default_rng(2)
    # strong random actions so that some episodes terminate before the 25-step limit
    actions = rng.uniform(-1, 1, (steps, n, 3)).astype(np.float32)
    done_count = 0
    for t in range(steps):
        obs_a, rew_a, done_a, info_a = adapter.step(actions[t])
        obs_r, rew_r, term_r, trunc_r, info_r = raw.step(actions[t])
        np.testing.assert_array_equal(obs_a, obs_r)
        np.testing.assert_allclose(rew_a, np.asarray(rew_r, np.float32))
        np.testing.assert_array_equal(done_a, term_r | trunc_r)
        assert np.all(np.isfinite(obs_a)) and np.all(np.isfinite(rew_a))
        for i in np.flatnonzero(done_a):
            done_count += 1
            np.testing.assert_array_equal(info_a[i]["terminal_observation"], np.asarray(info_r["final_obs"][i]))
            assert info_a[i]["TimeLimit.truncated"] == bool(trunc_r[i] and not term_r[i])
            assert isinstance(info_a[i]["termination"], (int, np.integer))  # a numeric code (0 = none)
            assert bool(info_a[i]["termination"]) == bool(term_r[i])
            assert "reference_position" not in info_a[i]  # (N, 3) entries only with done_info_keys="all"
            for key in ("tension", "reward_position"):
                assert info_a[i][key] == info_r["final_info"][key][i]
    assert done_count >= n  # every sub-env finished at least one episode (limit 25 < 60 steps)
    assert len(adapter.reset_infos) == n


@needs_slungload
def test_slungload_ppo_smoke_and_get_attr():
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    adapter = make_sb3_vec_env("slungload_gym/SlungLoad-v1", 8)
    assert len(adapter.get_attr("dt")) == 8
    model = PPO("MlpPolicy", VecMonitor(adapter), n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512


def test_bench_quick_smoke(tmp_path):
    """`slungload bench --quick` runs end to end and writes consistent JSON + markdown (no timing asserts)."""
    import json

    from slungload_benchmarks import bench

    env_id = "slungload_gym/SlungLoad-v1" if _slungload_available() else "Pendulum-v1"
    out = tmp_path / "bench"
    copy = tmp_path / "docs" / "benchmark.md"
    assert bench.main(["--quick", "--repeats", "1", "--target-seconds", "0.01", "--env-id", env_id,
                       "--out", str(out), "--copy-to", str(copy)]) == 0
    data = json.loads((out / "bench.json").read_text())
    assert set(data["single"]) == {"ours", "Pendulum-v1", "CartPole-v1"}
    for n in data["settings"]["vector_ns"]:
        for name in ("ours", "sync_pendulum", "sync_ours"):
            assert data["vector"][name][str(n)]["best"] > 0
    assert data["ppo"]["adapter"]["learn"]["best"] > 0 and data["ppo"]["null"]["learn"]["best"] > 0
    ratio = data["ratios"]["single_vs_pendulum"]
    assert ratio["value"] == pytest.approx(data["single"]["ours"]["best"] / data["single"]["Pendulum-v1"]["best"])
    table = (out / "bench.md").read_text()
    assert copy.read_text() == table and data["machine"]["cpu"] in table and "Ratios vs targets" in table
