"""Regression tests for the hardening defects of issue 24 (each failed on main 8b62a9b)."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from slungload_gym import SlungLoadEnv, SlungLoadVectorEnv, TERMINATION_CODES
from slungload_gym._kernel import project_components


# -- 1. A blown-up step must end as non_finite, never crash or leave P = p --------------------------
def test_projection_of_an_overflowing_cable_vector_is_nan_not_a_collapsed_cable():
    # |d|² overflows (|d| ~ 1e200): rescaling by 1/|d| = 0 used to give d = 0 exactly, finite and
    # off Ω_x (P = p), which crashed the next kick with ZeroDivisionError.
    s = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e200, 0.0, 3e200, 0.0, 0.0, 0.0)
    out = project_components(s, 1.5, 0.1, 1.0)
    assert not np.isfinite(out[6:9]).all()
    # ... while an ordinary state is projected onto |P − p| = L as before.
    s = (0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.3, 0.0, 0.9, 0.0, 0.0, 0.2)
    out = np.array(project_components(s, 1.5, 0.1, 1.0))
    assert np.linalg.norm(out[6:9] - out[0:3]) == pytest.approx(1.0, abs=1e-15)
    assert np.dot(out[9:12] - out[3:6], out[6:9] - out[0:3]) == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("cable_model", ["taut", "hybrid"])
@pytest.mark.parametrize("seed", [8, 23, 28, 29])
def test_coarse_control_period_with_random_kicks_never_crashes(seed, cable_model):
    env = SlungLoadEnv(control_period=1.0, random_impulse_rate=1.0, cable_model=cable_model)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    codes = set()
    for _ in range(60):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.isfinite(obs).all() and np.isfinite(reward) and np.isfinite(env.state).all()
        length = np.linalg.norm(env.state[6:9] - env.state[0:3])
        assert length > 0.5 * env.params.cable_length  # never a collapsed cable (P = p)
        if terminated or truncated:
            codes.add(int(info["termination"]))
            env.reset()
    assert codes  # a 1 s control period under random actions ends episodes


def test_vector_and_single_env_agree_on_the_blown_up_step():
    kwargs = dict(control_period=1.0, random_impulse_rate=1.0)
    env, venv = SlungLoadEnv(**kwargs), SlungLoadVectorEnv(1, autoreset_mode=AutoresetMode.NEXT_STEP, **kwargs)
    env.reset(seed=28)
    venv.reset(seed=28)
    rng = np.random.default_rng(0)
    pending = False
    for _ in range(60):
        action = rng.uniform(-1, 1, 3)
        obs_v, _, te_v, tr_v, info_v = venv.step(action[None])
        if pending:
            obs_s, info_s = env.reset()
            te_s = tr_s = False
        else:
            obs_s, _, te_s, tr_s, info_s = env.step(action)
        assert (bool(te_v[0]), bool(tr_v[0])) == (te_s, tr_s)
        assert info_v["termination"][0] == info_s["termination"]
        np.testing.assert_allclose(obs_v[0], obs_s, rtol=0, atol=1e-9)
        pending = te_s or tr_s


# -- 2. A hybrid cable cannot push: the reported tension is ≥ 0 in every shell -----------------------
def test_hybrid_reset_tension_is_never_negative_and_shells_agree():
    state = np.array([0, 0, .5, 0, 0, 0, 0, 0, 1.4, 0, 0, 0], dtype=float)
    for kwargs in (dict(wind_force=(0, 0, 3)), dict()):
        env = SlungLoadEnv(cable_model="hybrid", **kwargs)
        venv = SlungLoadVectorEnv(1, cable_model="hybrid", **kwargs)
        _, info = env.reset(seed=0, options={"state": state})
        _, info_v = venv.reset(seed=0, options={"state": state[None]})
        assert info["tension"] >= 0.0
        assert info["tension"] == info_v["tension"][0]
    # The taut model reports (6) as it is (negative: the load is blown up against the cable).
    _, info = SlungLoadEnv(wind_force=(0, 0, 3)).reset(seed=0, options={"state": state})
    assert info["tension"] < 0.0


# -- 4. N = 1 vector env = single env in NEXT_STEP with random kicks, across autoresets --------------
def _single_vs_vector_with_kicks(make_vector, to_numpy):
    kwargs = dict(random_impulse_rate=3.0, max_cable_angle=0.3)
    env = SlungLoadEnv(**kwargs)
    venv = make_vector(kwargs)
    obs_s, _ = env.reset(seed=5)
    obs_v, _ = venv.reset(seed=5)
    np.testing.assert_array_equal(to_numpy(obs_v)[0], obs_s)
    rng = np.random.default_rng(1)
    pending, resets = False, 0
    for _ in range(300):
        action = rng.uniform(-1, 1, 3) * 0.6
        obs_v, reward_v, te_v, tr_v, _ = venv.step(action[None])
        if pending:
            obs_s, _ = env.reset()
            resets += 1
            te_s = tr_s = False
        else:
            obs_s, _, te_s, tr_s, _ = env.step(action)
        np.testing.assert_allclose(to_numpy(obs_v)[0], obs_s, rtol=0, atol=1e-9)
        pending = te_s or tr_s
    assert resets >= 3


def test_one_sub_env_next_step_autoreset_draws_like_the_single_env_with_random_kicks():
    _single_vs_vector_with_kicks(lambda kw: SlungLoadVectorEnv(1, autoreset_mode=AutoresetMode.NEXT_STEP, **kw),
                                 np.asarray)


def test_torch_one_sub_env_next_step_autoreset_draws_like_the_single_env_with_random_kicks():
    torch = pytest.importorskip("torch")
    from slungload_gym.torch_env import TorchSlungLoadVectorEnv

    _single_vs_vector_with_kicks(
        lambda kw: TorchSlungLoadVectorEnv(1, autoreset_mode=AutoresetMode.NEXT_STEP, compile=False,
                                           dtype=torch.float64, **kw),
        lambda t: t.numpy())


# -- 5. The torch engine pickles and deep-copies mid-episode, bitwise ---------------------------------
@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_torch_engine_copies_mid_episode_bitwise(how):
    torch = pytest.importorskip("torch")
    from slungload_gym.torch_env import TorchSlungLoadVectorEnv

    env = TorchSlungLoadVectorEnv(3, compile=False, dtype=torch.float64, random_impulse_rate=2.0)
    env.reset(seed=4)
    actions = torch.linspace(-0.5, 0.5, 9, dtype=torch.float32).reshape(3, 3)
    for _ in range(5):
        env.step(actions)
    twin = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    for _ in range(40):  # the random kicks and the autoresets continue identically
        a, b = env.step(actions), twin.step(actions)
        for x, y in zip(a[:4], b[:4]):
            assert torch.equal(x, y)
    assert torch.equal(env.state, twin.state)


# -- 6. A float32 torch engine accepts its own state ----------------------------------------------
@pytest.mark.parametrize("cable_model", ["taut"])  # the hybrid cable needs float64
def test_float32_torch_engine_accepts_its_own_state(cable_model):
    torch = pytest.importorskip("torch")
    from slungload_gym.functional import manifold_tolerance
    from slungload_gym.torch_env import TorchSlungLoadVectorEnv

    env = TorchSlungLoadVectorEnv(4, compile=False, dtype=torch.float32, cable_model=cable_model)
    env.reset(seed=0)
    for _ in range(3):
        env.step(torch.full((4, 3), 0.1))
    state = env.state.clone()
    env.reset(options={"state": state})  # refused with a 1e-9 tolerance (residual 4-6e-8)
    assert torch.equal(env.state, state)
    env.set_state(state)
    # The tolerance follows the dtype: float64 keeps 1e-9, float32 is 1024 epsilons.
    assert manifold_tolerance(torch.float64) == manifold_tolerance(np.float64) == 1e-9
    assert manifold_tolerance(torch.float32) == pytest.approx(1024 * 2.0**-23)
    # A state off Ω_x by more than that is still refused, naming the constraint.
    off = state.double().clone()
    off[:, 8] += 1e-3
    with pytest.raises(ValueError, match="cable length"):
        env.reset(options={"state": off})


# -- 8. The hybrid cable accepts a full-length cable moving radially: it slackens or jerks ------------
def _boundary_state(radial_speed, cable_length):
    # load at rest at the origin, quad straight above at |P − p| = L, relative velocity radial.
    return np.array([0, 0, 0, 0, 0, 0, 0, 0, cable_length, 0, 0, radial_speed], dtype=float)


@pytest.mark.parametrize("shell", ["single", "vector", "torch"])
@pytest.mark.parametrize("restitution", [0.0, 0.5])
def test_hybrid_reset_on_the_sphere_with_radial_velocity(shell, restitution):
    kwargs = dict(cable_model="hybrid", restitution=restitution)
    if shell == "single":
        env = SlungLoadEnv(**kwargs)
    elif shell == "vector":
        env = SlungLoadVectorEnv(1, **kwargs)
    else:
        torch = pytest.importorskip("torch")
        from slungload_gym.torch_env import TorchSlungLoadVectorEnv

        env = TorchSlungLoadVectorEnv(1, compile=False, dtype=torch.float64, **kwargs)
    M, m, L = env.params.quad_mass, env.params.load_mass, env.params.cable_length

    def reset(state):
        _, info = env.reset(seed=0, options={"state": state if shell == "single" else state[None]})
        x = np.asarray(env.state, dtype=float).reshape(-1)
        return x, int(np.asarray(info["cable_taut"]).reshape(-1)[0])

    # Inward: the bodies close, the cable is slack at once and the state is kept as given.
    inward = _boundary_state(-1.0, L)
    x, taut = reset(inward)
    assert taut == 0
    np.testing.assert_array_equal(x, inward)
    # Outward: a jerk at t = 0 (restitution e): momentum kept, radial relative speed -e·w_r.
    outward = _boundary_state(1.0, L)
    x, taut = reset(outward)
    momentum = lambda s: m * s[3:6] + M * s[9:12]
    np.testing.assert_allclose(momentum(x), momentum(outward), rtol=0, atol=1e-12)
    assert np.linalg.norm(x[6:9] - x[0:3]) == pytest.approx(L, abs=1e-12)
    radial = np.dot(x[9:12] - x[3:6], (x[6:9] - x[0:3]) / L)
    assert radial == pytest.approx(-restitution * 1.0, abs=1e-12)
    assert taut == (1 if restitution == 0.0 else 0)  # a rebound leaves the cable slack
    # ... while a length violation is still refused.
    with pytest.raises(ValueError, match="cable length"):
        reset(_boundary_state(1.0, 1.01 * L))


def test_hybrid_inward_boundary_start_is_free_flight():
    # Slack from t = 0: over one period both bodies fly free (exact for constant accelerations).
    env = SlungLoadEnv(cable_model="hybrid")
    M, m, L, g = env.params.quad_mass, env.params.load_mass, env.params.cable_length, env.params.gravity
    state = _boundary_state(-2.0, L)
    env.reset(seed=0, options={"state": state})
    force = np.array([0.0, 0.0, 0.5 * (M + m) * g])
    _, _, terminated, _, info = env.step(env.action_from_force(force))
    dt = env.unwrapped.config.dt if hasattr(env.unwrapped, "config") else env.dt
    assert not terminated and info["cable_taut"] == 0
    x = np.asarray(env.state)
    np.testing.assert_allclose(x[0:3], state[0:3] + state[3:6] * dt - 0.5 * g * dt**2 * np.array([0, 0, 1]),
                               rtol=0, atol=1e-12)
    quad_acc = force / M - g * np.array([0, 0, 1])
    np.testing.assert_allclose(x[6:9], state[6:9] + state[9:12] * dt + 0.5 * quad_acc * dt**2, rtol=0, atol=1e-12)


# -- 3. The hybrid engines agree over up to 1000 steps at e ∈ {0, 0.3, 1} ----------------------------
def _hybrid_engines(restitution, n, torch_too=True, **extra):
    torch = pytest.importorskip("torch") if torch_too else None
    kwargs = dict(cable_model="hybrid", restitution=restitution, **extra)
    venv = SlungLoadVectorEnv(n, max_episode_steps=10**6, **kwargs)
    tenv = None
    if torch_too:
        from slungload_gym.torch_env import TorchSlungLoadVectorEnv

        tenv = TorchSlungLoadVectorEnv(n, max_episode_steps=10**6, compile=False, dtype=torch.float64, **kwargs)
    return venv, tenv, kwargs


@pytest.mark.parametrize("restitution", [0.0, 0.3, 1.0])
def test_hybrid_single_env_equals_every_vector_row_bitwise(restitution):
    # Random actions (the RL regime: many slack phases and jerks), four rows with their own
    # states. Each row locates its events on its own (the root finder stops per row), so a row
    # is bitwise the single env from the same state; on 8b62a9b they drifted 5e-4 apart at e = 1.
    n = 4
    venv, _, kwargs = _hybrid_engines(restitution, n, torch_too=False)
    venv.reset(seed=0)
    start = np.asarray(venv.state).copy()
    singles = [SlungLoadEnv(**kwargs) for _ in range(n)]
    for i, env in enumerate(singles):
        env.reset(seed=0, options={"state": start[i]})
    rng = np.random.default_rng(0)
    hover = singles[0].action_from_force([0.0, 0.0, 15.0])
    alive, jerks = np.ones(n, dtype=bool), 0
    for _ in range(1000):
        actions = hover + rng.uniform(-1.0, 1.0, (n, 3))
        _, _, terminated, _, info = venv.step(actions)
        jerks += int(info["jerks"][alive].sum())
        for i in np.flatnonzero(alive):
            _, _, te, _, _ = singles[i].step(actions[i])
            np.testing.assert_array_equal(np.asarray(singles[i].state), np.asarray(venv.state)[i])
            alive[i] = not (te or terminated[i])
        if not alive.any():
            break
    assert jerks > 5


@pytest.mark.parametrize("restitution, steps", [(0.0, 1000), (0.3, 300), (1.0, 300)])
def test_hybrid_torch_engine_equals_numpy_bitwise_through_jerks_under_control(restitution, steps):
    # The paper's controller with random kicks: jerks throughout, in 8 rows. e = 0 has the fewest
    # (measured 43 by step 300, 159 by 1000) and runs 1000 steps; e = 0.3 and 1 pass the same
    # bound of 100 jerks well within 300 steps (measured 209 and 712; 774 and 1018 by step 1000),
    # and the engines are bitwise equal, so the first jerk they handled differently would show.
    from slungload_gym import split_observation
    from slungload_gym.control import PaperController, PaperGains

    torch = pytest.importorskip("torch")
    venv, tenv, _ = _hybrid_engines(restitution, 8, random_impulse_rate=1.0)
    obs, _ = venv.reset(seed=0)
    tenv.reset(seed=0)
    controller = PaperController(PaperGains(), venv.nominal_params)
    worst, jerks = 0.0, 0
    for _ in range(steps):
        parts = split_observation(np.asarray(obs, dtype=np.float64))
        actions = venv.action_from_force(controller.force(parts["position_error"], parts["velocity_error"],
                                                          parts["cable_direction"], parts["relative_velocity"]))
        obs, _, _, _, info = venv.step(actions)
        tenv.step(torch.as_tensor(actions))
        jerks += int(info["jerks"].sum())
        worst = max(worst, float(np.abs(np.asarray(venv.state) - tenv.state.numpy()).max()))
    assert jerks > 100
    assert worst <= 1e-12, worst  # measured: 0 (bitwise) at every e


@pytest.mark.parametrize("restitution, bound", [(0.0, 1e-12), (0.3, 1e-12), (1.0, 1.0)])
def test_hybrid_torch_engine_under_random_actions_agrees_to_rounding_then_as_documented(restitution, bound):
    # Random actions: torch's vectorised arithmetic differs from numpy's by an ulp now and then;
    # without rebounds the difference stays at rounding (measured 6e-15 / 4e-14 at e = 0 / 0.3),
    # while elastic jerks (e = 1) amplify it (measured 2.3e-3 after 141 steps; README, Hybrid
    # cable). Every episode ends before 1000 steps here (position error).
    torch = pytest.importorskip("torch")
    n = 4
    venv, tenv, _ = _hybrid_engines(restitution, n)
    venv.reset(seed=0)
    tenv.reset(seed=0)
    rng = np.random.default_rng(0)
    hover = venv.action_from_force([0.0, 0.0, 15.0])
    alive = np.ones(n, dtype=bool)
    first_25 = worst = 0.0
    for k in range(1000):
        actions = hover + rng.uniform(-1.0, 1.0, (n, 3))
        _, _, terminated, _, _ = venv.step(actions)
        _, _, terminated_t, _, _ = tenv.step(torch.as_tensor(actions))
        difference = np.abs(np.asarray(venv.state) - tenv.state.numpy())[alive].max(initial=0.0)
        worst = max(worst, difference)
        if k < 25:
            first_25 = worst
        alive &= ~(terminated | terminated_t.numpy())
        if not alive.any():
            break
    assert first_25 <= 1e-13
    assert worst <= bound, worst
