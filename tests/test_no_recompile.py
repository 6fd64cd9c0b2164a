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

from slungload_gym import torch_program  # noqa: E402
from slungload_gym.torch_env import TorchSlungLoadVectorEnv  # noqa: E402

TOL = 1e-12
# The lag with wind on the load and a random load mass: the variant every env below shares
# (autoreset disabled: the ended rows are reset by hand, so that only the step kernel compiles).
BASE = dict(observation_dtype=np.float64, attitude_gain=(2.0, 3.0), wind_force=(0.3, -0.2, 0.0),
            load_mass=(0.15, 0.25), autoreset_mode="disabled")
# Other numbers of the same variant: the attitude gain, reward weights, the control period, the
# masses, the wind, the limits and the episode length.
OTHER_NUMBERS = [
    {},
    dict(attitude_gain=4.5, position_weight=2.0, effort_weight=0.3, alive_bonus=2.0),
    dict(control_period=0.03, wind_force=(-0.5, 0.4, 0.2), load_mass=(0.3, 0.4)),
    dict(max_cable_angle=0.5, max_position_error=2.0, max_episode_steps=7, initial_position_range=0.2),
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


def _graphs() -> int:
    return torch._dynamo.utils.counters["stats"]["unique_graphs"]


def test_other_numbers_and_sizes_reuse_the_compiled_graph_and_a_structural_option_selects_another():
    if not TorchSlungLoadVectorEnv(2, compile=True, **BASE).compiled:
        pytest.skip("no C++ compiler for torch.compile")
    assert _rollout_difference(4, OTHER_NUMBERS[0]) <= TOL  # compiles the variant at N = 4 (fixed N)
    graphs = _graphs()
    with torch._dynamo.config.patch(error_on_recompile=True):  # a recompile raises
        for options in OTHER_NUMBERS[1:]:
            assert _rollout_difference(4, options) <= TOL, options
    assert _graphs() == graphs  # other numbers: not one more graph
    # Another size compiles the variant once more, with N dynamic; every further size and
    # numbers reuse that graph.
    assert _rollout_difference(7, OTHER_NUMBERS[1]) <= TOL
    graphs = _graphs()
    with torch._dynamo.config.patch(error_on_recompile=True):
        for n, options in zip((13, 32, 5), OTHER_NUMBERS[2:] + OTHER_NUMBERS[:1]):
            assert _rollout_difference(n, options) <= TOL, (n, options)
    assert _graphs() == graphs
    variant = torch_program.model_variant(TorchSlungLoadVectorEnv(4, compile=True, **BASE))
    # Structural options select another graph (not compiled here: a cold compile each).
    for structural in (dict(attitude_gain=None), dict(wind_force=(0.0, 0.0, 0.0)), dict(task="circle"),
                       dict(battery_drain_rate=0.01), dict(substeps=2)):
        assert torch_program.model_variant(TorchSlungLoadVectorEnv(4, compile=True, **BASE | structural)) != variant
    assert torch_program.model_variant(TorchSlungLoadVectorEnv(4, compile=True, dtype=torch.float32, **BASE)) != variant


# Every number the step reads away from its default: the view must carry each of them.
EVERY_NUMBER = dict(attitude_gain=3.0, params=None, control_period=0.03, battery_drain_rate=0.3,
                    min_thrust_efficiency=0.9, wind_force=(0.4, -0.3, 0.2), quad_wind_force=(-0.2, 0.1, 0.3),
                    impulses=[{"time": 0.06, "body": "load", "delta_velocity": (0.5, 0.0, 0.2)},
                              {"time": 0.12, "body": "quad", "delta_velocity": (0.0, -0.4, 0.1)}],
                    position_weight=1.7, velocity_weight=0.3, swing_weight=0.6, effort_weight=0.2, alive_bonus=1.5,
                    max_cable_angle=0.7, max_position_error=2.5, horizontal_force_ratio=0.8,
                    vertical_force_ratio=(0.1, 2.2), observation_velocity_bound=40.0)
TASK_NUMBERS = [dict(task="square", task_kwargs=dict(waypoints=[[0.0, 0.0, 0.5], [0.3, -0.2, 0.6]],
                                                     segment_duration=0.09)),
                dict(task="circle", task_kwargs=dict(radius=0.7, period=3.0)), dict(task="velocity")]


def _reported(state, result) -> tuple:
    from slungload_gym.bodies import flatten

    return (flatten(state.x) + result.observation + result.reward_terms + result.reference_position
            + (result.reward, result.tension, result.termination, result.thrust_efficiency, result.inside))


@pytest.mark.parametrize("task", TASK_NUMBERS, ids=lambda t: t["task"])
@pytest.mark.parametrize("engine", ["numpy", "torch"])
def test_the_step_on_the_configs_numbers_as_data_equals_the_step_on_the_config(task, engine):
    # The step reading StepConfig.view of the numbers (0-d tensors, as a compiled kernel reads
    # them, or a numpy array) gives the same bits as the step reading the config itself, through
    # the scheduled kicks, the battery's drain, the task's reference and the termination.
    from slungload_gym import functional
    from slungload_gym.bodies import flatten, unflatten
    from slungload_gym.config import StepConfig
    from slungload_gym.functional import EpisodeState

    options = {key: value for key, value in (EVERY_NUMBER | task).items() if value is not None}
    env = TorchSlungLoadVectorEnv(6, **options)
    env.reset(seed=4)
    cfg, state, params, ops = env._cfg, env.episode_state, env._params, env.ops
    numbers = StepConfig.numbers(cfg)
    if engine == "numpy":
        from slungload_gym._ops import ARRAY_OPS as ops

        def rows(value):
            return value.numpy() if isinstance(value, torch.Tensor) else value

        state = EpisodeState(unflatten(tuple(rows(c) for c in flatten(state.x))), rows(state.step).astype(np.int64),
                             rows(state.impulse_pointer))
        params = params._replace(load_mass=rows(params.load_mass), attitude_gain=rows(params.attitude_gain),
                                 task_params=tuple(rows(q) for q in params.task_params))
        numbers = np.array(numbers)
    else:
        numbers = torch.tensor(numbers, dtype=torch.float64)
    view = StepConfig.view(StepConfig.structure(cfg), numbers)
    rng = np.random.default_rng(0)
    by_config, by_view = state, state
    for _ in range(8):
        action = tuple(rng.uniform(-1.0, 1.0, (3, 6)))
        if engine == "torch":
            action = tuple(torch.as_tensor(a) for a in action)
        by_config, result = functional.step(cfg, by_config, params, action, ops)
        by_view, view_result = functional.step(view, by_view, params, action, ops)
        for a, b in zip(_reported(by_config, result), _reported(by_view, view_result)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(by_config.impulse_pointer), np.asarray(by_view.impulse_pointer))
