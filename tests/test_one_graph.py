"""One compiled call per step (issue 21 item 2): with ``compile=True`` and the counter-based
draws (``episode_draws="counter"``) the torch engine's whole step, autoreset included (the Philox
draws of the new episodes and their ``where`` into the done rows), is one graph compiled with
``fullgraph=True``, in NEXT_STEP, SAME_STEP and DISABLED.

The physics is checked against two independent implementations of the same step and draws: the
numpy vector env (host numpy, its own autoreset, the episodes drawn only for the rows that reset)
and the eager torch engine (host autoreset, draws gathered by index); a single env seeded s + i
must equal sub-env i. A reset that wrote the wrong rows, drew another episode index or kick
counter, or skipped the scheduled impulses at t <= 0 differs by far more than 1e-12.

Every compiled env here has N = 6 and one of three option sets. The suite compiles four graphs
at N = 6 (the lag with every disturbance in each mode, the square in NEXT_STEP) and one more at
N = 64 for the compacted draws; ``SLUNGLOAD_FULL_TESTS=1`` adds the other five (option set, mode)
pairs."""

from __future__ import annotations

import os

import numpy as np
import pytest

from slungload_gym import SlungLoadVectorEnv

torch = pytest.importorskip("torch")
from slungload_gym import torch_program  # noqa: E402
from slungload_gym.torch_env import TorchSlungLoadVectorEnv  # noqa: E402
from test_counter_draws import CONFIGS as COUNTER_CONFIGS, single_envs_follow_sub_envs  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TOL = 1e-12
N = 6
STEPS = 300
MODES = ("next_step", "same_step", "disabled")
# Hover with drawn targets, the lag with every disturbance (drawn gains and masses, battery drain,
# wind on both bodies, scheduled and random kicks) and the square: test_counter_draws' options,
# the first scheduled kick moved to t = 0, so that every reset applies it.
CONFIGS = {name: COUNTER_CONFIGS[name] for name in ("hover", "lag-disturbed", "square")}
CONFIGS["lag-disturbed"] = dict(CONFIGS["lag-disturbed"], impulses=[
    {"time": 0.0, "body": "load", "delta_velocity": (0.3, 0.0, 0.1)},
    {"time": 0.3, "body": "quad", "delta_velocity": (0.0, -0.4, 0.0)}])
LIMIT = 40  # episode length: truncations every 40 steps besides the terminations


def _options(name: str, mode: str) -> dict:
    return dict(CONFIGS[name], episode_draws="counter", observation_dtype=np.float64, max_episode_steps=LIMIT,
                autoreset_mode=mode)


_COMPILED: dict = {}


def _compiled(name: str, mode: str, n: int = N) -> TorchSlungLoadVectorEnv:
    """The process's compiled env of `name`, `mode` and `n` (one per option set: each compiles a graph)."""
    if (name, mode, n) not in _COMPILED:
        env = TorchSlungLoadVectorEnv(n, compile=True, **_options(name, mode))
        if not env.compiled:
            pytest.skip("no C++ compiler for torch.compile")
        _COMPILED[name, mode, n] = env
    return _COMPILED[name, mode, n]


def _numpy(value):
    return value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)


def _difference(a: dict, b: dict) -> float:
    """The largest difference between two infos' common non-mask values (the dtypes' kinds equal)."""
    worst = 0.0
    assert set(a) == set(b), set(a) ^ set(b)
    for key, value in a.items():
        if key.startswith("_") or key in ("final_obs", "final_info"):
            continue
        x, y = _numpy(value), _numpy(b[key])
        assert x.dtype.kind == y.dtype.kind, key
        worst = max(worst, float(np.abs(x.astype(np.float64) - y.astype(np.float64)).max()))
    return worst


def _step_difference(results: list, envs: list, mode: str) -> float:
    """The largest difference of the compiled env's step results (first) from the others'."""
    worst = 0.0
    first = results[0]
    for other, env in zip(results[1:], envs[1:]):
        np.testing.assert_array_equal(_numpy(first[2]), _numpy(other[2]))  # terminated
        np.testing.assert_array_equal(_numpy(first[3]), _numpy(other[3]))  # truncated
        for a, b in zip(first[:2], other[:2]):
            worst = max(worst, float(np.abs(_numpy(a) - _numpy(b)).max()))
        worst = max(worst, float(np.abs(_numpy(envs[0].state) - _numpy(env.state)).max()), _difference(first[4], other[4]))
        if mode == "same_step" and "final_obs" in other[4]:
            done = _numpy(other[2]) | _numpy(other[3])
            final = _numpy(first[4]["final_obs"])[done]
            theirs = np.stack(other[4]["final_obs"][done]) if isinstance(env, SlungLoadVectorEnv) \
                else _numpy(other[4]["final_obs"])[done]
            worst = max(worst, float(np.abs(final - theirs).max()))
            np.testing.assert_array_equal(_numpy(first[4]["_final_obs"]), done)
            for i in np.flatnonzero(done):  # the ended episode's info (its load mass, tension, ...)
                row = {k: _numpy(v)[i] for k, v in first[4]["final_info"].items() if not k.startswith("_")}
                if isinstance(env, SlungLoadVectorEnv):
                    theirs = {k: v[i] for k, v in other[4]["final_info"].items() if not k.startswith("_")}
                else:
                    theirs = {k: _numpy(v)[i] for k, v in other[4]["final_info"].items() if not k.startswith("_")}
                worst = max(worst, _difference(row, theirs))
    return worst


# Each (options, mode) pair compiles its own graph (1.5-4 minutes cold on a 2-core machine), so the
# suite runs the lag with every disturbance in all three modes (the graphs the call-count and
# explain tests need anyway) and the square (no lag: the other integrator, a task) in NEXT_STEP;
# SLUNGLOAD_FULL_TESTS=1 runs every pair.
FULL = os.environ.get("SLUNGLOAD_FULL_TESTS") == "1"
PAIRS = [(name, mode) for name in sorted(CONFIGS) for mode in MODES
         if FULL or name == "lag-disturbed" or (name, mode) == ("square", "next_step")]


@pytest.mark.parametrize(("name", "mode"), PAIRS)
def test_one_graph_equals_the_numpy_and_the_eager_engines_through_autoresets(name, mode):
    _assert_engines_agree(name, mode, N)


def test_the_compacted_draws_equal_the_numpy_and_the_eager_engines():
    """At N = 64 a one-graph step draws fresh episodes for only N // 8 = 8 rows while no more
    than 8 rows reset (a torch.cond inside the graph; all 64 at the truncations, where every row
    ends at once): both branches, through 300 steps."""
    _assert_engines_agree("lag-disturbed", "next_step", 64)


def _assert_engines_agree(name: str, mode: str, n: int) -> None:
    compiled = _compiled(name, mode, n)
    envs = [compiled, SlungLoadVectorEnv(n, **_options(name, mode)), TorchSlungLoadVectorEnv(n, **_options(name, mode))]
    resets = [env.reset(seed=11) for env in envs]
    worst = max(float(np.abs(_numpy(resets[0][0]) - _numpy(r[0])).max()) for r in resets[1:])
    rng, ends = np.random.default_rng(4), 0
    for _ in range(STEPS):
        action = 0.6 * rng.uniform(-1.0, 1.0, (n, 3))
        results = [envs[0].step(torch.as_tensor(action)), envs[1].step(action), envs[2].step(torch.as_tensor(action))]
        worst = max(worst, _step_difference(results, envs, mode))
        done = _numpy(results[1][2]) | _numpy(results[1][3])
        ends += int(done.sum())
        if mode == "disabled" and done.any():
            resets = [env.reset(options={"reset_mask": done if i == 1 else torch.as_tensor(done)})
                      for i, env in enumerate(envs)]
            worst = max(worst, *(float(np.abs(_numpy(resets[0][0]) - _numpy(r[0])).max()) for r in resets[1:]))
    assert ends >= 3 * n, ends  # several autoresets of every row (terminations and truncations)
    assert worst <= TOL, worst


def test_a_single_env_seeded_s_plus_i_equals_sub_env_i_of_the_one_graph_step():
    """SAME_STEP (the single env resets in the same call, as its TimeLimit'd loop does)."""
    venv, seed = _compiled("lag-disturbed", "same_step"), 20
    kwargs = {k: v for k, v in _options("lag-disturbed", "same_step").items()
              if k not in ("max_episode_steps", "autoreset_mode")}
    episodes = single_envs_follow_sub_envs(venv, kwargs, seed, LIMIT, numpy_actions=False, steps=STEPS, scale=0.6)
    assert episodes >= 2 * N, episodes


@pytest.mark.parametrize("mode", MODES)
def test_each_step_is_exactly_one_compiled_call_and_no_host_autoreset(mode, monkeypatch):
    env = _compiled("lag-disturbed", mode)
    env.reset(seed=3)
    env.step(torch.zeros(N, 3))  # (the first call compiles, then binds the compiled step itself)
    calls = []
    one_graph = env._one_graph

    def counted(*args):
        calls.append(1)
        return one_graph(*args)

    def refused(*args, **kwargs):
        raise AssertionError("a host autoreset or a second kernel ran")

    monkeypatch.setattr(env, "_one_graph", counted)
    for name in ("_kernel", "_reset_step", "_refresh", "_reset_rows"):
        monkeypatch.setattr(env, name, refused)
    monkeypatch.setattr(env._draws, "episodes", refused)
    rng, steps, ends = np.random.default_rng(0), 0, 0
    with torch._dynamo.config.patch(error_on_recompile=True):
        for _ in range(120):
            _, _, terminated, truncated, _ = env.step(torch.as_tensor(rng.uniform(-1.0, 1.0, (N, 3))))
            steps += 1
            done = terminated | truncated
            ends += int(done.sum())
            if mode == "disabled" and bool(done.any()):
                monkeypatch.undo()  # (a reset draws on the host: not a step)
                env.reset(options={"reset_mask": done})
                monkeypatch.setattr(env, "_one_graph", counted)
                for name in ("_kernel", "_reset_step", "_refresh", "_reset_rows"):
                    monkeypatch.setattr(env, name, refused)
                monkeypatch.setattr(env._draws, "episodes", refused)
    assert ends >= N and len(calls) == steps, (ends, len(calls), steps)


@pytest.mark.parametrize("mode", MODES)
def test_dynamo_explain_finds_no_graph_break_in_the_one_graph_step(mode):
    env = _compiled("lag-disturbed", mode)
    env.reset(seed=3)
    env.step(torch.zeros(N, 3))  # binds the env's step (numbers and start numbers) to the graph
    program = next(p for p in torch_program.PROGRAMS.values()
                   if any(g.mode == mode and g.started for g in p.one_graphs.values())
                   and p.structure == torch_program.model_variant(env)[0])
    graph = next(g for g in program.one_graphs.values() if g.mode == mode and g.kicks)
    numbers = torch_program.env_numbers(env, env._cfg.params.quad_mass, env._cfg.params.cable_length)
    start = torch.tensor(torch_program.StartConfig.numbers(env._cfg), dtype=torch.float64)
    tensors = (env._state, env._parameter_table(), (env._draws.word_table(), env._draws.episode),
               torch.zeros(3, N, dtype=torch.float64), env._obs) + ((env._needs_reset,) if mode == "next_step" else ())
    explanation = torch._dynamo.explain(graph.function)(numbers, start, *tensors)
    assert explanation.graph_break_count == 0, explanation.break_reasons
    assert explanation.graph_count == 1
