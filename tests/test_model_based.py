"""The model-based baselines (issue 23): LQR/LQI and linear MPC on the package's hover model.

Every assertion is checked against something computed independently of the code under test:
hand-derived physics (E4's p̈ = gθ, Lθ̈ = u_x/M − w²Lθ), one nonlinear RK4 step of the package,
the backward Riccati recursion, the nonlinear env itself.
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import slungload_gym  # noqa: F401
from slungload_baselines.linear_model import flat_reference_maps, hover_linearization
from slungload_baselines.lqr import (LQRPolicy, ModelBasedWeights, dlqr, finite_horizon_gains, load_weights,
                                     riccati_residual)
from slungload_baselines.mpc import CondensedMPC, MPCPolicy
from slungload_gym import dynamics
from slungload_gym.dynamics import SlungLoadParams

PARAMS = SlungLoadParams()
LAG_GAIN = 2.28  # about the hover-lag scenario's k̄ (1.15 × 1.98)
ROOT = Path(__file__).resolve().parents[1]


def _models():
    return [hover_linearization(PARAMS), hover_linearization(PARAMS, attitude_gain=LAG_GAIN)]


def test_linear_model_matches_hand_derived_physics_and_one_nonlinear_step():
    model = hover_linearization(PARAMS)
    M, m, L, g = PARAMS.M, PARAMS.m, PARAMS.L, PARAMS.g
    w2 = g / L * (M + m) / M
    # E4: p̈_x = gθ, θ̈ = u_x/(ML) − w²θ; vertical v̇_z = δu_z/(M + m).
    assert model.a[3, 7] == pytest.approx(g, rel=1e-9) and model.a[9, 7] == pytest.approx(-w2, rel=1e-9)
    assert model.b[9, 0] == pytest.approx(1 / (M * L), rel=1e-9) and model.b[5, 2] == pytest.approx(1 / (M + m), rel=1e-9)
    # The ZOH model predicts one env period of the nonlinear RK4 step to second order in the kick.
    rng = np.random.default_rng(0)
    z0, du = 1e-4 * rng.standard_normal(10), 1e-3 * rng.standard_normal(3)
    x1 = dynamics.integrate(dynamics.z_to_x(z0, PARAMS), du + [0, 0, PARAMS.hover_force], model.dt, PARAMS)
    predicted = model.ad @ z0 + model.bd @ du
    assert np.max(np.abs(dynamics.x_to_z(x1, PARAMS) - predicted)) < 1e-8 * 1e2


def test_flat_inversion_gives_the_hand_derived_feedforward():
    model = hover_linearization(PARAMS)
    z_maps, u_maps = flat_reference_maps(model.a, model.b, order=4)
    M, m, L, g = PARAMS.M, PARAMS.m, PARAMS.L, PARAMS.g
    assert z_maps[2][7, 0] == pytest.approx(1 / g, rel=1e-9)  # θ = p̈_x/g
    assert u_maps[2][0, 0] == pytest.approx(M + m, rel=1e-9)  # u_x = (M+m)p̈_x + (ML/g)p⁽⁴⁾_x
    assert u_maps[4][0, 0] == pytest.approx(M * L / g, rel=1e-9)


@pytest.mark.parametrize("model", _models(), ids=["instant", "lag"])
def test_lqr_gain_solves_the_riccati_equation_and_is_the_recursions_limit(model):
    weights = load_weights()
    a, b = model.augmented()
    q, r = weights.q_matrix(model), weights.r_matrix()
    gain, p = dlqr(a, b, q, r)
    assert np.max(np.abs(riccati_residual(a, b, q, r, p))) < 1e-9
    # Independent: the backward recursion from P_f = Q converges to the same gain.
    assert np.max(np.abs(finite_horizon_gains(a, b, q, r, q, 4000)[0] - gain)) < 1e-7 * np.max(np.abs(gain))
    assert np.max(np.abs(np.linalg.eigvals(a - b @ gain))) < 1.0


def _slowest_mode(closed: np.ndarray, rows: list[int]) -> tuple[complex, np.ndarray, np.ndarray]:
    """(λ, right vector, left row wᴴ) of the slowest eigenvalue of the block ``rows`` (the chains
    decouple; the x and y chains share eigenvalues, so each is taken on its own block)."""
    others = [i for i in range(len(closed)) if i not in rows]
    assert np.max(np.abs(closed[np.ix_(rows, others)])) < 1e-12 and np.max(np.abs(closed[np.ix_(others, rows)])) < 1e-12
    lam, vectors = np.linalg.eig(closed[np.ix_(rows, rows)])
    slow = int(np.argmax(np.abs(lam)))
    right, left = np.zeros(len(closed), complex), np.zeros(len(closed), complex)
    right[rows], left[rows] = vectors[:, slow], np.linalg.inv(vectors)[slow]  # wᴴv = 1, wᴴ(other modes) = 0
    return lam[slow], right, left


@pytest.mark.parametrize("lag", [False, True], ids=["instant", "lag"])
@pytest.mark.parametrize("chain", ["z", "x"])
def test_slowest_closed_loop_decay_matches_the_nonlinear_env(lag, chain):
    """The slowest mode of the LQR loop (the z chain's, with the integral) and the slowest of the
    horizontal x chain (pendulum, nonlinear in the env): a 1 cm / 0.01 rad kick along the mode, the
    decay of its modal coordinate wᴴs in the nonlinear env against −ln|λ|/dt."""
    kwargs = {"attitude_gain": LAG_GAIN} if lag else {}
    env = gym.make("slungload_gym/SlungLoad-v1", observation_dtype=np.float64, **kwargs)
    policy = LQRPolicy.from_env(env)
    closed = policy.a_aug - policy.b_aug @ policy.gain
    assert np.max(np.abs(np.linalg.eigvals(closed))) < 1.0
    n_z = policy.model.n_z
    rows = {"z": [2, 5, n_z], "x": [0, 3, 7, 9] + ([11] if lag else [])}[chain]
    lam, right, left = _slowest_mode(closed, rows)
    if chain == "z":  # it is the slowest of the whole loop
        assert abs(lam) == pytest.approx(np.max(np.abs(np.linalg.eigvals(closed))), rel=1e-12)
    kick = np.real(right)
    kick *= 0.01 / np.max(np.abs(kick[:n_z]))
    x0 = dynamics.z_to_x(kick[:n_z] + np.r_[0.0, 0.0, 0.5, np.zeros(n_z - 3)], PARAMS)
    obs, _ = env.reset(seed=0, options={"state": x0})
    state = np.r_[kick[n_z:], 0.0][None]
    steps = {"z": 400, "x": 150}[chain]
    coefficient = []
    for _ in range(steps):
        coefficient.append(abs(left @ policy.error_state(np.asarray(obs)[None], state)[0]))
        action, state = policy.predict(obs, state)
        obs, _, terminated, _, _ = env.step(action)
        assert not terminated
    window = slice(steps // 10, steps)
    times = np.arange(steps)[window] * env.unwrapped.dt
    measured = -np.polyfit(times, np.log(coefficient)[window], 1)[0]
    assert measured == pytest.approx(-math.log(abs(lam)) / env.unwrapped.dt, rel=0.05)


def test_lqi_removes_the_steady_error_of_an_unknown_mass_and_p_only_does_not():
    env = gym.make("slungload_gym/SlungLoad-v1", load_mass=0.25, nominal_params=PARAMS, observation_dtype=np.float64)
    start = dynamics.hover_state((0.0, 0.0, 0.5), SlungLoadParams(load_mass=0.25))
    with_integral = LQRPolicy.from_env(env)
    parts = LQRPolicy.env_parts(env, None, None)
    parts["model"] = hover_linearization(PARAMS, env.unwrapped.dt, integral_axes=())
    proportional = LQRPolicy(**parts)
    errors = {}
    for name, policy in (("lqi", with_integral), ("lqr", proportional)):
        obs, _ = env.reset(seed=1, options={"state": start})
        state, trace = None, []
        for _ in range(1500):
            action, state = policy.predict(obs, state)
            assert np.all(np.abs(action) < 1.0)  # inside the force box: within authority
            obs, _, terminated, _, _ = env.step(action)
            assert not terminated
            trace.append(obs[2])
        errors[name] = np.abs(trace[-50:])
    assert np.max(errors["lqi"]) < 1e-3
    # Without the integral the weight error g(m − m̂) sits on the position gain: a visible sag.
    assert np.min(errors["lqr"]) > 5e-3


def test_policy_is_batched_deterministic_and_refuses_bad_input():
    env = gym.make("slungload_gym/SlungLoad-v1")
    policy = LQRPolicy.from_env(env)
    rng = np.random.default_rng(3)
    obs = np.stack([env.reset(seed=int(s))[0] for s in rng.integers(0, 1000, 5)])
    state = rng.normal(size=(5, 2))
    batch, next_state = policy.predict(obs, state)
    rows = [policy.predict(o, s[None]) for o, s in zip(obs, state)]
    assert np.array_equal(batch, np.stack([r[0] for r in rows]))
    assert np.array_equal(next_state, np.concatenate([r[1] for r in rows]))
    assert np.array_equal(policy.predict(obs, state)[0], batch) and batch.dtype == np.float32
    with pytest.raises(ValueError, match="observation"):
        policy.predict(obs[:, :5])
    with pytest.raises(ValueError, match="NaN"):
        policy.predict(np.full(12, np.nan))
    with pytest.raises(ValueError, match="state"):
        policy.predict(obs, np.zeros((5, 7)))
    with pytest.raises(ValueError, match="effort"):
        ModelBasedWeights(effort=0.0)
    with pytest.raises(ValueError, match="horizon"):
        ModelBasedWeights(horizon=0)
    with pytest.raises(ValueError, match="attitude_gain"):
        hover_linearization(PARAMS, attitude_gain=-1.0)


def test_importing_the_package_imports_neither_osqp_nor_torch():
    code = ("import sys, slungload_gym; bad = [m for m in ('osqp', 'torch') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


# --- MPC ---------------------------------------------------------------------------------------

needs_osqp = pytest.mark.skipif(importlib.util.find_spec("osqp") is None, reason="the mpc extra (osqp)")
TIGHT = {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 100000}


@needs_osqp
def test_mpc_with_inactive_constraints_equals_finite_horizon_lqr():
    model = hover_linearization(PARAMS)
    weights = load_weights()
    a, b = model.augmented()
    q, r = weights.q_matrix(model), weights.r_matrix()
    horizon = 30
    wide = np.full(3, 1e6)
    qp = CondensedMPC(a, b, q, r, q, horizon, -wide, wide, (6, 7), 1e6, TIGHT)  # P_f = Q: not the DARE
    gains = finite_horizon_gains(a, b, q, r, q, horizon)
    rng = np.random.default_rng(7)
    for trial in range(5):
        s0 = 0.05 * rng.standard_normal(a.shape[0])
        free = qp.free_response(s0[None], None)
        g = qp.gradient(free, None, None)
        low, high = qp.bounds(free)
        solution, status = qp.solve_qp(trial, g[0], low[0], high[0])
        assert status == "solved"
        s, expected = s0, []
        for k in range(horizon):  # u_k = −K_k s_k along the recursion's own trajectory
            u = -gains[k] @ s
            expected.append(u)
            s = a @ s + b @ u
        assert np.max(np.abs(solution - np.concatenate(expected))) < 1e-6


@needs_osqp
def test_mpc_never_violates_its_constraints_from_random_states():
    """300 random states here; ``python benchmarks/mpc_solve.py --constraints 10000`` runs 10 000."""
    env = gym.make("slungload_gym/SlungLoad-v1")
    policy = MPCPolicy.from_env(env)
    qp = policy.qp
    rng = np.random.default_rng(11)
    active = 0
    for i in range(300):
        s0 = np.zeros(policy.qp.n)
        s0[0:3] = rng.uniform(-3, 3, 3)
        s0[3:6] = rng.uniform(-2, 2, 3)
        s0[6:8] = rng.uniform(-0.5, 0.5, 2)
        s0[8:10] = rng.uniform(-2, 2, 2)
        free = qp.free_response(s0[None], None)
        g = qp.gradient(free, None, None)
        low, high = qp.bounds(free)
        unconstrained = qp.unconstrained(g)
        active += int(not qp.feasible(unconstrained, low, high)[0])
        solution, status = qp.solve_qp(0, g[0], low[0], high[0])
        assert solution is not None, status
        values = qp.constraint_matrix @ solution
        tol = qp.settings["eps_abs"] + qp.settings["eps_rel"] * np.max(np.abs(values))
        assert np.all(values >= low[0] - 10 * tol) and np.all(values <= high[0] + 10 * tol)
    assert active > 100  # the constraints were active in a good share of the states


@needs_osqp
def test_mpc_unconstrained_move_is_the_lqr_move():
    env = gym.make("slungload_gym/SlungLoad-v1")
    lqr, mpc = LQRPolicy.from_env(env), MPCPolicy.from_env(env, always_solve=False)
    obs = np.stack([env.reset(seed=10_000 + s)[0] for s in range(4)]) * np.array([0.1] * 6 + [1] * 6)
    obs[:, 6:9] = [0.0, 0.0, 1.0]
    assert np.allclose(mpc.predict(obs)[0], lqr.predict(obs)[0], atol=1e-9)
    assert mpc.qp_solves == 0


# --- stored evaluation -------------------------------------------------------------------------

STORED = ROOT / "baselines" / "checkpoints" / "suite_results.json"


@pytest.mark.parametrize("kind", ["lqr", pytest.param("mpc", marks=needs_osqp)])
def test_ten_episodes_reproduce_the_stored_suite_values(kind):
    from slungload_baselines.evaluate import evaluate_scenario_batched, load_policy
    from slungload_baselines.suite import get_scenario

    stored = json.loads(STORED.read_text())["episode_metrics"]
    if kind not in stored:
        pytest.fail(f"{kind} has no stored suite values; run python -m slungload_train.ship --model-based --tables")
    for name in ("hover-lag", "unknown-mass"):
        scenario = get_scenario(name)
        seeds = scenario.seeds[:10]
        results = evaluate_scenario_batched(load_policy(kind), scenario, seeds=seeds)
        for key in ("rmse", "final_error", "episode_return"):
            got = np.array([getattr(m, key) for _, m in results])
            assert got == pytest.approx(np.array(stored[kind][name][key][:10]), rel=1e-5, abs=1e-9), (name, key)


def test_cli_evaluates_lqr_and_mpc_as_documented(tmp_path, capsys):
    """docs/results.md's `slungload evaluate --policy lqr,mpc --suite hover-lag` (2 episodes here)."""
    pytest.importorskip("osqp")
    from slungload_gym.cli import main

    code = main(["evaluate", "--policy", "lqr,mpc", "--suite", "hover-lag", "--episodes", "2",
                 "--out", str(tmp_path / "out")])
    assert code == 0
    printed = capsys.readouterr().out
    assert "lqr" in printed and "mpc" in printed
    written = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert written, "evaluate wrote nothing"
