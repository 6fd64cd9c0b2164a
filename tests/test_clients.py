"""Real third-party clients over the registered envs (no mocks): TorchRL's GymEnv (Gymnasium's
AsyncVectorEnv of single envs in subprocesses) and GymWrapper (the native vector env in SAME_STEP
and DISABLED autoreset, and the torch engine in float32 and float64), Gymnasium's vector wrappers
over the native vector env, a CleanRL-style single-env wrapper stack in a SyncVectorEnv and a
CleanRL-style tensor loop on the torch engine, skrl's default trainer and SB3's PPO on both
engines, and rl-zoo3's train and enjoy (numpy: it builds SB3 VecEnvs of gym.make single envs). The TorchRL tests are skipped when
torchrl / tensordict are not installed (extra ``torchrl``, also in ``dev``)."""

from __future__ import annotations

import math
import multiprocessing

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import slungload_gym
from slungload_gym import TERMINATION_REASONS

HOVER_ID = next(iter(slungload_gym.ENV_IDS))
# Short episodes with both kinds of ends: random actions swing the cable past 0.3 rad at
# different steps (terminations), the others are truncated at step 20.
SHORT = dict(max_episode_steps=20, max_cable_angle=0.3)
INFO_KEYS = tuple(gym.make(HOVER_ID).reset(seed=0)[1])  # every info key of the env
DT = gym.make(HOVER_ID).unwrapped.dt


@pytest.fixture(scope="module")
def torchrl():
    """torchrl, imported here (not at collection) because its import sets the process-wide
    multiprocessing start method to "spawn"; the previous one is restored afterwards."""
    before = multiprocessing.get_start_method(allow_none=True)
    module = pytest.importorskip("torchrl")
    pytest.importorskip("tensordict")
    yield module
    if multiprocessing.get_start_method(allow_none=True) != before:
        multiprocessing.set_start_method(before, force=True)


def assert_numeric_infos(td) -> None:
    """Every info key is in the tensordict's "next" entry, numeric (not object/bool) and finite."""
    import torch

    for key in INFO_KEYS:
        assert key in td["next"].keys(), key
        value = td["next", key]
        assert value.dtype.is_floating_point or value.dtype in (torch.int64, torch.int32), (key, value.dtype)
        assert torch.isfinite(value.double()).all(), key
    codes = td["next", "termination"]
    assert codes.dtype == torch.int64
    assert ((codes >= 0) & (codes < len(TERMINATION_REASONS))).all()


# ---------------------------------------------------------------------------------------------
# TorchRL


def test_torchrl_gymenv_async_subprocesses(torchrl):
    """GymEnv(id, num_envs=8): TorchRL builds Gymnasium's AsyncVectorEnv of ``gym.make(id)``
    in subprocesses started with "spawn" (set by ``import torchrl``); a spawned child imports
    only gymnasium, so the id is passed as "slungload_gym:<id>" (Gymnasium imports the module,
    which registers the ids, before the lookup). The plain id works only where the main module
    itself imports slungload_gym (a script, not pytest) or with the "fork" start method."""
    import torch
    from torchrl.envs import GymEnv, check_env_specs

    env = GymEnv(f"slungload_gym:{HOVER_ID}", num_envs=8)
    try:
        assert env.batch_size == torch.Size([8])
        # TorchRL registers an info reader (terminal_obs_reader) on an async env by itself:
        # this is where a missing "termination" at reset used to raise a KeyError.
        assert env.base_env.info_dict_reader
        check_env_specs(env)
        env.set_seed(0)
        torch.manual_seed(0)
        td = env.rollout(300, break_when_any_done=False)
        assert td.batch_size == torch.Size([8, 300])
        assert_numeric_infos(td)
        assert td["next", "done"].sum() >= 8  # many episode ends (random actions terminate early)
        assert torch.isfinite(td["next", "observation"]).all()
        assert torch.isfinite(td["next", "reward"]).all()
        # Note: AsyncVectorEnv's default autoreset is NEXT_STEP, whose final observation and info
        # TorchRL's VecGymEnvTransform does not find (it expects SAME_STEP's info["final_obs"]):
        # at a done step TorchRL writes zeros as the next observation and infos, and the step after
        # is the reset step (reward 0). That is TorchRL's handling, not the env's; wrap
        # make_vec(..., autoreset_mode="same_step" or "disabled") with GymWrapper for exact data.
    finally:
        env.close()


def test_torchrl_gymenv_single_auto_register_info_dict(torchrl):
    import torch
    from torchrl.envs import GymEnv, check_env_specs

    env = GymEnv(HOVER_ID)
    try:
        assert not env.info_dict_reader
        env = env.auto_register_info_dict()  # used to fail: 'float' object has no attribute 'dtype'
        check_env_specs(env)
        env.set_seed(0)
        torch.manual_seed(0)
        td = env.rollout(200, break_when_any_done=False)
        assert_numeric_infos(td)
        assert td["next", "done"].any()
    finally:
        env.close()


def test_torchrl_gymwrapper_refuses_next_step(torchrl):
    """GymWrapper reads ``autoreset_mode`` (it used to raise AttributeError) and refuses NEXT_STEP."""
    from torchrl.envs import GymWrapper

    venv = gym.make_vec(HOVER_ID, num_envs=2, vectorization_mode="vector_entry_point")
    assert venv.autoreset_mode is AutoresetMode.NEXT_STEP
    with pytest.raises(RuntimeError, match="auto-reset mode must be one of SAME_STEP or DISABLED"):
        GymWrapper(venv)
    venv.close()


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.DISABLED], ids=lambda m: m.name)
def test_torchrl_gymwrapper_native_vector_env(torchrl, mode):
    import torch
    from torchrl.envs import GymWrapper, check_env_specs

    n, steps = 8, 60
    venv = gym.make_vec(HOVER_ID, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **SHORT)
    env = GymWrapper(venv)
    try:
        if mode is AutoresetMode.DISABLED:
            # TorchRL resets the ended sub-envs itself (reset_mask): no info reader yet.
            assert not env.info_dict_reader
            env = env.auto_register_info_dict()
        else:
            # TorchRL wraps a SAME_STEP env in VecGymEnvTransform with a terminal_obs_reader, which
            # puts info["final_obs"] / info["final_info"] back as the step's "next" data.
            assert env.base_env.info_dict_reader
        # The rollout comes first, from the env's first reset: TorchRL's VecGymEnvTransform (SAME_STEP)
        # answers a later plain reset() that follows a step where only some sub-envs ended with the
        # data it saved at that step (stale rows for the sub-envs that had not ended), so a
        # rollout after check_env_specs could start from stale root data.
        env.set_seed(0)
        torch.manual_seed(0)
        td = env.rollout(steps, break_when_any_done=False)
        assert td.batch_size == torch.Size([n, steps])
        assert_numeric_infos(td)

        nxt = td["next"]
        done = nxt["done"].squeeze(-1)
        terminated = nxt["terminated"].squeeze(-1)
        truncated = nxt["truncated"].squeeze(-1)
        t_next, t_root = nxt["time"], td["time"]
        code = nxt["termination"]
        assert done.sum(1).min() >= 2  # every sub-env crosses episode ends
        assert terminated.any() and truncated.any()
        assert ((done[:, 1:].int() - done[:, :-1].int()) != 0).any()  # ends at different steps
        # Each step advances its episode by one control period from the root's time.
        torch.testing.assert_close(t_next, t_root + DT, rtol=0, atol=1e-9)
        # A done step's "next" is the true final step (not the reset): its code names the
        # termination, truncation happens at step 20.
        assert (terminated == (code != 0)).all()
        assert (code[terminated] > 0).all()
        torch.testing.assert_close(t_next[truncated & ~terminated],
                                   torch.full_like(t_next[truncated & ~terminated], SHORT["max_episode_steps"] * DT))
        # After a done the next root is a fresh episode (time 0, new observation) and otherwise it
        # is the previous step's next data.
        ended = done[:, :-1]
        assert (t_root[:, 1:][ended] == 0).all()
        assert (td["observation"][:, 1:][ended] != nxt["observation"][:, :-1][ended]).any(-1).all()
        torch.testing.assert_close(td["observation"][:, 1:][~ended], nxt["observation"][:, :-1][~ended], rtol=0, atol=0)
        assert (t_root[:, 1:][~ended] == t_next[:, :-1][~ended]).all()
        # The env itself agrees with the last step: its clock (SAME_STEP has already reset the
        # sub-envs that ended there) and its step counter.
        last_done = done[:, -1].numpy()
        expected = np.where(last_done & (mode is AutoresetMode.SAME_STEP), 0.0, t_next[:, -1].numpy())
        np.testing.assert_allclose(venv.unwrapped.time, expected, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(venv.unwrapped.elapsed_steps, np.round(expected / DT).astype(np.int64))
        check_env_specs(env)
    finally:
        env.close()


# ---------------------------------------------------------------------------------------------
# Gymnasium's vector wrappers over the native vector env


@pytest.mark.parametrize("mode", [None, AutoresetMode.SAME_STEP], ids=["default-NEXT_STEP", "SAME_STEP"])
def test_gymnasium_vector_wrappers(mode):
    from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics, TransformObservation

    n, steps = 6, 300
    kwargs = {} if mode is None else {"autoreset_mode": mode}
    base = gym.make_vec(HOVER_ID, num_envs=n, vectorization_mode="vector_entry_point", **SHORT, **kwargs)
    expected_mode = AutoresetMode.NEXT_STEP if mode is None else mode
    assert base.metadata["autoreset_mode"] is expected_mode
    if mode is AutoresetMode.SAME_STEP:
        # Gymnasium's observation wrappers refuse SAME_STEP (they cannot transform info["final_obs"]).
        with pytest.raises(ValueError, match="NEXT_STEP or DISABLED"):
            NormalizeObservation(base)
        norm, env = None, RecordEpisodeStatistics(base)
    else:
        norm = NormalizeObservation(base)
        env = RecordEpisodeStatistics(TransformObservation(norm, lambda obs: np.clip(obs, -5.0, 5.0)))
    assert env.metadata["autoreset_mode"] is expected_mode

    obs, _ = env.reset(seed=0)
    mean0 = None if norm is None else norm.obs_rms.mean.copy()
    next_step = expected_mode is AutoresetMode.NEXT_STEP
    rng = np.random.default_rng(0)
    ret, length = np.zeros(n), np.zeros(n, dtype=np.int64)  # our own count of the running episodes
    pending = np.zeros(n, dtype=bool)  # NEXT_STEP: ended at the previous step, so this step resets
    episodes = 0
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, (n, 3)).astype(np.float32))
        assert obs.shape == (n, 12) and np.isfinite(obs).all()
        assert norm is None or np.abs(obs).max() <= 5.0
        assert np.isfinite(reward).all()
        done = terminated | truncated
        if next_step:  # the reset step (action ignored): reward 0, not ended, not counted
            assert (reward[pending] == 0).all() and not done[pending].any()
            counted = ~pending
        else:  # SAME_STEP: this step is already the new episode's first
            counted = np.ones(n, dtype=bool)
        ret[counted] += reward[counted]
        length[counted] += 1
        if done.any():
            np.testing.assert_array_equal(info["_episode"], done)
            np.testing.assert_array_equal(info["episode"]["l"][done], length[done])
            np.testing.assert_allclose(info["episode"]["r"][done], ret[done], rtol=1e-9, atol=1e-12)
            episodes += int(done.sum())
        else:
            assert "episode" not in info
        ret[done], length[done] = 0.0, 0
        pending = done & next_step
    assert episodes >= 2 * n
    assert len(env.length_queue) == min(episodes, 100)
    if norm is not None:
        assert norm.obs_rms.count > steps * n  # updated at every step with the whole batch
        assert np.isfinite(norm.obs_rms.mean).all() and np.isfinite(norm.obs_rms.var).all()
        assert np.abs(norm.obs_rms.mean - mean0).max() > 1e-2  # the running mean moves
        assert (norm.obs_rms.var > 0).all()
    env.close()


# ---------------------------------------------------------------------------------------------
# CleanRL-style single-env stack (ppo_continuous_action.py) in a SyncVectorEnv


def _cleanrl_env(gamma: float = 0.99):
    def thunk():
        env = gym.make(HOVER_ID, max_episode_steps=30, max_cable_angle=0.3)
        env = gym.wrappers.FlattenObservation(env)
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env = gym.wrappers.ClipAction(env)
        env = gym.wrappers.NormalizeObservation(env)
        env = gym.wrappers.TransformObservation(env, lambda obs: np.clip(obs, -10, 10), env.observation_space)
        env = gym.wrappers.NormalizeReward(env, gamma=gamma)
        env = gym.wrappers.TransformReward(env, lambda reward: np.clip(reward, -10, 10))
        return env

    return thunk


def test_cleanrl_style_stack():
    n = 4
    envs = gym.vector.SyncVectorEnv([_cleanrl_env() for _ in range(n)])
    assert isinstance(envs.single_action_space, gym.spaces.Box)
    obs, _ = envs.reset(seed=1)
    assert obs.shape == (n, 12) and np.isfinite(obs).all()
    rng = np.random.default_rng(1)
    lengths = []
    for _ in range(100):
        action = rng.uniform(-2, 2, (n, 3)).astype(np.float32)  # outside the box: ClipAction
        obs, reward, terminated, truncated, info = envs.step(action)
        assert np.isfinite(obs).all() and np.abs(obs).max() <= 10
        assert np.isfinite(reward).all() and np.abs(reward).max() <= 10
        if "episode" in info:
            mask = info["_episode"]
            np.testing.assert_array_equal(mask, terminated | truncated)
            assert np.isfinite(info["episode"]["r"][mask]).all()
            lengths += info["episode"]["l"][mask].tolist()
    assert len(lengths) >= n and all(1 <= length <= 30 for length in lengths)
    envs.close()


# ---------------------------------------------------------------------------------------------
# TorchRL over the torch engine (float32 and float64), and skrl's default trainer


@pytest.mark.parametrize("dtype_name", ["float32", "float64"])
def test_torchrl_gymwrapper_torch_engine_with_reward_sum(torchrl, dtype_name):
    """GymWrapper on backend="torch": the reward spec follows the engine's dtype and shape
    (env.reward_space); failed on 8b62a9b with a float32/float64 reward mismatch, and RewardSum's
    episode_reward became (N, N)."""
    import torch
    from torchrl.collectors import Collector
    from torchrl.envs import GymWrapper, RewardSum, TransformedEnv, check_env_specs

    dtype = getattr(torch, dtype_name)
    n = 4
    venv = gym.make_vec(HOVER_ID, num_envs=n, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.SAME_STEP, backend="torch", dtype=dtype, **SHORT)
    env = TransformedEnv(GymWrapper(venv), RewardSum())
    try:
        check_env_specs(env)
        collector = Collector(env, policy=None, frames_per_batch=n * 30, total_frames=n * 60)
        for batch in collector:
            reward = batch["next", "reward"]
            assert reward.dtype == dtype and reward.shape == batch.batch_size
            episode = batch["next", "episode_reward"]
            assert episode.shape == reward.shape and torch.isfinite(episode).all()
            done = batch["next", "done"].reshape(batch.batch_size)
            assert done.any()  # episodes end within 30 steps (angle or step 20)
            # The running sum restarts after each end: it never exceeds 20 steps of reward.
            assert (episode <= SHORT["max_episode_steps"] * 1.0 + 1e-5).all()
        collector.shutdown()
    finally:
        env.close()


class _SkrlPolicy:  # built lazily: skrl is an optional client
    @staticmethod
    def models(env):
        import torch
        from skrl.models.torch import DeterministicMixin, GaussianMixin, Model

        class Policy(GaussianMixin, Model):
            def __init__(self, observation_space, action_space, device):
                Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
                GaussianMixin.__init__(self, clip_actions=True)
                self.net = torch.nn.Sequential(torch.nn.Linear(self.num_observations, 16), torch.nn.Tanh(),
                                               torch.nn.Linear(16, self.num_actions))
                self.log_std = torch.nn.Parameter(torch.full((self.num_actions,), -1.0))

            def compute(self, inputs, role=""):
                return self.net(inputs["observations"]), {"log_std": self.log_std}

        class Value(DeterministicMixin, Model):
            def __init__(self, observation_space, action_space, device):
                Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
                DeterministicMixin.__init__(self)
                self.net = torch.nn.Sequential(torch.nn.Linear(self.num_observations, 16), torch.nn.Tanh(),
                                               torch.nn.Linear(16, 1))

            def compute(self, inputs, role=""):
                return self.net(inputs["observations"]), {}

        args = (env.observation_space, env.action_space, env.device)
        return {"policy": Policy(*args), "value": Value(*args)}


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_skrl_default_trainer_on_the_native_vector_env(backend):
    """skrl's SequentialTrainer with PPO over wrap_env(native vector env); it calls env.render()
    through VectorEnv.call, which the native envs lacked (AttributeError on 8b62a9b)."""
    pytest.importorskip("skrl")
    import torch
    from skrl.agents.torch.ppo import PPO
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.memories.torch import RandomMemory
    from skrl.trainers.torch import SequentialTrainer

    torch.manual_seed(0)
    extra = {"backend": "torch", "dtype": torch.float32} if backend == "torch" else {}
    venv = gym.make_vec(HOVER_ID, num_envs=4, vectorization_mode="vector_entry_point", **SHORT, **extra)
    venv.reset(seed=0)
    assert venv.unwrapped.call("dt") == (DT,) * 4 and len(venv.unwrapped.get_attr("time")) == 4
    env = wrap_env(venv, wrapper="gymnasium")
    memory = RandomMemory(memory_size=16, num_envs=env.num_envs, device=env.device)
    agent = PPO(models=_SkrlPolicy.models(env), memory=memory, observation_space=env.observation_space,
                action_space=env.action_space, device=env.device,
                cfg={"rollouts": 16, "learning_epochs": 1, "mini_batches": 1})
    # close_environment_at_exit off: skrl's atexit hook would log into pytest's closed streams.
    trainer = SequentialTrainer(env=env, agents=agent, cfg={"timesteps": 40, "headless": False,
                                                            "disable_progressbar": True,
                                                            "close_environment_at_exit": False})
    trainer.train()  # the default (not headless) trainer renders: call("render")
    for parameter in agent.policy.parameters():
        assert torch.isfinite(parameter).all()
    env.close()


def test_vector_env_call_get_attr_set_attr_like_sync_vector_env():
    venv = slungload_gym.SlungLoadVectorEnv(3)
    sync = gym.vector.SyncVectorEnv([lambda: slungload_gym.SlungLoadEnv() for _ in range(3)])
    venv.reset(seed=0)
    sync.reset(seed=0)
    assert venv.call("dt") == sync.call("dt")
    assert venv.get_attr("max_episode_steps") == (venv.max_episode_steps,) * 3
    times = venv.get_attr("time")  # one row per sub-env
    assert len(times) == 3 and all(np.ndim(t) == 0 for t in times)
    assert venv.call("render") == (None,) * 3
    venv.set_attr("max_episode_steps", 50)
    assert venv.max_episode_steps == 50
    venv.set_attr("max_episode_steps", [60, 60, 60])
    assert venv.max_episode_steps == 60
    with pytest.raises(ValueError, match="differ between sub-envs"):
        venv.set_attr("max_episode_steps", [1, 2, 3])
    with pytest.raises(ValueError, match="name must be a public attribute"):
        venv.call("_state")
    with pytest.raises(ValueError, match="name must be a public attribute"):
        venv.get_attr("no_such_attribute")


# ---------------------------------------------------------------------------------------------
# rl-zoo3 (the documented commands), and a CleanRL-style loop on the torch engine


def test_rl_zoo3_train_and_enjoy_as_documented(tmp_path):
    """docs/training.md's rl-zoo3 commands, with a tiny ZOO.yml. rl-zoo3 builds SB3 VecEnvs of
    gym.make single envs, so it reaches the numpy engine only. enjoy imports `requests` (which
    rl-zoo3 does not declare; the docs say to install it)."""
    pytest.importorskip("rl_zoo3")
    import subprocess
    import sys

    (tmp_path / "ZOO.yml").write_text(f"{HOVER_ID}:\n  n_timesteps: 256\n  policy: 'MlpPolicy'\n  n_envs: 2\n"
                                      "  n_steps: 64\n  batch_size: 64\n  n_epochs: 1\n")
    common = ["--algo", "ppo", "--env", HOVER_ID, "--gym-packages", "slungload_gym", "-f", "logs"]
    train = subprocess.run([sys.executable, "-m", "rl_zoo3.train", *common, "-conf", "ZOO.yml", "--num-threads", "1",
                            "--eval-freq", "-1"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert train.returncode == 0, train.stderr[-3000:]
    model = next((tmp_path / "logs" / "ppo").glob("*/slungload_gym-SlungLoad-v1.zip"))
    enjoy = subprocess.run([sys.executable, "-m", "rl_zoo3.enjoy", *common, "-n", "50", "--no-render"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=300)
    assert enjoy.returncode == 0, enjoy.stderr[-3000:]
    assert model.name in enjoy.stdout


def test_cleanrl_style_loop_on_the_torch_engine():
    """A CleanRL-style rollout with tensors end to end (as its Isaac/EnvPool scripts do): a torch
    policy, the torch engine's NEXT_STEP autoreset, episode returns summed by the loop."""
    torch = pytest.importorskip("torch")
    n = 8
    envs = gym.make_vec(HOVER_ID, num_envs=n, vectorization_mode="vector_entry_point", backend="torch",
                        dtype=torch.float32, **SHORT)
    torch.manual_seed(0)
    actor = torch.nn.Sequential(torch.nn.Linear(envs.single_observation_space.shape[0], 32), torch.nn.Tanh(),
                                torch.nn.Linear(32, 3), torch.nn.Tanh())
    obs, _ = envs.reset(seed=0)
    running = torch.zeros(n)
    returns, pending = [], torch.zeros(n, dtype=torch.bool)
    for _ in range(80):
        with torch.no_grad():
            action = actor(obs) + 0.3 * torch.randn(n, 3)
        obs, reward, terminated, truncated, _ = envs.step(action)
        assert obs.dtype == torch.float32 and torch.isfinite(obs).all() and torch.isfinite(reward).all()
        assert (reward[pending] == 0).all()  # NEXT_STEP: the step after an end only resets
        running += reward
        done = terminated | truncated
        returns += running[done].tolist()
        running[done] = 0.0
        pending = done
    assert len(returns) >= n and all(0.0 < r <= SHORT["max_episode_steps"] for r in returns)
    envs.close()


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_sb3_ppo_learns_on_the_native_vector_env(backend, tmp_path):
    """SB3's PPO over the package's VecEnv adapter on each engine (the torch one seen through
    numpy), a short learn, then a save/load round trip that predicts the same actions."""
    pytest.importorskip("stable_baselines3")
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO

    from slungload_baselines.sb3_vec_env import make_sb3_vec_env

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        venv = make_sb3_vec_env(HOVER_ID, 4, backend=backend, **SHORT)
        model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
        model.learn(total_timesteps=256)
        assert model.num_timesteps >= 256
        obs = venv.reset()
        assert obs.dtype == np.float32 and np.isfinite(obs).all()
        model.save(tmp_path / "ppo")
        again = PPO.load(tmp_path / "ppo", device="cpu")
        np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0],
                                      again.predict(obs, deterministic=True)[0])
        venv.close()
    finally:
        torch.set_num_threads(threads)
