"""The torch team engine: equal to the numpy team vector env (eager and compiled, 1e-12, with
autoresets), and its gradients equal finite differences of the same engine."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import gymnasium as gym  # noqa: E402

import slungload_gym  # noqa: E402,F401

TEAM = "slungload_gym/SlungLoadTeam-v0"
UNEQUAL = dict(num_quads=3, quad_masses=(1.0, 1.4, 1.8), cable_lengths=(0.7, 0.9, 1.2), load_mass=(0.4, 0.8))
CONFIGS = {
    "unequal": UNEQUAL,
    "lag_square": dict(UNEQUAL, attitude_gain=(4.0, 9.0), task="square"),
    "four_wind": dict(num_quads=4, wind_force=(0.3, 0.0, -0.2), quad_wind_force=(0.0, 0.1, 0.0), task="circle",
                      battery_drain_rate=0.05),
}


def pair(options, N, **torch_options):
    numpy_env = gym.make_vec(TEAM, num_envs=N, vectorization_mode="vector_entry_point", max_episode_steps=25,
                             **options).unwrapped
    torch_env = gym.make_vec(TEAM, num_envs=N, vectorization_mode="vector_entry_point", max_episode_steps=25,
                             backend="torch", **torch_options, **options).unwrapped
    return numpy_env, torch_env


def assert_same_rollout(numpy_env, torch_env, steps, seed=2):
    N, n = numpy_env.num_envs, numpy_env.config.num_quads
    o1, i1 = numpy_env.reset(seed=seed)
    o2, i2 = torch_env.reset(seed=seed)
    assert np.max(np.abs(o1 - o2.numpy())) == 0.0
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        a = rng.uniform(-0.4, 0.4, size=(N, n, 3)).astype(np.float32)
        o1, r1, t1, u1, i1 = numpy_env.step(a)
        o2, r2, t2, u2, i2 = torch_env.step(torch.as_tensor(a))
        assert np.max(np.abs(numpy_env.state - torch_env.state.numpy())) <= 1e-12
        assert np.max(np.abs(r1 - r2.numpy())) <= 1e-12
        assert np.array_equal(t1, t2.numpy()) and np.array_equal(u1, u2.numpy())
        for key, value in i1.items():
            assert np.max(np.abs(np.asarray(value, dtype=np.float64) - i2[key].numpy().astype(np.float64)),
                          initial=0.0) <= 1e-12, key


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_eager_torch_equals_numpy(name):
    torch.set_num_threads(1)
    assert_same_rollout(*pair(CONFIGS[name], 6), steps=60)  # 25-step episodes: NEXT_STEP autoresets


# The compiled team engine is compared with numpy once, with kicks and SAME_STEP, in
# tests/test_team_disturbances.py (a cold team compile takes minutes: one graph for the suite).


def _rollout(env, x0, actions):
    """Sum of rewards plus the load's final height, from x0 under the actions (K, N, n, 3)."""
    env.reset(seed=0)
    env.set_state(x0)
    total = 0.0
    for a in actions:
        _, reward, _, _, _ = env.step(a)
        total = total + reward.sum()
    return total + env.state[:, 2].sum()


def test_gradients_match_finite_differences():
    torch.set_num_threads(1)
    env = gym.make_vec(TEAM, num_envs=2, vectorization_mode="vector_entry_point", backend="torch",
                       differentiable=True, **dict(UNEQUAL, load_mass=0.6, attitude_gain=6.0)).unwrapped
    env.reset(seed=1)
    x0 = env.state.detach().clone()
    rng = np.random.default_rng(0)
    actions = torch.tensor(rng.uniform(-0.3, 0.3, size=(8, 2, 3, 3)), dtype=torch.float64, requires_grad=True)
    start = x0.clone().requires_grad_(True)
    loss = _rollout(env, start, actions)
    grad_actions, grad_start = torch.autograd.grad(loss, (actions, start))
    h = 1e-6
    with torch.no_grad():
        for index in [(0, 0, 0, 2), (3, 1, 2, 0), (7, 0, 1, 1)]:
            bump = torch.zeros_like(actions)
            bump[index] = h
            fd = (_rollout(env, x0, actions + bump) - _rollout(env, x0, actions - bump)) / (2 * h)
            assert abs(fd - grad_actions[index]) <= 1e-6 * abs(fd) + 1e-9
        # A tangent direction of the manifold: the whole team translated and sped up together.
        n = 3
        tangent = torch.zeros_like(x0)
        for k, value in enumerate((0.3, -0.2, 0.5)):
            tangent[:, [k] + [6 + 3 * i + k for i in range(n)]] = value
            tangent[:, [3 + k] + [6 + 3 * n + 3 * i + k for i in range(n)]] = 0.5 * value
        fd = (_rollout(env, x0 + h * tangent, actions) - _rollout(env, x0 - h * tangent, actions)) / (2 * h)
        directional = (grad_start * tangent).sum()
        assert abs(fd - directional) <= 1e-6 * abs(fd)
