"""The hybrid slack–taut cable against an independent event-driven reference, its jerk
invariants, and the engines' equality (issue 11)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import slungload_gym  # noqa: F401
from slungload_gym import SlungLoadEnv, SlungLoadVectorEnv
from slungload_gym._hybrid import STICK_SPEED
from slungload_gym.dynamics import SlungLoadParams, integrate_hybrid
from test_dynamics import constrained_accelerations  # the independent KKT model, written once

P = SlungLoadParams()
M, m, L, g = P.quad_mass, P.load_mass, P.cable_length, P.gravity
MU = M * m / (M + m)
G3 = np.array([0.0, 0.0, g])


# ----------------------------------------------------------------------------------------------
# Independent reference: Newton's laws with the tension from a KKT solve, solve_ivp (DOP853) with
# terminal events for T = 0 (taut) and |P − p| = L (slack), the jerk applied at the event.
# ----------------------------------------------------------------------------------------------


def _accelerations(y, u, f_load, f_quad, taut):
    """(load acceleration, quad acceleration, T): free flight when slack; when taut, the KKT solve
    of Newton's laws plus the cable constraint of tests/test_dynamics.py (the quad's wind adds
    to u)."""
    if not taut:
        return (f_load / m - G3, (u + f_quad) / M - G3, 0.0)
    return constrained_accelerations(y, u + f_quad, P, f_load)


def _thrust(y, u, gain):
    """The force on the quad: u, or with the attitude loop (21) (gain k̄) its part along r, (uᵀr)r."""
    return u if gain is None else (u @ y[12:15]) * y[12:15]


def _rhs(taut, u, f_load, f_quad, gain=None):
    def f(t, y):
        thrust = _thrust(y, u, gain)
        a, A, _ = _accelerations(y, thrust, f_load, f_quad, taut)
        rates = [y[3:6], a, y[9:12], A]
        if gain is not None:  # ṙ = k̄(u − (uᵀr)r)/|u|
            rates.append(gain * (u - thrust) / np.linalg.norm(u))
        return np.concatenate(rates)
    return f


def _reference_jerk(y, e, u, f_load, f_quad, gain=None):
    p, v, Pq, V = y[0:3], y[3:6], y[6:9], y[9:12]
    n = (Pq - p) / np.linalg.norm(Pq - p)
    w_r = n @ (V - v)
    e_used = e if e * w_r >= STICK_SPEED else 0.0
    J = (1.0 + e_used) * MU * w_r
    y = y.copy()
    y[3:6] += J / m * n
    y[9:12] -= J / M * n
    if e_used > 0.0:  # start the rebound 1e-13 m inside |d| = L so that solve_ivp does not re-find it
        c = (m * y[0:3] + M * y[6:9]) / (M + m)
        y[0:3], y[6:9] = c - M / (M + m) * (L - 1e-13) * n, c + m / (M + m) * (L - 1e-13) * n
    taut = e_used == 0.0 and _accelerations(y, _thrust(y, u, gain), f_load, f_quad, True)[2] > 0.0
    return y, taut


def reference_period(y, taut, u, dt, e=0.0, f_load=np.zeros(3), f_quad=np.zeros(3), gain=None):
    """One control period of the hybrid cable by solve_ivp: (state, phase, [(time, kind, state
    just before)]); with
    ``gain`` the attitude loop (21) (y has r last)."""
    t, events = 0.0, []
    for _ in range(50):
        if taut and _accelerations(y, _thrust(y, u, gain), f_load, f_quad, True)[2] <= 0.0:  # released at once
            events.append((t, "slack", y))
            taut = False
        if taut:
            def ev(t, y):
                return _accelerations(y, _thrust(y, u, gain), f_load, f_quad, True)[2]
            ev.direction = -1
        else:
            def ev(t, y):
                return np.linalg.norm(y[6:9] - y[0:3]) - L
            ev.direction = 1
        ev.terminal = True
        # solve_ivp looks for sign changes between its steps: max_step keeps it from stepping over a
        # dip of the tension shorter than a step.
        sol = solve_ivp(_rhs(taut, u, f_load, f_quad, gain), (t, dt), y, method="DOP853", rtol=1e-12, atol=1e-13,
                        events=ev, max_step=5e-4)
        if sol.status != 1:
            return sol.y[:, -1], taut, events
        t, y = sol.t_events[0][0], sol.y_events[0][0]
        if taut:
            events.append((t, "slack", y))
            taut = False
        else:
            events.append((t, "jerk", y))
            y, taut = _reference_jerk(y, e, u, f_load, f_quad, gain)
        if dt - t < 1e-13:
            return y, taut, events
    raise AssertionError("too many events")


def _run_both(x0, forces, dt=0.02, e=0.0, wind=np.zeros(3), quad_wind=np.zeros(3), substeps=3, gain=None):
    """Both integrators over the force sequence: max state error (at the periods' ends and just
    before each event), event-time errors, and kinds."""
    x_ours, taut_ours = np.array(x0, dtype=float), True
    x_ref, taut_ref = np.array(x0, dtype=float), True
    worst, times, kinds = 0.0, [], []
    for k, u in enumerate(forces):
        u = np.asarray(u, dtype=float)
        x_ours, taut_ours, ev_ours = integrate_hybrid(x_ours, u, dt, P, taut=taut_ours, restitution=e,
                                                      substeps=substeps, load_force=wind, quad_force=quad_wind,
                                                      attitude_gain=gain)
        x_ref, taut_ref, ev_ref = reference_period(x_ref, taut_ref, u, dt, e, wind, quad_wind, gain)
        # The initial taut → slack release at t = 0 is an instant transition in both.
        ours = [(ev.time, ev.kind) for ev in ev_ours]
        assert [kind for _, kind in ours] == [kind for _, kind, _ in ev_ref], (k, ours, ev_ref)
        for ev, (t_ref, kind, y_ref) in zip(ev_ours, ev_ref):
            times.append(abs(ev.time - t_ref))
            kinds.append((k * dt + t_ref, kind))
            worst = max(worst, float(np.max(np.abs(ev.before - y_ref))))
        assert taut_ours == taut_ref, k
        worst = max(worst, float(np.max(np.abs(x_ours - x_ref))))
    return worst, times, kinds


def _hanging(load=(0.0, 0.0, 0.0), swing=0.0, rate=0.0):
    """A taut state with the cable at angle `swing` in the x–z plane, swinging at `rate` rad/s."""
    n = np.array([math.sin(swing), 0.0, math.cos(swing)])
    t = np.array([math.cos(swing), 0.0, -math.sin(swing)])
    p = np.asarray(load, dtype=float)
    return np.concatenate([p, np.zeros(3), p + L * n, L * rate * t])


def test_drop_and_catch_1d_matches_reference_and_closed_form():
    """u = −0.5(M + m)g for 0.2 s, then 2(M + m)g: slack at once, then one jerk (e = 0)."""
    W = (M + m) * g
    forces = [(0.0, 0.0, -0.5 * W)] * 10 + [(0.0, 0.0, 2.0 * W)] * 15
    worst, times, kinds = _run_both(_hanging(), forces)
    assert [kind for _, kind in kinds] == ["slack", "jerk"]
    assert worst < 1e-6 and max(times) < 1e-6
    # Closed form: slack d̈ = u/M; with a = 0.5W/M and b = 2W/M, the catch is at 0.2 + τ with
    # L − ½a·0.04 − a·0.2·τ + ½bτ² = L.
    a, b = 0.5 * W / M, 2.0 * W / M
    tau = (a * 0.2 + math.sqrt((a * 0.2) ** 2 + b * a * 0.04)) / b
    assert abs(kinds[1][0] - (0.2 + tau)) < 1e-9


def test_slack_taut_cycles_under_wind_3d_match_reference():
    rng = np.random.default_rng(3)
    W = (M + m) * g
    forces = []
    for _ in range(6):  # alternate hard drops and pulls, tilted
        forces += [rng.normal(0.0, 2.0, 3) + (0.0, 0.0, -0.6 * W)] * 6
        forces += [rng.normal(0.0, 2.0, 3) + (0.0, 0.0, 1.6 * W)] * 9
    worst, times, kinds = _run_both(_hanging(swing=0.3, rate=0.5), forces, wind=np.array([0.6, -0.4, 0.3]),
                                    quad_wind=np.array([-0.5, 0.2, 0.0]))
    assert sum(kind == "jerk" for _, kind in kinds) >= 3
    assert sum(kind == "slack" for _, kind in kinds) >= 2
    assert worst < 1e-6 and max(times) < 1e-6


def test_swing_over_with_restitution_and_bounce_sequence_match_reference():
    """A fast swing whose tension vanishes near the top, and bounces with e = 0.3 that end by the
    stick rule."""
    W = (M + m) * g
    forces = [(0.0, 0.0, W)] * 40
    worst, times, kinds = _run_both(_hanging(swing=0.0, rate=-5.0), forces, e=0.3)
    assert [kind for _, kind in kinds][:2] == ["slack", "jerk"]
    assert sum(kind == "jerk" for _, kind in kinds) >= 3
    assert worst < 1e-6 and max(times) < 1e-6
    # A vertical bounce sequence: the quad pushed down, then pulling up, e = 0.3.
    x0 = _hanging()
    forces = [(0.0, 0.0, -0.3 * W)] * 4 + [(0.0, 0.0, 1.5 * W)] * 30
    worst, times, kinds = _run_both(x0, forces, e=0.3)
    jerks = [t for t, kind in kinds if kind == "jerk"]
    assert len(jerks) >= 3, kinds
    assert worst < 1e-6 and max(times) < 1e-6


def _lag_cases(gain, substeps=3):
    """(name, _run_both's result) of the attitude loop (21) with gain k̄: tilted drops and pulls
    under wind on both bodies from a tilted r, and a vertical bounce sequence with e = 0.3."""
    rng = np.random.default_rng(3)
    W = (M + m) * g
    forces = []
    for _ in range(6):
        forces += [rng.normal(0.0, 2.0, 3) + (0.0, 0.0, -0.6 * W)] * 6
        forces += [rng.normal(0.0, 2.0, 3) + (0.0, 0.0, 1.6 * W)] * 9
    r0 = np.array([0.15, -0.1, 1.0]) / np.linalg.norm([0.15, -0.1, 1.0])
    yield "cycles", _run_both(np.concatenate([_hanging(swing=0.3, rate=0.5), r0]), forces, gain=gain,
                              substeps=substeps, wind=np.array([0.6, -0.4, 0.3]), quad_wind=np.array([-0.5, 0.2, 0.0]))
    forces = [(0.3, 0.0, -0.3 * W)] * 4 + [(0.0, 0.2, 1.5 * W)] * 30
    yield "bounces", _run_both(np.concatenate([_hanging(), (0.0, 0.0, 1.0)]), forces, e=0.3, gain=gain,
                               substeps=substeps)


@pytest.mark.parametrize("gain, substeps", [(3.0, 3), (8.0, 6)])
def test_slack_taut_cycles_with_the_attitude_lag_match_reference(gain, substeps):
    """With the attitude loop both phases step the lag split (the taut model's RK4 on (d, w, r),
    the centre of mass in closed form less the withheld thrust's integrals): against solve_ivp
    (DOP853) of Newton's laws with ṙ = k̄Π(r)u/|u|, the same events at the same times (the faster
    r of k̄ = 8 on 6 substeps)."""
    for name, (worst, times, kinds) in _lag_cases(gain, substeps):
        assert sum(kind == "jerk" for _, kind in kinds) >= 3, name
        assert sum(kind == "slack" for _, kind in kinds) >= 1, name
        assert worst < 1e-6 and max(times) < 1e-6, (name, worst, max(times))


def test_tension_dip_within_one_substep_is_not_missed():
    """A swing whose tension dips to −1e-4 N for 3.9 ms, centred inside a 6.7 ms substep: T is
    positive at every substep end, yet the slack phase is found, at the reference's time."""
    W = (M + m) * g
    u, zero = np.array([0.0, 0.0, W]), np.zeros(3)
    rate = 4.8983447  # the swing rate whose minimum tension is about −1e-4 N (checked below)
    ts = np.linspace(0.0, 0.6, 60001)
    sol = solve_ivp(_rhs(True, u, zero, zero), (0.0, 0.6), _hanging(rate=-rate), method="DOP853", rtol=1e-12,
                    atol=1e-13, t_eval=ts, dense_output=True)
    tension = np.array([_accelerations(y, u, zero, zero, True)[2] for y in sol.y.T])
    below = ts[tension < 0.0]
    assert -2e-4 < tension.min() < 0.0 and below[-1] - below[0] < 0.6 * (0.02 / 3)
    h = 0.02 / 3
    t_start = ts[tension.argmin()] - 2.5 * h  # the dip in the middle of the third substep
    x_start = sol.sol(t_start)
    nodes = t_start + h * np.arange(4)
    assert all(_accelerations(sol.sol(t), u, zero, zero, True)[2] > 0.0 for t in nodes)
    x_ours, taut_ours, events = integrate_hybrid(x_start, u, 0.02, P, taut=True)
    x_ref, taut_ref, events_ref = reference_period(x_start, True, u, 0.02)
    assert [ev.kind for ev in events][:1] == ["slack"] and events_ref[0][1] == "slack"
    assert np.max(np.abs(events[0].before - events_ref[0][2])) < 1e-6
    assert abs(events[0].time - events_ref[0][0]) < 1e-6
    assert abs(events[0].time - (below[0] - t_start)) < 2e-5  # and where the dense grid sees it
    assert np.max(np.abs(x_ours - x_ref)) < 1e-6 and taut_ours == taut_ref


def _jerk_events(e, w_r=2.0):
    """A taut hanging state kicked apart radially at w_r: jerk events of the next period."""
    x = _hanging(swing=0.4, rate=1.0)
    n = (x[6:9] - x[0:3]) / L
    # Start slack just inside L and separating: the jerk comes within the period.
    x[6:9] = x[0:3] + (L - 1e-3) * n
    x[9:12] += w_r * n * (M + m) / (M + m)
    u = np.array([0.0, 0.0, (M + m) * g])
    _, _, events = integrate_hybrid(x, u, 0.02, P, taut=False, restitution=e)
    return [ev for ev in events if ev.kind == "jerk"]


@pytest.mark.parametrize("e", [0.0, 0.3, 0.7, 1.0])
def test_jerk_conserves_momentum_loses_the_predicted_energy_and_rebounds(e):
    events = _jerk_events(e)
    assert events
    for ev in events:
        b, a = ev.before, ev.after
        momentum = lambda y: m * y[3:6] + M * y[9:12]  # noqa: E731
        assert np.max(np.abs(momentum(a) - momentum(b))) < 1e-12
        n = (b[6:9] - b[0:3]) / np.linalg.norm(b[6:9] - b[0:3])
        w_r = n @ (b[9:12] - b[3:6])
        kinetic = lambda y: 0.5 * m * y[3:6] @ y[3:6] + 0.5 * M * y[9:12] @ y[9:12]  # noqa: E731
        e_used = e if e * w_r >= STICK_SPEED else 0.0
        assert kinetic(b) - kinetic(a) == pytest.approx(0.5 * MU * (1 - e_used ** 2) * w_r ** 2, rel=1e-10, abs=1e-14)
        assert ev.energy_loss == pytest.approx(0.5 * MU * (1 - e_used ** 2) * w_r ** 2, rel=1e-10, abs=1e-14)
        n_after = (a[6:9] - a[0:3]) / np.linalg.norm(a[6:9] - a[0:3])
        assert n_after @ (a[9:12] - a[3:6]) == pytest.approx(-e_used * w_r, abs=1e-12)
        assert np.linalg.norm(a[6:9] - a[0:3]) == pytest.approx(L, abs=1e-12)


def test_elastic_cable_conserves_energy_across_jerks():
    """e = 1 under gravity alone (u = 0 on the quad... plus its weight): the mechanical energy
    is conserved through slack flight and jerks."""
    W = (M + m) * g
    x = _hanging(swing=0.2, rate=0.0)
    x[9:12] += (0.0, 0.0, 1.5)  # the quad moves up at 1.5 m/s relative: an immediate jerk
    x[6:9] = x[0:3] + (L - 1e-4) * (x[6:9] - x[0:3]) / L
    u = np.array([0.0, 0.0, 0.4 * W])
    def energy(y):
        return (0.5 * m * y[3:6] @ y[3:6] + 0.5 * M * y[9:12] @ y[9:12] + g * (m * y[2] + M * y[8]) - u @ y[6:9])
    e0, taut, jerks = energy(x), False, 0
    for _ in range(40):
        x, taut, events = integrate_hybrid(x, u, 0.02, P, taut=taut, restitution=1.0, substeps=6)
        jerks += sum(ev.kind == "jerk" for ev in events)
    assert jerks >= 2
    assert abs(energy(x) - e0) < 1e-7 * abs(e0) + 1e-7


def _locate_every_substep(monkeypatch, float_rows=None):
    """Every substep of every row through event location: the Hermite test flags each one
    (on a batch the rows are then gathered and resolved apart, on floats or, with
    ``float_rows = 0``, as arrays), and its dip at the middle is checked on the integrator (no
    event where the tension stays positive)."""
    from slungload_gym import _hybrid

    if float_rows is not None:
        monkeypatch.setattr(_hybrid, "FLOAT_ROWS", float_rows)
    monkeypatch.setattr(_hybrid, "_HERMITE_BOUND", 1e9)
    monkeypatch.setattr(_hybrid, "_hermite_dip", lambda G0, dG0, G1, dG1, h, margin, ops: (G0 == G0, 0.5 + 0.0 * G0))


@pytest.mark.parametrize("located", [False, True])
@pytest.mark.parametrize("lag", [None, 8.0])
def test_hybrid_that_never_slackens_is_identical_to_taut(lag, located, monkeypatch):
    """The hybrid's taut phase is the taut model's split RK4 (with the lag: _kernel.lag_rk4_step
    on (d, w, r), the centre of mass less the withheld thrust's integrals), substep by substep:
    a cable that never slackens gives the taut model's rollout bit for bit (``located``: also
    where every substep goes through event location)."""
    if located:
        _locate_every_substep(monkeypatch)
    taut_env = SlungLoadEnv(attitude_gain=lag)
    hybrid_env = SlungLoadEnv(attitude_gain=lag, cable_model="hybrid")
    o1, _ = taut_env.reset(seed=5)
    o2, i2 = hybrid_env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(200):
        a = rng.uniform(-0.3, 0.3, 3).astype(np.float32)
        o1, r1, t1, _, i1 = taut_env.step(a)
        o2, r2, t2, _, i2 = hybrid_env.step(a)
        assert i2["cable_taut"] == 1 and i2["slack_events"] == 0
        np.testing.assert_array_equal(taut_env.state, hybrid_env.state)
        np.testing.assert_array_equal(o1, o2[:-1])
        assert o2[-1] == 1.0 and r1 == r2 and i1["tension"] == i2["tension"] and t1 == t2
        if t1:
            break


@pytest.mark.parametrize("located", [None, "floats", "arrays"])
@pytest.mark.parametrize("lag", [None, 8.0])
@pytest.mark.parametrize("engine", ["numpy", "torch"])
def test_hybrid_that_never_slackens_is_identical_to_taut_on_the_vector_engines(engine, lag, located, monkeypatch):
    """As above on a batch (24 rows: the numpy engine's arrays, not its row-by-row floats) on the
    numpy vector env and the eager torch engine: the all-taut substeps inline, or (``located``)
    every row's substeps resolved apart, on floats or as arrays."""
    n = 24
    if located is not None:
        _locate_every_substep(monkeypatch, {"floats": None, "arrays": 0}[located])
    if engine == "torch":
        torch = pytest.importorskip("torch")
        from slungload_gym.torch_env import TorchSlungLoadVectorEnv

        envs = [TorchSlungLoadVectorEnv(n, dtype=torch.float64, attitude_gain=lag, **kw)
                for kw in ({}, {"cable_model": "hybrid"})]
    else:
        envs = [SlungLoadVectorEnv(n, attitude_gain=lag, **kw) for kw in ({}, {"cable_model": "hybrid"})]
    for env in envs:
        env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(100):
        action = rng.uniform(-0.3, 0.3, (n, 3))
        (o1, r1, t1, _, _), (o2, r2, t2, _, i2) = [env.step(action if engine == "numpy" else torch.as_tensor(action))
                                                  for env in envs]
        assert np.all(np.asarray(i2["cable_taut"]) == 1) and not np.any(np.asarray(i2["slack_events"]))
        np.testing.assert_array_equal(np.asarray(envs[0].state), np.asarray(envs[1].state))
        np.testing.assert_array_equal(np.asarray(o1), np.asarray(o2)[:, :-1])
        np.testing.assert_array_equal(np.asarray(r1), np.asarray(r2))
        np.testing.assert_array_equal(np.asarray(t1), np.asarray(t2))


def _random_hybrid_kwargs(attitude_gain=None):
    return dict(cable_model="hybrid", restitution=0.3, random_impulse_rate=2.0, random_impulse_scale=1.5,
                wind_force=(0.3, 0.0, 0.5), max_cable_angle=math.radians(89.0), attitude_gain=attitude_gain)


@pytest.mark.parametrize("attitude_gain", [None, 10.0])
def test_vector_env_equals_single_env_in_hybrid_mode(attitude_gain):
    n = 4
    kwargs = _random_hybrid_kwargs(attitude_gain)
    vec = SlungLoadVectorEnv(n, autoreset_mode="SAME_STEP", **kwargs)
    singles = [SlungLoadEnv(**kwargs) for _ in range(n)]
    # One vector env of one sub-env draws like one single env: compare each against its own.
    vec1 = [SlungLoadVectorEnv(1, autoreset_mode="DISABLED", **kwargs) for _ in range(n)]
    rng = np.random.default_rng(1)
    events = 0
    for i in range(n):
        ov, _ = vec1[i].reset(seed=10 + i)
        os_, _ = singles[i].reset(seed=10 + i)
        np.testing.assert_allclose(ov[0], os_, atol=1e-12)
        for _ in range(150):
            a = rng.uniform(-1, 1, 3).astype(np.float32)
            ov, rv, tv, _, iv = vec1[i].step(a[None])
            os_, rs, ts, _, is_ = singles[i].step(a)
            np.testing.assert_allclose(vec1[i].state[0], singles[i].state, rtol=0, atol=1e-12)
            assert abs(rv[0] - rs) < 1e-12
            for key in ("cable_taut", "slack_events", "jerks", "termination"):
                assert iv[key][0] == is_[key], key
            assert abs(iv["jerk_energy_loss"][0] - is_["jerk_energy_loss"]) < 1e-12
            events += int(is_["jerks"]) + int(is_["slack_events"])
            if ts:
                break
    assert events > 5
    vec.reset(seed=0)
    for _ in range(50):
        obs, *_ = vec.step(rng.uniform(-1, 1, (n, 3)).astype(np.float32))
        assert np.all(np.isfinite(obs))


@pytest.mark.parametrize("attitude_gain", [None, 10.0])
def test_torch_engine_equals_numpy_in_hybrid_mode(attitude_gain):
    torch = pytest.importorskip("torch")
    n = 6
    kwargs = _random_hybrid_kwargs(attitude_gain)
    ref = SlungLoadVectorEnv(n, **kwargs)
    eng = gym.make_vec("slungload_gym/SlungLoad-v1", num_envs=n, vectorization_mode="vector_entry_point",
                       backend="torch", **kwargs).unwrapped
    ref.reset(seed=3)
    eng.reset(seed=3)
    rng = np.random.default_rng(2)
    events = 0
    for _ in range(120):
        a = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        o1, r1, t1, tr1, i1 = ref.step(a)
        o2, r2, t2, tr2, i2 = eng.step(torch.as_tensor(a))
        np.testing.assert_allclose(eng.state.numpy(), ref.state, rtol=0, atol=1e-10)
        np.testing.assert_array_equal(t2.numpy(), t1)
        for key in ("cable_taut", "slack_events", "jerks"):
            np.testing.assert_array_equal(i2[key].numpy(), i1[key])
        events += int(i1["jerks"].sum())
    assert events > 3


def test_hybrid_options_validated_and_documented():
    torch = pytest.importorskip("torch")
    from slungload_gym.torch_env import TorchSlungLoadVectorEnv

    with pytest.raises(ValueError, match="dtype"):
        TorchSlungLoadVectorEnv(2, cable_model="hybrid", dtype=torch.float32)
    with pytest.raises(ValueError, match="cable_model"):
        SlungLoadEnv(cable_model="elastic")
    with pytest.raises(ValueError, match="restitution"):
        SlungLoadEnv(cable_model="hybrid", restitution=1.5)
    with pytest.raises(ValueError, match="restitution"):
        SlungLoadEnv(restitution=0.5)
    with pytest.raises(ValueError, match="terminate_on_slack"):
        SlungLoadEnv(terminate_on_slack=False)
    env = SlungLoadEnv(cable_model="hybrid", terminate_on_slack=True,
                       impulses=[dict(time=0.1, body="load", delta_velocity=(0.0, 0.0, 3.0))])
    env.reset(seed=0)
    for _ in range(10):
        *_, terminated, _, info = env.step(np.zeros(3, dtype=np.float32))
        if terminated:
            break
    assert terminated and slungload_gym.termination_name(info["termination"]) == "slack_cable"


def test_reset_accepts_slack_states_in_hybrid_mode():
    env = SlungLoadEnv(cable_model="hybrid")
    env.reset(seed=0)
    x = _hanging()
    x[6:9] = x[0:3] + (0.0, 0.0, 0.7)  # |P − p| = 0.7 < L
    x[9:12] = (0.3, 0.0, 1.0)  # any relative velocity when slack
    obs, info = env.reset(options={"state": x})
    assert info["cable_taut"] == 0 and info["tension"] == 0.0
    assert obs[-1] == pytest.approx(0.7 / L)
    np.testing.assert_allclose(obs[6:9], (0.0, 0.0, 1.0))  # n = (P − p)/|P − p|
    too_long = x.copy()
    too_long[6:9] = x[0:3] + (0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="cable length"):
        env.reset(options={"state": too_long})
    with pytest.raises(ValueError, match="cable length"):
        SlungLoadEnv().reset(options={"state": x})  # the taut model needs Ω_x


# ----------------------------------------------------------------------------------------------
# Fuzz: random slack and taut states, forces and restitutions.
# ----------------------------------------------------------------------------------------------

from hypothesis import given, settings, strategies as st  # noqa: E402

_unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(direction=st.tuples(_unit, _unit, st.floats(0.2, 1.0)), ratio=st.floats(0.3, 1.0),
       load_velocity=st.tuples(*[st.floats(-3.0, 3.0)] * 3), relative=st.tuples(*[st.floats(-4.0, 4.0)] * 3),
       force=st.tuples(st.floats(-12.0, 12.0), st.floats(-12.0, 12.0), st.floats(-15.0, 40.0)),
       e=st.floats(0.0, 1.0), wind=st.tuples(*[st.floats(-2.0, 2.0)] * 3))
def test_fuzz_length_bound_finite_and_momentum_continuous(direction, ratio, load_velocity, relative, force, e, wind):
    n = np.asarray(direction) / np.linalg.norm(direction)
    taut = ratio > 0.999
    length = L if taut else ratio * L
    w = np.asarray(relative, dtype=float)
    if taut:
        w -= (w @ n) * n
    x = np.concatenate([np.zeros(3), load_velocity, length * n, np.asarray(load_velocity) + w])
    u, f_load = np.asarray(force, dtype=float), np.asarray(wind, dtype=float)
    external = u + f_load - (M + m) * G3  # the net external force: gravity acts alike on both bodies
    momentum0 = m * x[3:6] + M * x[9:12]
    t = 0.0
    for _ in range(10):
        x, taut, events = integrate_hybrid(x, u, 0.02, P, taut=taut, restitution=e, load_force=f_load)
        t += 0.02
        assert np.all(np.isfinite(x))
        assert np.linalg.norm(x[6:9] - x[0:3]) <= L * (1.0 + 1e-12)
        if taut:
            assert abs(np.linalg.norm(x[6:9] - x[0:3]) - L) < 1e-12
        np.testing.assert_allclose(m * x[3:6] + M * x[9:12], momentum0 + external * t, rtol=0, atol=1e-10)
        for ev in events:  # and at each event instant, before and after
            np.testing.assert_allclose(m * ev.after[3:6] + M * ev.after[9:12],
                                       m * ev.before[3:6] + M * ev.before[9:12], rtol=0, atol=1e-12)


def test_demo_hybrid_drops_catches_and_recovers_from_a_slackening_kick(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    import json

    from slungload_gym import cli

    assert cli.main(["demo", "--cable-model", "hybrid", "--restitution", "0.2", "--out", str(tmp_path)]) == 0
    metrics = json.loads((tmp_path / "metrics_hybrid.json").read_text())  # the taut demo keeps metrics.json
    assert metrics["env_slack_steps"] > 5 and metrics["env_min_length_ratio"] < 0.9  # the kick slackened it
    assert metrics["ended_by"] == "time_limit" and metrics["final_error"] < 0.2  # and the controller recovered
    W = (M + m) * g
    a, b = 0.5 * W / M, 2.0 * W / M
    assert metrics["drop_and_catch_jerk_times_s"][0] == pytest.approx(
        0.2 + (a * 0.2 + math.sqrt((a * 0.2) ** 2 + b * a * 0.04)) / b, abs=1e-9)
    assert (tmp_path / "hybrid.png").stat().st_size > 20_000
    for bad in (["--cable-model", "hybrid", "--restitution", "1.5"], ["--kick", "2.0"], ["--restitution", "0.3"]):
        assert cli.main(["demo", *bad, "--out", str(tmp_path)]) == 2
        assert f"argument {bad[-2]}:" in capsys.readouterr().err


def test_gymnasium_env_checker_and_observation_box_in_hybrid_mode():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("slungload_gym/SlungLoad-v1", cable_model="hybrid", restitution=0.5,
                   impulses=[dict(time=0.2, body="load", delta_velocity=(0.0, 0.0, 3.0))])
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=1)
    assert env.observation_space.shape == (13,) and env.unwrapped.observation_slices["cable_length_ratio"] == slice(12, 13)
    seen_slack = False
    hover = env.unwrapped.action_from_force([0.0, 0.0, env.unwrapped.nominal_params.hover_force]).astype(np.float32)
    for _ in range(100):
        obs, reward, terminated, truncated, info = env.step(hover)
        assert env.observation_space.contains(obs) and np.isfinite(reward)
        assert all(np.all(np.isfinite(v)) for v in info.values())
        seen_slack |= info["cable_taut"] == 0
        if info["cable_taut"] == 0:
            assert info["tension"] == 0.0 and obs[-1] < 1.0
            np.testing.assert_allclose(np.linalg.norm(obs[6:9]), 1.0, rtol=1e-6)  # n = (P − p)/|P − p|
        if terminated:
            break
    assert seen_slack


def test_event_budget_fallback_keeps_the_cable_length_bound(monkeypatch):
    """With the per-substep event budget cut to 1, a bounce sequence spends it: the substep ends
    with a perfectly inelastic catch, still within |P − p| ≤ L and momentum-conserving."""
    from slungload_gym import _hybrid

    monkeypatch.setattr(_hybrid, "MAX_EVENTS_PER_SUBSTEP", 1)
    W = (M + m) * g
    x, taut = _hanging(), True
    momentum0, t = m * x[3:6] + M * x[9:12], 0.0
    external = np.zeros(3)
    for u_z in [-0.3 * W] * 4 + [1.5 * W] * 20:
        u = np.array([0.0, 0.0, u_z])
        x, taut, _ = integrate_hybrid(x, u, 0.02, P, taut=taut, restitution=0.3)
        external += (u - (M + m) * G3) * 0.02
        assert np.all(np.isfinite(x)) and np.linalg.norm(x[6:9] - x[0:3]) <= L * (1.0 + 1e-12)
        np.testing.assert_allclose(m * x[3:6] + M * x[9:12], momentum0 + external, atol=1e-10)
    assert taut
