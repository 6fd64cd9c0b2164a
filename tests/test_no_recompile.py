"""One compile per model variant (issue 21 item 5): the torch engine's compiled kernels take the
configuration's numbers and N as data, so that further envs with other numbers or sizes in the
same process reuse the compiled graph, and only a structural option (attitude loop, cable model,
task kind, disturbances on or off, dtype) selects another one.

Each reused graph must also compute the physics of its own numbers: every compiled env here
equals the eager engine built with the same options to 1e-12 (a number baked into the graph as a
constant of the first env would not)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from slungload_gym import torch_env  # noqa: E402
from slungload_gym.torch_env import TorchSlungLoadVectorEnv  # noqa: E402

TOL = 1e-12
# The lag with wind on the load and a random load mass: the variant every env below shares
# (autoreset disabled: the ended rows are reset by hand, so that only the step kernel compiles).
BASE = dict(observation_dtype=np.float64, attitude_gain=(2.0, 3.0), wind_force=(0.3, -0.2, 0.0),
            load_mass=(0.15, 0.25), autoreset_mode="disabled")
# Other numbers of the same variant: the attitude gain, reward weights, the control period, the
# masses, the wind, the limits and the episode length, each at another N.
OTHERS = [
    (4, {}),
    (7, dict(attitude_gain=4.5, position_weight=2.0, effort_weight=0.3, alive_bonus=2.0)),
    (13, dict(control_period=0.03, wind_force=(-0.5, 0.4, 0.2), load_mass=(0.3, 0.4))),
    (32, dict(max_cable_angle=0.5, max_position_error=2.0, max_episode_steps=7, initial_position_range=0.2)),
]
STEPS = 10


def _rollout_difference(n: int, options: dict) -> float:
    """The largest difference between the compiled env and the eager one built with `options`
    over STEPS random steps (observations, rewards, flags, states, the tension)."""
    compiled, eager = (TorchSlungLoadVectorEnv(n, compile=flag, **BASE | options) for flag in (True, False))
    assert compiled.compiled
    worst = 0.0
    for env_obs in zip(compiled.reset(seed=5)[0], eager.reset(seed=5)[0]):
        worst = max(worst, float((env_obs[0] - env_obs[1]).abs().max()))
    rng = np.random.default_rng(n)
    for _ in range(STEPS):
        action = torch.as_tensor(rng.uniform(-1.0, 1.0, (n, 3)))
        a, b = compiled.step(action), eager.step(action)
        for x, y in zip(a[:4], b[:4]):
            worst = max(worst, float((x.double() - y.double()).abs().max()))
        worst = max(worst, float((compiled.state - eager.state).abs().max()),
                    float((a[4]["tension"] - b[4]["tension"]).abs().max()))
        ended = b[2] | b[3]
        if bool(ended.any()):
            for env in (compiled, eager):
                env.reset(options={"reset_mask": ended})
    return worst


def test_other_numbers_and_sizes_reuse_the_compiled_graph_and_a_structural_option_selects_another():
    if not TorchSlungLoadVectorEnv(2, compile=True, **BASE).compiled:
        pytest.skip("no C++ compiler for torch.compile")
    first_n, first_options = OTHERS[0]
    assert _rollout_difference(first_n, first_options) <= TOL  # compiles the variant (the one cold compile)
    graphs = torch._dynamo.utils.counters["stats"]["unique_graphs"]
    with torch._dynamo.config.patch(error_on_recompile=True):  # a recompile raises
        for n, options in OTHERS[1:]:
            assert _rollout_difference(n, options) <= TOL, (n, options)
    assert torch._dynamo.utils.counters["stats"]["unique_graphs"] == graphs  # not one more graph
    programs = {torch_env._program_key(TorchSlungLoadVectorEnv(n, compile=True, **BASE | o)) for n, o in OTHERS}
    assert len(programs) == 1
    # Structural options select another graph (not compiled here: a second cold compile).
    for structural in (dict(attitude_gain=None), dict(wind_force=(0.0, 0.0, 0.0)), dict(task="circle"),
                       dict(battery_drain_rate=0.01)):
        assert torch_env._program_key(TorchSlungLoadVectorEnv(4, compile=True, **BASE | structural)) not in programs
    assert torch_env._program_key(TorchSlungLoadVectorEnv(4, compile=True, dtype=torch.float32, **BASE)) \
        not in programs
