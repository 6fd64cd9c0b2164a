"""The team's disturbances (issue 22): scheduled impulses and random kicks on the load or one
quadrotor, wind on every quadrotor, and SAME_STEP autoreset on the torch team engine.

Physics: a kick changes the total momentum by exactly the kicked body's mass times Δv and
leaves the centre of mass where it was, every cable at its length with a tangent relative
velocity; the velocity change is the mass-weighted projection of the jump onto the tangent
space. A team of one kicks and draws what ``SlungLoad-v1`` does; the numpy and torch engines
agree; wind on quadrotor i acts on quadrotor i."""

from __future__ import annotations

import numpy as np
import pytest

import gymnasium as gym

import slungload_gym  # noqa: F401  (registers the ids)
from slungload_gym import PaperController
from slungload_gym.bodies import Physics
from slungload_gym.control import controller_force
from slungload_gym.team import model

TEAM = "slungload_gym/SlungLoadTeam-v0"
MASSES = {2: (1.0, 1.7), 3: (1.0, 1.4, 1.8), 4: (1.1, 0.9, 1.5, 1.3)}
LENGTHS = {2: (0.8, 1.1), 3: (0.7, 0.9, 1.2), 4: (0.9, 0.7, 1.0, 1.2)}
LOAD = 0.6


def unequal(n, **options):
    return {"num_quads": n, "quad_masses": MASSES[n], "cable_lengths": LENGTHS[n], "load_mass": LOAD, **options}


def hover_actions(cfg, rng, scale=0.1):
    forces = np.array([(0.0, 0.0, F) for F in cfg.hover_forces])
    return np.clip(cfg.action_from_force(forces) + scale * rng.normal(size=forces.shape), -1.0, 1.0)


def split(x, n):
    """(p, v, P (n, 3), V (n, 3)) of a flat state."""
    return x[0:3], x[3:6], x[6:6 + 3 * n].reshape(n, 3), x[6 + 3 * n:6 + 6 * n].reshape(n, 3)


def momentum(x, masses, m):
    _, v, _, V = split(x, len(masses))
    return m * v + np.asarray(masses) @ V


def centre_of_mass(x, masses, m):
    p, _, P, _ = split(x, len(masses))
    return (m * p + np.asarray(masses) @ P) / (m + sum(masses))


def assert_on_manifold(x, lengths, tol=1e-12):
    p, v, P, V = split(x, len(lengths))
    d, w = P - p, V - v
    assert np.max(np.abs(np.linalg.norm(d, axis=1) - np.asarray(lengths))) <= tol
    assert np.max(np.abs(np.sum(d * w, axis=1))) <= tol


# -- scheduled impulses ---------------------------------------------------------------------------
def velocities(x, n):
    """The load's and the quadrotors' velocities, (n + 1, 3)."""
    _, v, _, V = split(x, n)
    return np.vstack([v, V])


@pytest.mark.parametrize("n", [2, 3, 4])
def test_scheduled_kick_jumps_the_momentum_by_the_kicked_mass_times_dv(n):
    """Each period from the kicked env's state, once with the schedule and once without
    (hover task, no battery: the period does not depend on the time): the difference is the kick."""
    dt = 0.02
    schedule = [{"time": 0.0, "body": "quad", "index": n - 1, "delta_velocity": (0.3, -0.2, 0.1)},
                {"time": 5 * dt, "body": "load", "delta_velocity": (0.8, 0.0, -0.3)},
                {"time": 9 * dt, "body": "quad", "index": 1, "delta_velocity": (0.0, 0.6, 0.2)},
                {"time": 9 * dt, "body": "quad", "index": 0, "delta_velocity": (-0.4, 0.1, 0.0)}]
    jumps = {}  # step -> (n + 1, 3) velocity jumps, row 0 the load
    for item in schedule:
        row = jumps.setdefault(round(item["time"] / dt), np.zeros((n + 1, 3)))
        row[0 if item["body"] == "load" else 1 + item["index"]] += item["delta_velocity"]
    kicked = gym.make(TEAM, **unequal(n, impulses=schedule)).unwrapped
    plain = gym.make(TEAM, **unequal(n)).unwrapped
    body_masses = np.array((LOAD,) + MASSES[n])
    kicked.reset(seed=4)
    plain.reset(seed=4)
    rng = np.random.default_rng(0)
    for k in range(12):
        if k > 0:
            a = hover_actions(plain.config, rng)
            plain.reset(options={"state": kicked.state})
            plain.step(a)
            kicked.step(a)
        x, y = kicked.state, plain.state
        jump = jumps.get(k, np.zeros((n + 1, 3)))
        assert np.max(np.abs(momentum(x, MASSES[n], LOAD) - momentum(y, MASSES[n], LOAD)
                             - body_masses @ jump)) <= 1e-12
        assert np.max(np.abs(centre_of_mass(x, MASSES[n], LOAD) - centre_of_mass(y, MASSES[n], LOAD))) <= 1e-12
        assert_on_manifold(x, LENGTHS[n])
        if k not in jumps:
            assert np.max(np.abs(x - y)) <= 1e-12
            continue
        # The velocity change δ is the kinetic-metric projection of the jump onto the tangent
        # space: tangent (n_iᵀ(δV_i − δv) = 0) and M-orthogonal to what was removed.
        delta = velocities(x, n) - velocities(y, n)
        removed = jump - delta
        assert abs(np.sum(body_masses[:, None] * delta * removed)) <= 1e-12
        p, _, P, _ = split(x, n)
        assert np.max(np.abs(np.sum((P - p) * (delta[1:] - delta[0]), axis=1))) <= 1e-12
        assert np.max(np.abs(removed)) > 1e-3  # the cables took part of the jump (a real impulsive tension)


def test_kicks_at_reset_apply_to_a_given_state_too():
    schedule = [{"time": -1.0, "body": "load", "delta_velocity": (0.5, 0.0, 0.0)}]
    env = gym.make(TEAM, **unequal(3, impulses=schedule)).unwrapped
    plain = gym.make(TEAM, **unequal(3)).unwrapped
    plain.reset(seed=1)
    x0 = plain.state
    env.reset(options={"state": x0})
    assert np.max(np.abs(momentum(env.state, MASSES[3], LOAD) - momentum(x0, MASSES[3], LOAD)
                         - LOAD * np.array([0.5, 0.0, 0.0]))) <= 1e-12
    assert_on_manifold(env.state, LENGTHS[3])


# -- a team of one is SlungLoad-v1 (with the same kicks: tests/test_team_env.py's SINGLE_CONFIGS) --
@pytest.mark.parametrize("N", [1, 3])
def test_team_vector_env_of_one_quadrotor_equals_the_single_vector_env_under_random_kicks(N):
    """Through NEXT_STEP autoresets: the kicks are drawn after the resets, for the rows that step."""
    from slungload_gym.vector_env import SlungLoadVectorEnv
    from slungload_gym.team.vector_env import TeamVectorEnv

    options = dict(random_impulse_rate=3.0, impulses=[{"time": 0.1, "body": "quad", "delta_velocity": (0.0, 0.4, 0.0)}])
    single = SlungLoadVectorEnv(N, max_episode_steps=30, **options)
    team = TeamVectorEnv(N, max_episode_steps=30, num_quads=1, **options)
    single.reset(seed=7)
    team.reset(seed=7)
    rng = np.random.default_rng(7)
    resets = 0
    for _ in range(100):
        a = rng.uniform(-0.3, 0.3, size=(N, 3)).astype(np.float32)
        _, r1, t1, u1, _ = single.step(a)
        _, r2, t2, u2, _ = team.step(a[:, None, :])
        assert np.max(np.abs(single.state - team.state)) <= 1e-12
        assert np.max(np.abs(r1 - r2)) <= 1e-12 and np.array_equal(t1, t2) and np.array_equal(u1, u2)
        resets += int(np.sum(t1 | u1))
    assert resets >= N


def test_team_vector_env_of_one_equals_the_single_team_env_under_random_kicks():
    """n = 3; the single env resets itself when the vector env's row starts its next episode."""
    from slungload_gym.team.vector_env import TeamVectorEnv

    options = unequal(3, random_impulse_rate=4.0, random_impulse_scale=0.6)
    vec = TeamVectorEnv(1, max_episode_steps=20, **options)
    env = gym.make(TEAM, **options).unwrapped
    vec.reset(seed=5)
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    ended, kicks, previous = False, 0, env.state
    gravity = np.array([0.0, 0.0, -9.81 * (LOAD + sum(MASSES[3]))])

    def expected_momentum(x, a):  # no kick: Δ(momentum) = (Σu_i − (m + ΣM_i)g e3)·dt
        return momentum(x, MASSES[3], LOAD) + (env.config.force_from_action(a).sum(axis=0) + gravity) * env.config.dt
    for _ in range(70):
        a = hover_actions(env.config, rng, 0.3).astype(np.float32)
        o, r, t, u, _ = vec.step(a[None])
        if ended:  # the vector env's row started its next episode in this step
            oi, _ = env.reset()
            ri, ti, ui = 0.0, False, False
        else:
            oi, ri, ti, _, _ = env.step(a)
            ui = round(env.time / env.config.dt) >= 20
            kicks += int(np.abs(momentum(env.state, MASSES[3], LOAD) - expected_momentum(previous, a)).max() > 1e-9)
        assert np.max(np.abs(env.state - vec.state[0])) <= 1e-12
        assert abs(ri - r[0]) <= 1e-12 and ti == t[0] and ui == u[0]
        ended = bool(t[0] or u[0])
        previous = env.state
    assert kicks >= 2  # the momentum jumped off its law (kicks happened)


# -- the engines agree ------------------------------------------------------------------------------
ENGINE_CONFIGS = {
    "impulses": unequal(3, load_mass=(0.4, 0.8), impulses=[
        {"time": 0.0, "body": "quad", "index": 1, "delta_velocity": (0.3, 0.0, 0.1)},
        {"time": 0.1, "body": "load", "delta_velocity": (1.0, 0.0, 0.0)},
        {"time": 0.1, "body": "quad", "index": 2, "delta_velocity": (0.0, 0.5, 0.0)},
        {"time": 0.3, "body": "quad", "index": 0, "delta_velocity": (0.0, 1.0, 0.5)}]),
    "random_wind": unequal(3, load_mass=(0.4, 0.8), random_impulse_rate=5.0,
                           quad_wind_force=((0.1, 0.0, 0.0), (0.0, 0.2, 0.0), (0.0, 0.0, -0.3))),
    "both_lag": unequal(2, random_impulse_rate=3.0, attitude_gain=(4.0, 9.0), task="square",
                        impulses=[{"time": 0.2, "body": "quad", "index": 1, "delta_velocity": (0.0, 0.5, 0.0)}]),
}


def engines(options, N, mode, **torch_options):
    make = dict(num_envs=N, vectorization_mode="vector_entry_point", max_episode_steps=25, autoreset_mode=mode)
    return (gym.make_vec(TEAM, **make, **options).unwrapped,
            gym.make_vec(TEAM, **make, backend="torch", **torch_options, **options).unwrapped)


def max_gap(a, b):
    return float(np.max(np.abs(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)), initial=0.0))


def assert_engines_agree(numpy_env, torch_env, steps, seed=2):
    import torch

    N, n = numpy_env.num_envs, numpy_env.config.num_quads
    o1, _ = numpy_env.reset(seed=seed)
    o2, _ = torch_env.reset(seed=seed)
    assert max_gap(numpy_env.state, torch_env.state.numpy()) <= 1e-12
    rng = np.random.default_rng(seed)
    finals = 0
    for _ in range(steps):
        a = rng.uniform(-0.4, 0.4, size=(N, n, 3)).astype(np.float32)
        o1, r1, t1, u1, i1 = numpy_env.step(a)
        o2, r2, t2, u2, i2 = torch_env.step(torch.as_tensor(a))
        assert max_gap(numpy_env.state, torch_env.state.numpy()) <= 1e-12
        assert max_gap(r1, r2.numpy()) <= 1e-12 and max_gap(o1, o2.numpy()) <= 1e-6
        assert np.array_equal(t1, t2.numpy()) and np.array_equal(u1, u2.numpy())
        assert set(i1) == set(i2), set(i1) ^ set(i2)
        for key in set(i1) - {"final_obs", "final_info"}:
            assert max_gap(i1[key], i2[key].numpy()) <= 1e-12, key
        if "final_obs" in i1:  # SAME_STEP: Gymnasium's final_obs/final_info of the ended rows
            finals += 1
            done = i1["_final_obs"]
            assert np.array_equal(done, t1 | u1) and np.array_equal(done, i2["_final_obs"].numpy())
            for row in np.flatnonzero(done):
                assert max_gap(i1["final_obs"][row], i2["final_obs"][row].numpy()) <= 1e-6
            assert set(i1["final_info"]) == set(i2["final_info"])
            for key, value in i1["final_info"].items():
                assert max_gap(value, i2["final_info"][key].numpy()) <= 1e-12, key
    return finals


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
@pytest.mark.parametrize("name", sorted(ENGINE_CONFIGS))
def test_eager_torch_equals_numpy_with_kicks_and_wind(name, mode):
    pytest.importorskip("torch")
    finals = assert_engines_agree(*engines(ENGINE_CONFIGS[name], 5, mode), steps=60)
    assert (finals > 0) == (mode == "same_step")


def test_compiled_torch_equals_numpy_with_kicks_and_same_step():
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    options = unequal(2, substeps=1, random_impulse_rate=5.0,
                      impulses=[{"time": 0.1, "body": "quad", "index": 1, "delta_velocity": (0.0, 0.5, 0.0)}])
    numpy_env, torch_env = engines(options, 4, "same_step", compile=True)
    assert torch_env.compiled
    assert assert_engines_agree(numpy_env, torch_env, steps=40) > 0


def test_torch_same_step_final_obs_is_the_next_step_engine_s_last_observation():
    """SAME_STEP's final_obs of a row is the observation the NEXT_STEP engine returns at that row's
    last step; its returned observation is the next episode's first."""
    torch = pytest.importorskip("torch")
    options = unequal(3)
    make = dict(num_envs=3, vectorization_mode="vector_entry_point", max_episode_steps=6, backend="torch")
    same = gym.make_vec(TEAM, autoreset_mode="same_step", **make, **options).unwrapped
    nxt = gym.make_vec(TEAM, autoreset_mode="next_step", **make, **options).unwrapped
    same.reset(seed=3)
    nxt.reset(seed=3)
    a = torch.zeros(3, 3, 3)
    for _ in range(6):
        o_same, _, _, u_same, info = same.step(a)
        o_next, _, _, u_next, _ = nxt.step(a)
    assert u_same.all() and u_next.all() and info["_final_obs"].all()
    assert torch.equal(info["final_obs"], o_next)
    o_fresh, *_ = nxt.step(a)  # the NEXT_STEP engine's reset step
    assert torch.equal(o_same, o_fresh) and torch.all(info["time"] == 0.0) and torch.all(info["final_info"]["time"] > 0.0)


# -- wind on every quadrotor ------------------------------------------------------------------------
def test_one_row_of_quadrotor_wind_is_slungload_v1_s_quad_wind():
    wind = dict(wind_force=(0.3, -0.1, 0.05))
    single = gym.make("slungload_gym/SlungLoad-v1", quad_wind_force=(0.2, 0.1, -0.4), **wind).unwrapped
    team = gym.make(TEAM, num_quads=1, quad_wind_force=[(0.2, 0.1, -0.4)], **wind).unwrapped
    o1, _ = single.reset(seed=2)
    team.reset(seed=2)
    for _ in range(150):
        a = single.action_from_force(controller_force(PaperController(), o1.astype(np.float64), 0.0))
        o1, r1, t1, *_ = single.step(a)
        _, r2, t2, *_ = team.step(a[None])
        assert np.max(np.abs(single.state - team.state)) <= 1e-12 and abs(r1 - r2) <= 1e-12 and t1 == t2


def test_one_wind_for_all_is_the_same_wind_on_each_row():
    f = (0.2, -0.3, 0.1)
    envs = [gym.make(TEAM, **unequal(3, quad_wind_force=wind)).unwrapped for wind in (f, [f, f, f])]
    rng = np.random.default_rng(1)
    for env in envs:
        env.reset(seed=3)
    for _ in range(40):
        a = hover_actions(envs[0].config, rng)
        results = [env.step(a) for env in envs]
        assert np.array_equal(envs[0].state, envs[1].state) and results[0][1] == results[1][1]


@pytest.mark.parametrize("n", [2, 3, 4])
def test_per_quadrotor_wind_acts_on_its_quadrotor(n):
    """Momentum: Δ(m v + Σ M_i V_i) = (Σ(u_i + f_i) + f_load − (m + ΣM_i) g e3)·dt over each
    period (1e-12); the state is the team model's period under Physics(quad_forces=rows)."""
    rng = np.random.default_rng(n)
    rows = rng.normal(size=(n, 3)) * 0.4
    load_wind = np.array([0.1, -0.2, 0.05])
    env = gym.make(TEAM, **unequal(n, quad_wind_force=rows, wind_force=load_wind)).unwrapped
    env.reset(seed=n)
    cfg = env.config
    physics = Physics(LOAD, MASSES[n], LENGTHS[n], cfg.gravity, None, tuple(load_wind), tuple(map(tuple, rows)))
    weight = np.array([0.0, 0.0, -cfg.gravity * (LOAD + sum(MASSES[n]))])
    for k in range(30):
        a = hover_actions(cfg, rng)
        u = cfg.force_from_action(a)
        x = env.state
        _, _, terminated, _, _ = env.step(a)
        expected = momentum(x, MASSES[n], LOAD) + (u.sum(axis=0) + rows.sum(axis=0) + load_wind + weight) * cfg.dt
        assert np.max(np.abs(momentum(env.state, MASSES[n], LOAD) - expected)) <= 1e-12
        assert np.max(np.abs(env.state - model.advance_array(x, u, physics, cfg.dt, cfg.substeps))) <= 1e-12
        if terminated:
            break
    assert k >= 10
    # and the rows are not interchangeable: the same winds on other quadrotors give another flight
    swapped = gym.make(TEAM, **unequal(n, quad_wind_force=rows[::-1], wind_force=load_wind)).unwrapped
    swapped.reset(seed=n)
    x = swapped.state
    swapped.step(a)
    assert np.max(np.abs(swapped.state - model.advance_array(x, u, physics, cfg.dt, cfg.substeps))) > 1e-6


# -- bad input --------------------------------------------------------------------------------------
@pytest.mark.parametrize("options, message", [
    (dict(impulses=[{"time": 1.0, "body": "quad", "delta_velocity": (1, 0, 0)}]), r"impulses\[0\]\['index'\] is required"),
    (dict(impulses=[{"time": 1.0, "body": "quad", "index": 3, "delta_velocity": (1, 0, 0)}]), r"impulses\[0\]\['index'\]"),
    (dict(impulses=[{"time": 1.0, "body": "quad", "index": -1, "delta_velocity": (1, 0, 0)}]), r"impulses\[0\]\['index'\]"),
    (dict(impulses=[{"time": 1.0, "body": "quad", "index": 1.0, "delta_velocity": (1, 0, 0)}]), r"impulses\[0\]\['index'\]"),
    (dict(impulses=[{"time": 1.0, "body": "quad", "index": True, "delta_velocity": (1, 0, 0)}]), r"impulses\[0\]\['index'\]"),
    (dict(impulses=[{"time": 1.0, "delta_velocity": (1, 0, 0)},
                    {"time": 1.0, "body": "load", "index": 0, "delta_velocity": (1, 0, 0)}]), r"impulses\[1\]\['index'\]"),
    (dict(impulses=[{"time": 1.0, "body": "quad:1", "delta_velocity": (1, 0, 0)}]), r"impulses\[0\]\['body'\]"),
    (dict(impulses=[{"time": 1.0, "body": "quad", "index": 0, "delta_velocity": (1e300, 0, 0)}]),
     r"impulses\[0\]\['delta_velocity'\]"),
    (dict(impulses={"time": 1.0, "delta_velocity": (1, 0, 0)}), "impulses"),
    (dict(impulses=[{"time": "soon", "delta_velocity": (1, 0, 0)}]), r"impulses\[0\]\['time'\]"),
    (dict(random_impulse_rate=-1.0), "random_impulse_rate"),
    (dict(random_impulse_scale=1e300), "random_impulse_scale"),
    (dict(quad_wind_force=[(0, 0, 1), (0, 1, 0)]), r"quad_wind_force must have shape"),
    (dict(quad_wind_force=[(0, 0, 1), (0, 1, 0), (0, 0, np.nan)]), "quad_wind_force must be finite"),
    (dict(quad_wind_force=[(0, 0, 1), (0, 1, 0), (0, 0, 1e300)]), r"quad_wind_force\[2\]"),
    (dict(quad_wind_force=[(0, 0, 1), (0, 1), (0, 0, 1)]), "quad_wind_force"),
    (dict(quad_wind_force=(0, 1)), "quad_wind_force"),
])
def test_bad_disturbances_name_themselves(options, message):
    with pytest.raises(ValueError, match=message):
        gym.make(TEAM, **options)


def test_a_single_env_schedule_carries_over_to_a_team_of_one_and_the_parallel_env_takes_kicks():
    env = gym.make(TEAM, num_quads=1, impulses=[{"time": 0.0, "body": "quad", "delta_velocity": (0, 0.5, 0)}]).unwrapped
    assert env.config.impulses[0].index == 0
    pettingzoo = pytest.importorskip("pettingzoo")
    from pettingzoo.test import parallel_api_test

    import slungload_gym.team as team

    assert pettingzoo
    parallel_api_test(team.parallel_env(max_episode_steps=40, **unequal(3, random_impulse_rate=5.0, impulses=[
        {"time": 0.1, "body": "quad", "index": 2, "delta_velocity": (0.3, 0.0, 0.0)}])), num_cycles=60)


def test_gradients_through_kicks_match_finite_differences():
    """The differentiable torch engine: d(final state · weights)/d(actions) through scheduled and
    random kicks (each kick's projection depends on the cable directions) equals central
    differences of the same engine (same seed: the same random kicks)."""
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    options = unequal(3, random_impulse_rate=8.0, impulses=[
        {"time": 0.06, "body": "quad", "index": 1, "delta_velocity": (0.4, -0.2, 0.3)},
        {"time": 0.1, "body": "load", "delta_velocity": (0.0, 0.5, 0.0)}])
    env = gym.make_vec(TEAM, num_envs=2, vectorization_mode="vector_entry_point", backend="torch",
                       differentiable=True, **options).unwrapped
    weights = torch.as_tensor(np.random.default_rng(3).normal(size=(2, env.config.state_dim)))

    def final(actions):
        env.reset(seed=6)
        for a in actions:
            env.step(a)
        return (env.state * weights).sum()

    rng = np.random.default_rng(1)
    actions = torch.tensor(rng.uniform(-0.3, 0.3, size=(8, 2, 3, 3)), dtype=torch.float64, requires_grad=True)
    (grad,) = torch.autograd.grad(final(actions), actions)
    h = 1e-6
    with torch.no_grad():
        for index in [(0, 0, 0, 2), (2, 1, 1, 0), (4, 0, 2, 1), (6, 1, 0, 0)]:
            bump = torch.zeros_like(actions)
            bump[index] = h
            fd = (final(actions + bump) - final(actions - bump)) / (2 * h)
            assert abs(fd - grad[index]) <= 1e-6 * abs(fd) + 1e-9, (index, fd, grad[index])
