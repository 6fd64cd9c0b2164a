"""The torch engine: the package's one pure step on torch tensors.

* it equals the numpy vector env (same seeds, states and actions) to 1e-12 in float64, eager
  and compiled, through autoresets in every autoreset mode;
* its gradients (differentiable=True) match central finite differences to 1e-6 relative, with
  respect to actions, the initial state and the physical parameters M, m, L, k̄;
* ``import slungload_gym`` and the numpy envs never import torch.
"""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")

import slungload_gym  # noqa: E402
from slungload_gym import SlungLoadVectorEnv, dynamics  # noqa: E402
from slungload_gym.bodies import flatten  # noqa: E402
from slungload_gym.torch_env import TorchSlungLoadVectorEnv  # noqa: E402

HOVER_ID = next(iter(slungload_gym.ENV_IDS))
TOL = 1e-12
F64 = dict(observation_dtype=np.float64)
VARIANTS = {
    "hover": dict(F64),
    "lag-disturbed": dict(F64, attitude_gain=(2.0, 6.0), load_mass=(0.1, 0.3), battery_drain_rate=0.02,
                          wind_force=(0.3, -0.2, 0.0), quad_wind_force=(0.0, 0.1, 0.0),
                          impulses=[{"time": 0.2, "body": "load", "delta_velocity": (0.6, 0.0, 0.1)},
                                    {"time": 0.5, "body": "quad", "delta_velocity": (0.0, -0.4, 0.0)}],
                          random_impulse_rate=2.0, max_cable_angle=0.6),
    "square": dict(F64, task="square", max_cable_angle=0.35),
    "circle": dict(F64, task="circle", max_cable_angle=0.4),
    "velocity": dict(F64, task="velocity"),
}
CUDA = [pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device"))]


def rollout_pair(numpy_env, torch_env, steps: int, seed: int, n: int, scale: float = 1.0):
    """Step both engines with the same actions; return the largest difference seen and the ends."""
    obs_a, info_a = numpy_env.reset(seed=seed)
    obs_t, info_t = torch_env.reset(seed=seed)
    worst = float(np.abs(obs_a - obs_t.cpu().numpy()).max())
    rng = np.random.default_rng(seed)
    ends = 0
    for k in range(steps):
        action = scale * rng.uniform(-1.0, 1.0, (n, 3))
        obs_a, r_a, te_a, tr_a, info_a = numpy_env.step(action)
        obs_t, r_t, te_t, tr_t, info_t = torch_env.step(torch.as_tensor(action, device=torch_env.device))
        assert isinstance(obs_t, torch.Tensor) and obs_t.device == torch_env.device
        np.testing.assert_array_equal(te_a, te_t.cpu().numpy(), err_msg=f"terminated at step {k}")
        np.testing.assert_array_equal(tr_a, tr_t.cpu().numpy(), err_msg=f"truncated at step {k}")
        worst = max(worst, float(np.abs(obs_a - obs_t.cpu().numpy()).max()),
                    float(np.abs(r_a - r_t.cpu().numpy()).max()),
                    float(np.abs(numpy_env.state - torch_env.state.cpu().numpy()).max()))
        for key, value in info_a.items():
            if key.startswith("_") or key in ("final_obs", "final_info"):
                continue
            got = info_t[key].cpu().numpy()
            assert got.dtype.kind == np.asarray(value).dtype.kind, key
            worst = max(worst, float(np.abs(got.astype(np.float64) - np.asarray(value, dtype=np.float64)).max()))
        if "final_obs" in info_a:
            done = te_a | tr_a
            final_a = np.stack(info_a["final_obs"][done])
            worst = max(worst, float(np.abs(final_a - info_t["final_obs"].cpu().numpy()[done]).max()))
            np.testing.assert_array_equal(info_t["_final_obs"].cpu().numpy(), done)
        if numpy_env.autoreset_mode == gym.vector.AutoresetMode.DISABLED and (te_a | tr_a).any():
            mask = te_a | tr_a
            obs_a, _ = numpy_env.reset(options={"reset_mask": mask})
            obs_t, _ = torch_env.reset(options={"reset_mask": torch.as_tensor(mask)})
            worst = max(worst, float(np.abs(obs_a - obs_t.cpu().numpy()).max()))
        ends += int((te_a | tr_a).sum())
    return worst, ends


@pytest.mark.parametrize("mode", ["same_step", "next_step", "disabled"])
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_torch_eager_equals_numpy_through_autoresets(variant, mode):
    n = 16
    steps = 1000 if (variant, mode) in {("hover", "same_step"), ("lag-disturbed", "same_step")} else 250
    kwargs = dict(VARIANTS[variant], max_episode_steps=60, autoreset_mode=mode)
    worst, ends = rollout_pair(SlungLoadVectorEnv(n, **kwargs), TorchSlungLoadVectorEnv(n, **kwargs), steps, 7, n,
                               scale=0.4)
    assert ends >= n  # autoresets (seeded draws on the host) were exercised
    assert worst <= TOL, worst


def test_torch_compiled_equals_numpy():
    n = 16
    kwargs = dict(VARIANTS["lag-disturbed"], max_episode_steps=40, autoreset_mode="same_step")
    env = TorchSlungLoadVectorEnv(n, compile=True, **kwargs)
    if not env.compiled:
        pytest.skip("no C++ compiler for torch.compile")
    # Fixed shapes: varying reset masks never recompile (a recompile raises here).
    with torch._dynamo.config.patch(error_on_recompile=True):
        worst, ends = rollout_pair(SlungLoadVectorEnv(n, **kwargs), env, 200, 3, n, scale=0.4)
    assert ends >= n and worst <= TOL, worst


# The compiled env of the next test and of test_set_episode_params_survive_autoresets_of_other_rows:
# one variant and N, so that they share a graph (the step after a reset, parameters as the engine's
# table), compiled once in the suite (inductor's on-disk cache serves the second: a cold compile
# takes 30-60 s).
LOAD_RANGE_N, LOAD_RANGE = 64, dict(load_mass=(0.1, 0.3))


def test_a_compile_prints_one_line_and_later_steps_print_nothing(capfd, monkeypatch):
    # A cold compile takes 30-60 s: the first call of each compiled kernel says so on stderr,
    # in one line, and then steps silently (the compiled function itself replaces the notice).
    # (A process compiles each model variant once: a fresh table of them makes this env's the first.)
    from slungload_gym import torch_program

    monkeypatch.setattr(torch_program, "PROGRAMS", {})
    env = TorchSlungLoadVectorEnv(LOAD_RANGE_N, compile=True, **LOAD_RANGE)
    if not env.compiled:
        pytest.skip("no C++ compiler for torch.compile")
    env.reset(seed=0)
    capfd.readouterr()
    env.step(torch.zeros(LOAD_RANGE_N, 3))
    lines = capfd.readouterr().err.splitlines()
    notices = [line for line in lines if line.startswith("slungload_gym: compiling the torch step")]
    assert len(notices) == 1 and " done in " in notices[0], lines
    env.step(torch.zeros(LOAD_RANGE_N, 3))
    assert "compiling" not in capfd.readouterr().err


def test_make_vec_backend_torch_and_errors():
    env = gym.make_vec(HOVER_ID, num_envs=4, vectorization_mode="vector_entry_point", backend="torch",
                       device="cpu", dtype=torch.float32)
    assert isinstance(env.unwrapped, TorchSlungLoadVectorEnv)
    obs, info = env.reset(seed=0)
    assert obs.shape == (4, 12) and obs.dtype == torch.float32 and info["termination"].dtype == torch.int64
    obs, reward, terminated, truncated, info = env.step(torch.zeros(4, 3))
    assert reward.dtype == torch.float32 and terminated.dtype == torch.bool
    assert all(isinstance(v, torch.Tensor) for v in info.values())
    with pytest.raises(ValueError, match="backend"):
        gym.make_vec(HOVER_ID, num_envs=2, vectorization_mode="vector_entry_point", backend="jax")
    with pytest.raises(ValueError, match="device"):
        gym.make_vec(HOVER_ID, num_envs=2, vectorization_mode="vector_entry_point", device="cuda")
    with pytest.raises(ValueError, match="dtype"):
        TorchSlungLoadVectorEnv(2, dtype=torch.int32)
    env = TorchSlungLoadVectorEnv(2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        env.step(torch.full((2, 3), float("nan")))
    with pytest.raises(ValueError, match="shape"):
        env.step(torch.zeros(3, 3))


def test_state_is_readable_and_settable_as_a_tensor():
    env = TorchSlungLoadVectorEnv(3, attitude_gain=3.0)
    env.reset(seed=0)
    x = torch.as_tensor(np.tile(dynamics.hover_state((0.0, 0.0, 0.5), augmented=True), (3, 1)))
    env.state = x
    assert torch.equal(env.state, x)
    obs, _ = env.reset(options={"state": x.numpy()})
    assert torch.equal(env.state, x) and float(obs[:, :6].abs().max()) < 1e-6 and torch.all(obs[:, 8] == 1.0)
    with pytest.raises(ValueError, match="cable length"):
        env.state = x + 0.1 * torch.eye(15, dtype=x.dtype)[6]


def test_rollouts_are_graph_free_unless_differentiable():
    env = TorchSlungLoadVectorEnv(2)
    env.reset(seed=0)
    action = torch.zeros(2, 3, requires_grad=True)
    obs, reward, *_ = env.step(action)
    assert not obs.requires_grad and not reward.requires_grad
    env = TorchSlungLoadVectorEnv(2, differentiable=True)
    env.reset(seed=0)
    obs, reward, *_ = env.step(action)
    assert obs.requires_grad and reward.requires_grad


@pytest.mark.parametrize("compile", [False, True])
def test_set_episode_params_survive_autoresets_of_other_rows(compile):
    """Rows that do not reset keep the load mass set on them (the engine keeps its parameter
    table between autoresets: a stale table would put back the previous draws); reset rows draw
    from the range; the info reports the mass that the physics uses."""
    n = LOAD_RANGE_N
    env = TorchSlungLoadVectorEnv(n, compile=compile, **LOAD_RANGE)
    env.reset(seed=3)
    set_mass = torch.full((n,), 0.5, dtype=torch.float64)  # outside the range: never drawn
    env.set_episode_params(load_mass=set_mass)
    rng = np.random.default_rng(3)
    ever_reset = torch.zeros(n, dtype=torch.bool)
    for _ in range(60):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1.0, 1.0, (n, 3)))
        kept = ~ever_reset  # NEXT_STEP: a row that ended at an earlier step has reset by now
        assert torch.equal(info["load_mass"][kept], set_mass[kept])
        assert torch.equal(info["load_mass"], env.load_mass)
        drawn = info["load_mass"][ever_reset]
        assert bool(((drawn >= 0.1) & (drawn <= 0.3)).all())
        ever_reset |= terminated | truncated
    assert 0 < int(ever_reset.sum()) < n


# --- gradients against central finite differences ------------------------------------------------

H, N = 15, 3


def loss_of(actions, x0=None, quad_mass=None, load_mass=None, cable_length=None, attitude_gain=None):
    """Sum of rewards and of a quadratic in the observations over H steps from a fixed start."""
    env = TorchSlungLoadVectorEnv(N, differentiable=True, attitude_gain=3.0, wind_force=(0.2, 0.0, 0.0),
                                  max_episode_steps=1000, **F64)
    env.reset(seed=5)
    if x0 is not None:
        env.set_state(x0)
    env.set_episode_params(quad_mass=quad_mass, load_mass=load_mass, cable_length=cable_length,
                           attitude_gain=attitude_gain)
    total = torch.zeros((), dtype=torch.float64)
    for k in range(H):
        obs, reward, terminated, truncated, _ = env.step(actions[k])
        assert not terminated.any() and not truncated.any()
        total = total + reward.sum() + 0.1 * (obs[:, 0:6] ** 2).sum()
    return total


def start_state():
    env = TorchSlungLoadVectorEnv(N, attitude_gain=3.0, **F64)
    env.reset(seed=5)
    return env.state.detach().clone()


def directional_check(function, point, direction, eps=1e-4):
    """(autograd's directional derivative, central differences with one Richardson step: O(eps⁴))."""
    point = point.detach().clone().requires_grad_(True)
    value = function(point)
    (grad,) = torch.autograd.grad(value, point)
    analytic = float((grad * direction).sum())

    def central(h):
        return (float(function(point.detach() + h * direction)) - float(function(point.detach() - h * direction))) / (2 * h)

    numeric = (4.0 * central(eps / 2) - central(eps)) / 3.0
    return analytic, numeric


def assert_close(analytic, numeric, rtol=1e-6):
    assert abs(analytic - numeric) <= rtol * max(abs(analytic), abs(numeric), 1e-3), (analytic, numeric)


def test_gradients_match_finite_differences_for_actions_and_the_initial_state():
    rng = np.random.default_rng(0)
    actions = torch.as_tensor(rng.uniform(-0.4, 0.4, (H, N, 3)))
    direction = torch.as_tensor(rng.normal(size=(H, N, 3)))
    assert_close(*directional_check(lambda a: loss_of(a), actions, direction))
    # Initial state, along a direction tangent to Ω_x: translate both bodies, add a common velocity,
    # and tilt the thrust direction r (renormalised by the projection).
    x0 = start_state()
    tangent = torch.zeros_like(x0)
    shift, speed = torch.as_tensor(rng.normal(size=(N, 3))), torch.as_tensor(rng.normal(size=(N, 3)))
    tangent[:, 0:3] = tangent[:, 6:9] = shift
    tangent[:, 3:6] = tangent[:, 9:12] = speed
    analytic, numeric = directional_check(lambda x: loss_of(actions, x0=x), x0, tangent)
    assert_close(analytic, numeric)


@pytest.mark.parametrize("name, value, shape", [("quad_mass", 1.442, ()), ("load_mass", 0.145, (N,)),
                                                 ("cable_length", 0.9, ()), ("attitude_gain", 3.0, (N,))])
def test_gradients_match_finite_differences_for_physical_parameters(name, value, shape):
    rng = np.random.default_rng(1)
    actions = torch.as_tensor(rng.uniform(-0.4, 0.4, (H, N, 3)))
    point = torch.full(shape, value, dtype=torch.float64)
    direction = torch.as_tensor(rng.uniform(0.5, 1.5, shape)) * value
    analytic, numeric = directional_check(lambda p: loss_of(actions, **{name: p}), point, direction)
    assert abs(analytic) > 1e-6  # the parameter matters
    assert_close(analytic, numeric)


def test_gradients_stop_at_autoreset():
    env = TorchSlungLoadVectorEnv(2, differentiable=True, max_episode_steps=3, autoreset_mode="same_step")
    env.reset(seed=0)
    action = torch.full((2, 3), 0.1, dtype=torch.float64, requires_grad=True)
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(action)
    assert truncated.all()
    # The final observation depends on the actions; the next episodes' first observation does not.
    (final_grad,) = torch.autograd.grad(info["final_obs"].sum(), action, retain_graph=True)
    assert float(final_grad.abs().max()) > 0.0
    (fresh_grad,) = torch.autograd.grad(obs.sum(), action, allow_unused=True)
    assert fresh_grad is None or float(fresh_grad.abs().max()) == 0.0


# --- torch stays optional ----------------------------------------------------------------------------

def test_import_and_numpy_envs_never_import_torch():
    code = ("import sys, gymnasium as gym, numpy as np, slungload_gym\n"
            "env = gym.make(next(iter(slungload_gym.ENV_IDS))); env.reset(seed=0); env.step(np.zeros(3))\n"
            "v = gym.make_vec(next(iter(slungload_gym.ENV_IDS)), num_envs=4, vectorization_mode='vector_entry_point')\n"
            "v.reset(seed=0); v.step(np.zeros((4, 3)))\n"
            "assert 'torch' not in sys.modules, 'torch was imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


@pytest.mark.parametrize("device", CUDA)
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_cuda_equals_numpy(device, dtype):
    n = 64
    kwargs = dict(VARIANTS["lag-disturbed"], max_episode_steps=40, autoreset_mode="same_step")
    worst, ends = rollout_pair(SlungLoadVectorEnv(n, **kwargs),
                               TorchSlungLoadVectorEnv(n, device=device, dtype=dtype, **kwargs), 200, 1, n, scale=0.4)
    assert worst <= (TOL if dtype == torch.float64 else 2e-3), worst


def test_sb3_adapter_runs_on_the_compiled_torch_engine_like_on_numpy():
    pytest.importorskip("stable_baselines3")
    from slungload_baselines.sb3_vec_env import make_sb3_vec_env

    n = 8
    numpy_adapter = make_sb3_vec_env(HOVER_ID, n, max_episode_steps=25, observation_dtype=np.float64)
    torch_adapter = make_sb3_vec_env(HOVER_ID, n, max_episode_steps=25, observation_dtype=np.float64,
                                     backend="torch", compile=False)
    numpy_adapter.seed(2)
    torch_adapter.seed(2)
    np.testing.assert_allclose(numpy_adapter.reset(), torch_adapter.reset(), atol=TOL, rtol=0)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(60):
        actions = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        obs_a, rew_a, done_a, info_a = numpy_adapter.step(actions)
        obs_b, rew_b, done_b, info_b = torch_adapter.step(actions)
        assert isinstance(obs_b, np.ndarray)
        np.testing.assert_allclose(obs_a, obs_b, atol=TOL, rtol=0)
        np.testing.assert_allclose(rew_a, rew_b, atol=1e-6)
        np.testing.assert_array_equal(done_a, done_b)
        for i in np.flatnonzero(done_a):
            ended += 1
            np.testing.assert_allclose(info_a[i]["terminal_observation"], info_b[i]["terminal_observation"],
                                       atol=TOL, rtol=0)
            assert info_a[i].keys() == info_b[i].keys()
            assert info_a[i]["termination"] == info_b[i]["termination"]
            assert info_a[i]["TimeLimit.truncated"] == info_b[i]["TimeLimit.truncated"]
            np.testing.assert_allclose(info_a[i]["reward_position"], info_b[i]["reward_position"], atol=TOL, rtol=0)
        reset_a, reset_b = numpy_adapter.reset_infos, torch_adapter.reset_infos
        assert [row.keys() for row in reset_a] == [row.keys() for row in reset_b]
        np.testing.assert_allclose([row["tension"] for row in reset_a], [row["tension"] for row in reset_b],
                                   atol=TOL, rtol=0)
    assert ended >= n


def test_numpy_view_converts_graph_tensors_and_shares_masks():
    """NumpyView: tensors with a graph are detached, each tensor is converted once (the `_key`
    masks share one array) and the constant stride-0 rows are read-only."""
    from slungload_gym.torch_env import NumpyView

    env = NumpyView(gym.make_vec(HOVER_ID, num_envs=3, vectorization_mode="vector_entry_point", backend="torch",
                                 differentiable=True, autoreset_mode="same_step"))
    env.reset(seed=0)
    actions = torch.zeros((3, 3), dtype=torch.float64, requires_grad=True)
    assert env.env.step(actions)[1].requires_grad  # what NumpyView gets below has a graph
    obs, reward, terminated, truncated, info = env.step(actions)
    assert isinstance(obs, np.ndarray) and obs.shape == (3, 12) and reward.dtype == np.float64
    assert all(isinstance(value, np.ndarray) for value in info.values())
    assert info["_tension"] is info["_termination"]
    assert not info["reward_alive"].flags.writeable
    np.testing.assert_array_equal(info["reward_alive"], 1.0)
    env.close()


@pytest.mark.parametrize("attitude_gain", [None, 3.0])
def test_closed_loop_jacobian_by_autograd_matches_finite_differences(attitude_gain):
    from slungload_gym.analysis import closed_loop_jacobian
    from slungload_gym.dynamics import SlungLoadParams

    for params in (SlungLoadParams(), SlungLoadParams(quad_mass=2.0, load_mass=0.5, cable_length=1.3)):
        fd = closed_loop_jacobian(params, attitude_gain=attitude_gain)
        ad = closed_loop_jacobian(params, attitude_gain=attitude_gain, method="autograd")
        np.testing.assert_allclose(ad, fd, atol=1e-9, rtol=0)
        # the eigenvalues (decay rates) agree too
        ev_ad, ev_fd = np.linalg.eigvals(ad), np.linalg.eigvals(fd)
        assert np.abs(ev_ad[:, None] - ev_fd[None, :]).min(axis=1).max() < 1e-7
    with pytest.raises(ValueError, match="method"):
        closed_loop_jacobian(method="spline")


def test_compile_without_a_cpp_compiler_warns_and_runs_eager(monkeypatch):
    import slungload_gym.torch_program as torch_program

    monkeypatch.setattr(torch_program.shutil, "which", lambda name: None)
    with pytest.warns(RuntimeWarning, match="C\\+\\+ compiler"):
        env = TorchSlungLoadVectorEnv(2, compile=True)
    assert not env.compiled
    env.reset(seed=0)
    env.step(torch.zeros(2, 3))


def test_torch_engine_renders_sub_env_zero():
    pytest.importorskip("pygame")
    env = TorchSlungLoadVectorEnv(2, render_mode="rgb_array", attitude_gain=3.0)
    env.reset(seed=0)
    env.step(torch.zeros(2, 3))
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


def test_detach_cuts_the_graph_in_place_and_leaves_make_fresh_grad_leaves():
    env = TorchSlungLoadVectorEnv(4, differentiable=True, dtype=torch.float64)
    env.reset(seed=0)
    actions = torch.zeros(4, 3, requires_grad=True)
    obs, *_ = env.step(actions)
    assert obs.grad_fn is not None and env.state.grad_fn is not None
    before = env.state.detach().clone()
    out = env.detach()
    assert out is env.observation and out.grad_fn is None and not out.requires_grad
    assert all(c.grad_fn is None for c in flatten(env.episode_state.x))
    torch.testing.assert_close(env.state, before, rtol=0, atol=0)  # nothing moved
    env.step(actions)
    out = env.detach(leaves=True)
    assert out.is_leaf and out.requires_grad
    assert all(c.is_leaf and c.requires_grad for c in flatten(env.episode_state.x))
    # A window from the leaves: the gradient reaches the window's initial state.
    x0 = flatten(env.episode_state.x)
    obs, reward, *_ = env.step(torch.zeros(4, 3))
    reward.sum().backward()
    assert x0[0].grad is not None and torch.isfinite(x0[0].grad).all()
