"""Event location on the rows that have one (issue 21, item 6): resolving the events of the few
rows that can have one, gathered (as arrays, or one by one on Python floats) and scattered back,
must give the rows that resolving them inside the whole batch gives. The property behind it is
physical: a sub-env's trajectory cannot depend on which other sub-envs share its batch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slungload_gym import SlungLoadVectorEnv, _hybrid

N, STEPS = 16, 60


def _whole_batch(model, z, taut, h, first, rows, e, mu, inv_L, tally, ops, t0):
    """The events resolved inside the whole batch (every row, masked), as before compaction."""
    z, taut, _ = _hybrid._resolve_events(model, z, taut, h, first, e, mu, inv_L, tally, ops, t0)
    return z, taut, None


def _rollout(engine, attitude_gain):
    kwargs = dict(cable_model="hybrid", restitution=0.3, random_impulse_rate=2.0, random_impulse_scale=1.5,
                  wind_force=(0.3, 0.0, 0.5), max_cable_angle=math.radians(89.0), attitude_gain=attitude_gain)
    if engine == "torch":
        torch = pytest.importorskip("torch")
        from slungload_gym.torch_env import TorchSlungLoadVectorEnv

        env = TorchSlungLoadVectorEnv(N, dtype=torch.float64, **kwargs)
    else:
        env = SlungLoadVectorEnv(N, **kwargs)
    env.reset(seed=11)
    rng = np.random.default_rng(4)
    states, events = [], []
    for _ in range(STEPS):
        action = rng.uniform(-1.0, 1.0, (N, 3))
        _, reward, terminated, _, info = env.step(action if engine == "numpy" else torch.as_tensor(action))
        states.append(np.asarray(env.state, dtype=np.float64))
        events.append(np.stack([np.asarray(info[key], dtype=np.float64) for key in
                                ("cable_taut", "slack_events", "jerks", "jerk_energy_loss")]
                               + [np.asarray(reward, dtype=np.float64), np.asarray(terminated, dtype=np.float64)]))
    return np.stack(states), np.stack(events)


@pytest.mark.parametrize("attitude_gain", [None, 3.0])
@pytest.mark.parametrize("engine", ["numpy", "torch"])
def test_events_on_gathered_rows_equal_the_whole_batch(engine, attitude_gain, monkeypatch):
    runs = {}
    for label, float_rows, resolve in (("floats", 10**6, None), ("arrays", 0, None),
                                       ("whole batch", 0, _whole_batch)):
        monkeypatch.setattr(_hybrid, "FLOAT_ROWS", float_rows)
        if resolve is not None:
            monkeypatch.setattr(_hybrid, "_events_on_rows", resolve)
        runs[label] = _rollout(engine, attitude_gain)
    states, events = runs["whole batch"]
    assert events[:, 2].sum() > 20 and events[:, 1].sum() > 20  # jerks and slack events in many rows
    assert np.all(np.isfinite(states))
    for label in ("floats", "arrays"):
        if engine == "numpy":  # elementwise IEEE arithmetic: the same bits in any batch
            np.testing.assert_array_equal(runs[label][0], states, err_msg=label)
            np.testing.assert_array_equal(runs[label][1], events, err_msg=label)
        else:  # torch's vectorised sqrt differs from the scalar one in the last bit, by lane
            np.testing.assert_allclose(runs[label][0], states, rtol=0, atol=1e-12, err_msg=label)
            np.testing.assert_allclose(runs[label][1], events, rtol=0, atol=1e-12, err_msg=label)


def test_slack_step_is_the_cable_rk4_step_bit_for_bit():
    from slungload_gym._kernel import cable_rk4_step

    rng = np.random.default_rng(0)
    for _ in range(20000):
        a = (rng.uniform(-30.0, 30.0, 3) * 10.0 ** rng.uniform(-3.0, 1.0, 3)).tolist()
        z = rng.uniform(-1.0, 1.0, 6).tolist()
        h = float(rng.uniform(0.0, 0.01) * 10.0 ** rng.uniform(-10.0, 0.0))
        general = cable_rk4_step(a, z, h, 1.0 / 0.9, 0.0)
        slack = _hybrid._CableModel(tuple(a), 0.9).step(tuple(z), h, 0.0)
        assert [x.hex() for x in slack] == [x.hex() for x in general]
