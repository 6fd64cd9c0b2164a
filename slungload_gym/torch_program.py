"""The torch engine's compiled programs: the pure kernels a step runs (:func:`step_rows`,
:func:`refresh_rows`, and the one-graph steps of :class:`Program` that also draw and scatter the
new episodes), the info layout they return (:class:`InfoLayout`), and the process's table of
compiled model variants (:data:`PROGRAMS`, one :class:`Program` per model variant and size regime).

:class:`~slungload_gym.torch_env.TorchSlungLoadVectorEnv` binds them (:func:`kernels`,
:func:`bind_one_graph`); this module does not import it. Importing it imports torch.
"""

from __future__ import annotations

import functools
import math
import shutil
import sys
import time
import types
import warnings
from typing import Any, NamedTuple

import torch

from . import counter_rng, episode_start, functional
from ._ops import torch_ops
from .bodies import flatten, unflatten
from .config import EnvConfig, StepConfig
from .functional import EpisodeParams, EpisodeState, StepResult
from .tasks import CircleTask, HoverTask, SquareTask, VelocityTask

__all__ = ["PARAMETER_KEYS", "EPISODE_PARAMETER", "CONFIGURATION_KEYS", "CONFIGURATION_VALUE", "InfoLayout",
           "constant_rows", "observation_table", "KernelArgs", "step_rows", "refresh_rows", "Program", "PROGRAMS",
           "model_variant", "env_numbers", "kernels", "kernel_params", "announce_first_call", "own_code",
           "have_cpp_compiler", "row_mask"]

PARAMETER_KEYS = ("load_mass", "attitude_gain")  # info keys that are EpisodeParams fields
EPISODE_PARAMETER = "episode parameter"  # marks them in a kernel's info (see InfoLayout.convert)
CONFIGURATION_KEYS = {"reward_alive": "alive_bonus"}  # info keys that are numbers of the configuration
CONFIGURATION_VALUE = "configuration value"  # marks them in a kernel's info (see InfoLayout.convert)
def have_cpp_compiler() -> bool:
    return any(shutil.which(name) for name in ("c++", "g++", "clang++"))

class InfoLayout:
    """The info values' kinds (``INFO_SPEC``) as a kernel converts them: (N,) or (N, k) tensors
    of the engine's dtype (int64 for kind "i"). Structural (one per compiled model variant): the
    configuration and N come with each call.

    Values that are Python numbers for the configuration stay numbers, so that a compiled step
    does not write them out every step; the episode parameters themselves (the load mass, the
    attitude gain) are ``EPISODE_PARAMETER`` (a compiled step that returned its own input would
    rebuild it as a view on every call) and the configuration's own numbers (the alive bonus,
    data in a compiled step) ``CONFIGURATION_VALUE``: :meth:`_TensorInfo.publish` turns them
    into tensors."""

    def __init__(self, kinds: dict[str, str], dtype: torch.dtype, device: torch.device) -> None:
        self.kinds, self.dtype, self.device = kinds, dtype, device

    def _row(self, value: Any, dtype: torch.dtype, n: Any) -> torch.Tensor:
        tensor = value.to(dtype) if isinstance(value, torch.Tensor) else torch.as_tensor(value, dtype=dtype,
                                                                                           device=self.device)
        return torch.broadcast_to(tensor, (n,))

    def convert(self, config: Any, result: StepResult, params: EpisodeParams, ops: Any, n: Any) -> dict[str, Any]:
        """The info values of `result` (:func:`functional.info_values`) as the kernel's info (pure)."""
        info: dict[str, Any] = {}
        for (key, kind), value in zip(self.kinds.items(), functional.info_values(config, params, result, ops)):
            dtype = torch.int64 if kind == "i" else self.dtype
            parts = value if kind == "v" else (value,)
            if key in CONFIGURATION_KEYS:
                info[key] = CONFIGURATION_VALUE
            elif key in PARAMETER_KEYS and value is getattr(params, key) and value.dtype == dtype \
                    and value.shape == (n,):
                info[key] = EPISODE_PARAMETER
            elif not any(isinstance(c, torch.Tensor) for c in parts):
                info[key] = tuple(int(c) if kind == "i" else float(c) for c in parts) if kind == "v" \
                    else (int(value) if kind == "i" else float(value))
            else:
                info[key] = torch.stack([self._row(c, dtype, n) for c in value], dim=1) if kind == "v" \
                    else self._row(value, dtype, n)
        return info

    def merge(self, rows: torch.Tensor, info: dict[str, Any], fresh: dict[str, Any], n: Any) -> dict[str, Any]:
        """The kernel info `info` with the rows `rows` (0/1) taken from `fresh` (pure)."""
        merged = {}
        for key, value in info.items():
            new = fresh[key]
            if not isinstance(value, torch.Tensor) and not isinstance(new, torch.Tensor) and new == value:
                merged[key] = value
                continue
            kind = self.kinds[key]
            value, new = (v if isinstance(v, torch.Tensor) else constant_rows(kind, v, n, self.dtype, self.device) for v in (value, new))
            merged[key] = torch.where(row_mask(rows, value) != 0.0, new, value)
        return merged



def constant_rows(kind: str, value: Any, n: Any, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """A number (kind "f" or "i") or a tuple of numbers (kind "v") of an info as its (n,) or
    (n, k) rows: expanded (stride 0, read-only), int64 for kind "i", else `dtype`."""
    base = torch.as_tensor(value if kind == "v" else (value,), dtype=torch.int64 if kind == "i" else dtype,
                           device=device)
    return base.expand(n, len(base)) if kind == "v" else base.expand(n)


def observation_table(components: tuple, bounds: tuple, obs_dtype: torch.dtype, n: Any,
                       finite: torch.Tensor | None = None, old_obs: torch.Tensor | None = None) -> torch.Tensor:
    """The (N, D) observation from its components, clamped to its Box bounds (low and high per
    column: floats, or 0-d tensors in a compiled kernel) and cast to `obs_dtype`; where `finite`
    is False, `old_obs`'s row. Column by column, so that a compiled step writes the observation
    in its main loop (no second pass, no mask stored)."""
    columns = []
    for i, (c, low, high) in enumerate(zip(components, *bounds)):
        column = torch.clamp(torch.broadcast_to(c, (n,)), low, high).to(obs_dtype)
        columns.append(column if finite is None else torch.where(finite, column, old_obs[:, i]))
    return torch.stack(columns, dim=1)


class KernelArgs(NamedTuple):
    """What a kernel reads besides its tensors: the step's configuration (an :class:`EnvConfig`,
    or a :class:`~slungload_gym.config.StepConfig` of data in a compiled kernel), the info
    layout, the observation's bounds and dtype, the episode length and the ops namespace."""

    config: Any
    layout: InfoLayout
    bounds: tuple
    max_steps: Any
    ops: Any
    obs_dtype: torch.dtype


def step_rows(args: KernelArgs, state: EpisodeState, params: EpisodeParams, action: torch.Tensor,
               old_obs: torch.Tensor, random_kicks: Any, rows: torch.Tensor | None = None) -> tuple:
    """The pure part of a step (what ``compile=True`` compiles): the step, the observation
    (the old one where not finite), reward, flags and info values. `state` is packed (x the
    (D, N) table), `action` is (3, N). `rows` (NEXT_STEP): the sub-envs just reset, which keep
    their fresh state and report its first observation with reward 0 and flags False, in the
    same single evaluation.

    Row masks go in as 0/1 rows of the engine's dtype, and the flags (terminated, truncated,
    done) come out as one (3, N) table of them, which :meth:`step` compares to bools:
    inductor's CPU code loads, stores and combines bool tensors element by element (on AVX2
    a bool output of N = 65536 took 0.9 ms, a float one 0.08 ms)."""
    n = state.x.shape[1]
    state = state._replace(x=unflatten(state.x.unbind(0)))
    fresh = None if rows is None else rows != 0.0
    new_state, result = functional.step(args.config, state, params, tuple(action.unbind(0)), args.ops, random_kicks,
                                        fresh=fresh)
    obs = observation_table(result.observation, args.bounds, args.obs_dtype, n, result.finite, old_obs)
    reward = torch.broadcast_to(result.reward, (n,)).to(args.ops.dtype)
    zero = torch.zeros_like(reward)
    one = zero + 1.0
    terminated = torch.where(torch.broadcast_to(result.termination != 0, (n,)), one, zero)
    truncated = torch.where(new_state.step >= args.max_steps, one, zero)
    if fresh is not None:
        reward, terminated, truncated = (torch.where(fresh, zero, v) for v in (reward, terminated, truncated))
    flags = torch.stack([terminated, truncated, torch.maximum(terminated, truncated)])
    info = args.layout.convert(args.config, result, params, args.ops, n)
    return new_state._replace(x=torch.stack(flatten(new_state.x))), obs, reward, flags, info


def refresh_rows(args: KernelArgs, state: EpisodeState, params: EpisodeParams, rows: torch.Tensor,
                  obs: torch.Tensor, info: dict) -> tuple:
    """Observation and info of the fresh episodes in `rows` (0/1, `state` packed), merged into
    obs and info (pure; compiled with ``compile=True``)."""
    n = state.x.shape[1]
    fresh = functional.observe(args.config, state._replace(x=unflatten(state.x.unbind(0))), params, args.ops)
    obs = torch.where(rows[:, None] != 0.0, observation_table(fresh.observation, args.bounds, args.obs_dtype, n), obs)
    return obs, args.layout.merge(rows, info, args.layout.convert(args.config, fresh, params, args.ops, n), n)


_KERNELS = ("step", "step with resets", "reset observation")  # as kernels returns them (after the env)


class Program:
    """The compiled kernels of one model variant (:func:`model_variant`) at one N, or at every N
    (`static` False: N a dynamic dimension), shared by every env of the process with that variant,
    whatever its numbers: each kernel takes the env's numbers (the configuration's
    :class:`~slungload_gym.config.StepConfig` numbers, the observation bounds, the episode length,
    M and L) as one 1-D float64 tensor (:func:`_program_key` says which program an env gets)."""

    def __init__(self, structure: tuple, cfg: EnvConfig, dtype: torch.dtype, device: torch.device,
                 obs_dtype: torch.dtype, static: bool) -> None:
        self.structure, self.obs_dim, self.obs_dtype, self.static = structure, cfg.obs_dim, obs_dtype, static
        self.ops = torch_ops(device, dtype)
        self.layout = InfoLayout(dict(functional.info_spec(cfg)), dtype, device)
        # On CPU the C++ wrapper saves about 10 µs of Python per call (N = 256), same compile time.
        # The numbers are loads where constants were: inductor's CPU heuristic would store an
        # intermediate after 12 reads (50 ops), splitting the fused step into more loops through
        # memory (step kernel 1.2x slower at N = 4096); with these limits it fuses as before (with
        # the attitude loop: lag kernel 1.96 -> 1.77 ms at N = 4096). Not for the refresh: there
        # they change the last bits of the compiled rollouts (compiled_hash).
        wrapper = {"cpp_wrapper": True} if device.type == "cpu" else {}
        limits = _FUSION_LIMITS
        self.kernels = tuple(torch.compile(own_code(method), dynamic=False, options={**wrapper, **fusion})
                             for method, fusion in ((self._step, limits), (self._step, limits),
                                                    (self._refresh, {})))  # own dynamo cache each
        self.started = [False] * len(self.kernels)
        self.wrapper = wrapper  # (the one-graph steps' options)
        self.one_graphs: dict[tuple, OneGraphStep] = {}

    def _args(self, numbers: torch.Tensor, params: Any) -> tuple[KernelArgs, EpisodeParams]:
        """The kernel's arguments read from `numbers` (:func:`env_numbers`' layout), and the
        episode parameters: `params` with M and L from the numbers where None, or, `params` a
        (P, N) table, its rows (m, k̄ with the lag, the task's)."""
        d = self.obs_dim
        bounds = (tuple(numbers[i] for i in range(d)), tuple(numbers[d + i] for i in range(d)))
        max_steps, quad_mass, cable_length = numbers[2 * d], numbers[2 * d + 1], numbers[2 * d + 2]
        config = StepConfig.view(self.structure, numbers[2 * d + 3:])
        if isinstance(params, torch.Tensor):
            rows = params.unbind(0)
            first = 2 if config.lagged else 1
            params = EpisodeParams(None, rows[0], None, rows[1] if config.lagged else None, tuple(rows[first:]))
        params = params._replace(quad_mass=quad_mass if params.quad_mass is None else params.quad_mass,
                                 cable_length=cable_length if params.cable_length is None else params.cable_length)
        return KernelArgs(config, self.layout, bounds, max_steps, self.ops, self.obs_dtype), params

    def _step(self, numbers: torch.Tensor, state: EpisodeState, params: EpisodeParams, action: torch.Tensor,
              old_obs: torch.Tensor, random_kicks: Any, rows: torch.Tensor | None = None) -> tuple:
        args, params = self._args(numbers, params)
        return step_rows(args, state, params, action, old_obs, random_kicks, rows)

    def _refresh(self, numbers: torch.Tensor, state: EpisodeState, params: EpisodeParams, rows: torch.Tensor,
                 obs: torch.Tensor, info: dict) -> tuple:
        args, params = self._args(numbers, params)
        return refresh_rows(args, state, params, rows, obs, info)

    def one_graph(self, mode: str, kicks: bool, start: tuple) -> "OneGraphStep":
        """The one-graph step of autoreset `mode` ("next_step", "same_step", "disabled"), with
        random kicks or not, for episode starts of structure `start` (:meth:`StartConfig.structure`),
        made (not yet compiled) at its first request."""
        key = (mode, kicks, start)
        if key not in self.one_graphs:
            self.one_graphs[key] = OneGraphStep(self, mode, kicks, start)
        return self.one_graphs[key]


_FUSION_LIMITS = {"realize_acc_reads_threshold": 200, "realize_opcount_threshold": 200}
PROGRAMS: dict[tuple, Program] = {}  # the process's compiled model variants, by _program_key


def model_variant(env: Any) -> tuple:
    """What selects a compiled graph besides N: the step's structure, the engine's dtype and
    device, and the observation dtype."""
    return (StepConfig.structure(env._cfg), env.dtype, env.device, env.obs_dtype)


def _program_key(env: Any) -> tuple:
    """(model variant, N) for the first size of a variant in the process, and for N = 1 (a size
    dynamo specialises): a graph of fixed N, the fastest (a graph of dynamic N keeps some
    intermediates in memory: its step took 1.15-1.3x as long at N = 4096); (model variant, None),
    N dynamic, for every further size: one more compile, then any N reuses it."""
    variant, n = model_variant(env), env.num_envs
    if (variant, n) in PROGRAMS or n == 1 or not any(key[0] == variant and key[1] != 1 for key in PROGRAMS):
        return variant, n
    return variant, None


def env_numbers(env: Any, quad_mass: Any, cable_length: Any) -> torch.Tensor:
    """`env`'s numbers as a compiled kernel reads them (:meth:`Program._args`): the observation's
    low and high bounds, the episode length, M and L (NaN where tensors of the episode), then
    :meth:`StepConfig.numbers`."""
    low, high = env._obs_bounds
    own = tuple(value if type(value) is float else math.nan for value in (quad_mass, cable_length))
    values = (*low, *high, float(env.max_episode_steps), *own, *StepConfig.numbers(env._cfg))
    return torch.tensor(values, dtype=torch.float64, device=env.device)


def kernels(env: Any, compile: bool) -> tuple:
    """`env`'s step, refresh and reset-step kernels (eager, or its model variant's compiled
    kernels bound to its numbers, behind :func:`announce_first_call`), whether they are compiled, and
    the :class:`Program` (None where eager)."""
    args = KernelArgs(env._cfg, env._infos.layout, env._obs_bounds, env.max_episode_steps, env.ops, env.obs_dtype)
    eager = (functools.partial(step_rows, args), functools.partial(refresh_rows, args),
             functools.partial(step_rows, args))
    if compile and env._cfg.hybrid:
        warnings.warn("compile=True with cable_model='hybrid': locating slack and jerk events takes host-side "
                      "decisions (graph breaks, minute-long compiles); running eager", RuntimeWarning, stacklevel=3)
        return (*eager, False, None)
    if not compile:
        return (*eager, False, None)
    if env.device.type == "cpu" and not have_cpp_compiler():
        warnings.warn("compile=True needs a C++ compiler for torch.compile on CPU (none found): running eager",
                      RuntimeWarning, stacklevel=3)
        return (*eager, False, None)
    key = _program_key(env)
    if key not in PROGRAMS:
        PROGRAMS[key] = Program(key[0][0], env._cfg, env.dtype, env.device, env.obs_dtype, key[1] is not None)
    program = PROGRAMS[key]
    bound = tuple(_bound_kernel(env, program, index) for index in range(3))
    return bound[0], bound[2], bound[1], True, program


def _bound_kernel(env: Any, program: Program, index: int) -> Any:
    """The program's kernel `index` as `env` calls it, ``(state, params, *rest)``: with its numbers
    (kept while M and L are the same objects), and M and L as None where they are floats (in the
    numbers). Its first call marks N dynamic and says when it compiles (:func:`announce_first_call`)."""
    compiled = program.kernels[index]
    cache: list = [None, None, None]

    def kernel(state: EpisodeState, params: EpisodeParams, *rest: Any) -> tuple:
        quad_mass, cable_length = params.quad_mass, params.cable_length
        if quad_mass is not cache[0] or cable_length is not cache[1]:
            cache[:] = quad_mass, cable_length, env_numbers(env, quad_mass, cable_length)
        return compiled(cache[2], state, kernel_params(env, params), *rest)

    attr = ("_kernel", "_reset_step", "_refresh")[index]

    def first_call(state: EpisodeState, params: EpisodeParams, *rest: Any) -> tuple:
        if not program.static:
            _mark_batch_dynamic(state, kernel_params(env, params), rest, index)
        if program.started[index]:
            setattr(env, attr, kernel)
            return kernel(state, params, *rest)
        program.started[index] = True
        return announce_first_call(env, attr, kernel, _KERNELS[index])(state, params, *rest)

    return first_call


def kernel_params(env: Any, params: EpisodeParams) -> Any:
    """`params` as a compiled kernel takes them: the (P, N) table whose rows they are (one
    input, and no storage offsets for dynamo to read on every call), else with M and L as None
    where they are floats (the kernel reads them from its numbers)."""
    quad_mass, cable_length = params.quad_mass, params.cable_length
    floats = type(quad_mass) is float and type(cable_length) is float
    cached = env._param_table
    if floats and cached is not None:
        if cached[2] is params:  # the EpisodeParams _reset_parameter_rows made last: its table's rows
            return cached[0]
        gain = params.attitude_gain
        fields = (params.load_mass,) + (() if gain is None else (gain,)) + params.task_params
        if len(fields) == len(cached[1]) and all(a is b for a, b in zip(fields, cached[1])):
            return cached[0]
    return tuple.__new__(EpisodeParams, (None if type(quad_mass) is float else quad_mass, params.load_mass,
                                         None if type(cable_length) is float else cable_length,
                                         params.attitude_gain, params.task_params))


def _mark_batch_dynamic(state: EpisodeState, params: Any, rest: tuple, index: int) -> None:
    """Mark the batch dimension N of a kernel's tensors dynamic (before a call that may compile):
    the state table (D, N), the parameter table (P, N) and the actions (3, N) on their second,
    the observation (N, D) and every (N,) row on their first."""
    mark = torch._dynamo.maybe_mark_dynamic
    mark(state.x, 1)
    if isinstance(params, torch.Tensor):
        mark(params, 1)
        params = ()
    if index == 2:  # refresh: (rows, obs, info)
        rows, obs = rest[0], rest[1]
        leaves = [rows] + [v for v in rest[2].values() if isinstance(v, torch.Tensor)]
        mark(obs, 0)
    else:  # step: (action, old_obs, random_kicks[, rows])
        mark(rest[0], 1)
        mark(rest[1], 0)
        leaves = list(torch.utils._pytree.tree_leaves(rest[2:]))
    leaves += [state.step, state.impulse_pointer, state.cable_taut] + list(torch.utils._pytree.tree_leaves(params))
    for leaf in leaves:
        if isinstance(leaf, torch.Tensor) and leaf.dim() >= 1:
            mark(leaf, 0)


def announce_first_call(env: Any, attr: str, compiled: Any, label: str) -> Any:
    """`compiled` behind a first call that prints one line to stderr while torch.compile works
    (a cold compile takes a minute or more; the on-disk cache makes it seconds), then puts
    `compiled` itself on ``env.<attr>``, so later steps pay nothing."""
    def first_call(*args: Any, **kwargs: Any) -> Any:
        print(f"slungload_gym: compiling the torch {label} (N = {env.num_envs}, {str(env.dtype)[6:]}, "
              f"{env.device.type}; about a minute or more cold, seconds from the on-disk cache) ...",
              end="", file=sys.stderr, flush=True)
        start = time.perf_counter()
        result = compiled(*args, **kwargs)
        print(f" done in {time.perf_counter() - start:.1f} s", file=sys.stderr, flush=True)
        setattr(env, attr, compiled)
        return result
    return first_call


def own_code(method: Any) -> Any:
    """`method` bound to a private copy of its code object. Dynamo keeps one cache per code
    object (and at most 8 entries in it): each compiled model variant (:class:`Program`) and
    each team env gets its own."""
    func = method.__func__
    copy = types.FunctionType(func.__code__.replace(), func.__globals__, func.__name__, func.__defaults__,
                              func.__closure__)
    copy.__kwdefaults__, copy.__qualname__ = func.__kwdefaults__, func.__qualname__
    return types.MethodType(copy, method.__self__)


def row_mask(rows: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """The (N,) row mask shaped to broadcast against an (N, ...) value."""
    return rows.reshape(rows.shape + (1,) * (value.dim() - 1))



# -- one compiled call per step: the step with the counter-based autoreset inside --------------------
class _TaskStart(NamedTuple):
    """A built-in task's per-episode parameters q from unit uniforms with its numbers as data
    (their :meth:`~slungload_gym.tasks.Task.params_from_unit`): q_j = centre_j + (−1 + 2·u_{j mod 3})
    ·half_range_j (hover: the target ± target_range; velocity: the origin, and the drawn or fixed
    v_ref; circle: the centre), and the step's reference (``reference_task``)."""

    reference_task: Any
    centre: tuple
    half_range: tuple

    def params_from_unit(self, unit: Any, ops: Any) -> tuple:
        return tuple(c + (-1.0 + 2.0 * unit[j % 3]) * r for j, (c, r) in enumerate(zip(self.centre, self.half_range)))

    def reference(self, t: Any, q: Any, ops: Any) -> tuple:
        return self.reference_task.reference(t, q, ops)


def task_start_numbers(task: Any) -> tuple[tuple, tuple] | None:
    """(centre, half_range) of a built-in task's q (:class:`_TaskStart`); None for another task
    (whose own :meth:`params_from_unit` a graph then calls: such a task is its own structure)."""
    kind = type(task)
    if kind is HoverTask:
        return tuple(float(c) for c in task.target), (task.target_range,) * 3
    if kind is CircleTask:
        return tuple(float(c) for c in task.center), (0.0,) * 3
    if kind is VelocityTask:
        origin = tuple(float(c) for c in task.origin)
        if task.velocity is None:
            return origin + (0.0,) * 3, (0.0,) * 3 + (task.max_speed, task.max_speed, task.max_vertical_speed)
        return origin + tuple(float(c) for c in task.velocity), (0.0,) * 6
    return ((), ()) if kind is SquareTask else None


class _StartParams(NamedTuple):
    quad_mass: Any
    load_mass: Any
    cable_length: Any


class _StartRanges(NamedTuple):
    position: Any
    swing: Any
    velocity: Any


class _KickNumbers(NamedTuple):
    probability: Any  # of a kick in one control period, 1 − exp(−rate·dt)
    random_impulse_scale: Any

    def random_kick_probability(self, dt: Any) -> Any:
        return self.probability


def _spec_pair(spec: Any, fixed: Any) -> tuple:
    """A (low, high) draw range, or (fixed, fixed): low + (high − low)·u = fixed + 0·u, the fixed draw."""
    return tuple(spec) if isinstance(spec, tuple) else (fixed, fixed)


class StartConfig(NamedTuple):
    """What :func:`~slungload_gym.episode_start.counter_episodes` and
    :func:`~slungload_gym.episode_start.counter_kicks` read of an :class:`EnvConfig`, with its
    numbers as data (the mass and gain ranges, the random start's ranges, M, L, the kick
    probability and scale, the task's centre and ranges): a compiled one-graph step takes
    :meth:`numbers` as a 1-D tensor, so envs that differ in them share its graph."""

    lagged: bool
    load_mass_spec: tuple
    attitude_gain_spec: tuple | None
    params: _StartParams
    task: Any
    initial_ranges: _StartRanges
    disturbances: _KickNumbers
    dt: Any

    @staticmethod
    def structure(config: EnvConfig) -> tuple:
        """(attitude loop, number of task parameters, the task itself unless built in)."""
        own = None if task_start_numbers(config.task) is not None else config.task
        return config.lagged, config.task.num_params, own

    @staticmethod
    def numbers(config: EnvConfig) -> tuple[float, ...]:
        """The numbers, flat, in :meth:`view`'s order."""
        ranges, disturbances, params = config.initial_ranges, config.disturbances, config.params
        gain = _spec_pair(config.attitude_gain_spec, config.attitude_gain_spec) if config.lagged else (1.0, 1.0)
        centre, half_range = task_start_numbers(config.task) or ((), ())
        return (*_spec_pair(config.load_mass_spec, params.load_mass), *gain, ranges.position, ranges.swing,
                ranges.velocity, params.quad_mass, params.cable_length,
                disturbances.random_kick_probability(config.dt), disturbances.random_impulse_scale, *centre,
                *half_range)

    @classmethod
    def view(cls, structure: tuple, numbers: Any, step_task: Any) -> "StartConfig":
        """The start config of `structure` reading `numbers` (:meth:`numbers`' layout); `step_task`
        the step config's task (its reference)."""
        lagged, k, own = structure
        task = own if own is not None else _TaskStart(step_task, tuple(numbers[11 + j] for j in range(k)),
                                                      tuple(numbers[11 + k + j] for j in range(k)))
        return cls(lagged, (numbers[0], numbers[1]), (numbers[2], numbers[3]) if lagged else None,
                   _StartParams(numbers[7], numbers[0], numbers[8]), task,
                   _StartRanges(numbers[4], numbers[5], numbers[6]), _KickNumbers(numbers[9], numbers[10]), None)


def table_params(config: Any, table: torch.Tensor, quad_mass: Any, cable_length: Any) -> EpisodeParams:
    """The episode parameters whose rows the (P, N) `table` holds (m, k̄ with the lag, the task's q)."""
    rows = table.unbind(0)
    first = 2 if config.lagged else 1
    return EpisodeParams(quad_mass, rows[0], cable_length, rows[1] if config.lagged else None, tuple(rows[first:]))


def draw_fresh_rows(args: KernelArgs, start: tuple, draw: tuple, state: EpisodeState, table: torch.Tensor,
                    draws: tuple, rows: torch.Tensor, params: EpisodeParams, capacity: int | None = None) -> tuple:
    """The rows `rows` (bool (N,)) replaced by their next episodes, drawn for every row by Philox
    (:func:`~slungload_gym.episode_start.counter_episodes`, `draw` = (words, ops)) and selected
    with ``where`` (no host decision, no scatter): the state table, the parameter `table`, the step
    counter and impulse pointer at 0, the scheduled impulses with time <= 0 applied, as the host
    reset (:meth:`~slungload_gym.torch_env.TorchSlungLoadVectorEnv._reset_rows`) writes them.
    `draws` is ((3, N) int64 key words and sub-env index, (N,) episode index); `start` is
    (a function of the two number tensors that makes the :class:`StartConfig`, the two tensors).
    With a `capacity` (< N) only that many rows draw while at most that many reset
    (:func:`_drawn_into_rows`). Returns (state, table, params, episode)."""
    episode = torch.where(rows, draws[1] + 1, draws[1])
    count = table.shape[0]
    merged = _drawn_into_rows(start, draw, draws[0], episode, rows, torch.cat([table, state.x], 0), capacity)
    table, x = merged[:count], merged[count:]
    params = table_params(args.config, table, params.quad_mass, params.cable_length)
    pointer = state.impulse_pointer
    if args.config.disturbances.impulses:
        kicked, kicked_pointer = functional.reset_kicks(args.config, params, unflatten(x.unbind(0)), args.ops)
        x = torch.where(rows[None, :], torch.stack(flatten(kicked)), x)
        pointer = torch.where(rows, kicked_pointer, pointer)
    else:
        pointer = torch.where(rows, torch.zeros_like(pointer), pointer)
    step = torch.where(rows, torch.zeros_like(state.step), state.step)
    return state._replace(x=x, step=step, impulse_pointer=pointer), table, params, episode


def _drawn_columns(start: StartConfig, draw: tuple, words: torch.Tensor, episode: torch.Tensor, dtype: torch.dtype
                   ) -> torch.Tensor:
    """The episodes `episode` of the rows of `words` ((3, n) key words and sub-env index) as one
    (P + D, n) table of `dtype`: m, k̄ with the lag, the task's q, then the initial state."""
    key0, key1, sub_env = words.unbind(0)
    drawn = episode_start.counter_episodes(start, (key0, key1), sub_env, episode, {}, *draw)
    columns = [drawn["load_mass"][None]] + ([drawn["attitude_gain"][None]] if start.lagged else []) \
        + [drawn["task_params"].T, drawn["state"].T]
    return torch.cat(columns, 0).to(dtype)


def _drawn_into_rows(start: tuple, draw: tuple, words: torch.Tensor, episode: torch.Tensor, rows: torch.Tensor,
                     old: torch.Tensor, capacity: int | None) -> torch.Tensor:
    """`old` (P + D, N) with the rows `rows` replaced by their episodes `episode`, drawn for every
    row and selected with ``where``; with a `capacity`, while at most that many rows reset (a
    ``torch.cond`` on their count, inside the graph), only the first `capacity` rows in the order
    rows-that-reset-first draw, written back with ``index_copy`` (the same values: each draw is a
    pure function of its counter). The branches rebuild the :class:`StartConfig` from the number
    tensors (`start`): a branch may not take views of the graph's inputs."""
    make, numbers, start_numbers = start

    def every_row(old: torch.Tensor, rows: torch.Tensor, episode: torch.Tensor, words: torch.Tensor,
                  numbers: torch.Tensor, start_numbers: torch.Tensor) -> torch.Tensor:
        fresh = _drawn_columns(make(numbers, start_numbers), draw, words, episode, old.dtype)
        return torch.where(rows[None, :], fresh, old)

    if capacity is None:
        return every_row(old, rows, episode, words, numbers, start_numbers)

    def compacted(old: torch.Tensor, rows: torch.Tensor, episode: torch.Tensor, words: torch.Tensor,
                  numbers: torch.Tensor, start_numbers: torch.Tensor) -> torch.Tensor:
        index = torch.argsort(rows.to(torch.int32), descending=True, stable=True)[:capacity]
        fresh = _drawn_columns(make(numbers, start_numbers), draw, words[:, index], episode[index], old.dtype)
        return old.index_copy(1, index, torch.where(rows[index][None, :], fresh, old[:, index]))

    return torch.cond(rows.sum() > capacity, every_row, compacted, (old, rows, episode, words, numbers, start_numbers))


def kick_rows(start: StartConfig, draw: tuple, state: EpisodeState, draws: tuple, episode: torch.Tensor,
              stepping: torch.Tensor | None, dtype: torch.dtype) -> tuple:
    """This control period's random kicks of every row (none where `stepping` is False), drawn
    for all rows (:func:`~slungload_gym.episode_start.counter_kicks` with ``compact=False``), as
    the step takes them: (kicked, load Δv rows, quad Δv rows)."""
    key0, key1, sub_env = draws[0].unbind(0)
    kicked, load, quad = episode_start.counter_kicks(start, (key0, key1), sub_env, episode, state.step.to(torch.int64),
                                                     *draw, stepping, compact=False)
    return kicked, tuple(load[:, i].to(dtype) for i in range(3)), tuple(quad[:, i].to(dtype) for i in range(3))


COMPACT_FRACTION = 8  # a one-graph step draws episodes for N // 8 rows while no more reset


class OneGraphStep:
    """One compiled call per step (``episode_draws="counter"``): the action map, the random
    kicks, RK4, the projection, the evaluation, the autoreset (the Philox draws of the new
    episodes for every row and their ``where`` into the done rows) and the info, in one graph
    compiled with ``fullgraph=True`` (no graph break, no host synchronisation inside), for one
    autoreset `mode` of a :class:`Program`. Its own code object (:func:`own_code`): one dynamo
    cache per mode, kicks and start structure."""

    def __init__(self, program: Program, mode: str, kicks: bool, start: tuple) -> None:
        self.program, self.mode, self.kicks, self.start = program, mode, kicks, start
        device = program.ops.device
        self.draw = (counter_rng.torch_words(device, check_values=False), torch_ops(device))  # float64, as CounterDraws
        self.function = own_code(getattr(self, "_" + mode))  # (uncompiled: torch._dynamo.explain takes it)
        # Not with the step kernels' fusion limits (_FUSION_LIMITS): with them inductor inlines the
        # Philox words into each of their many readers, and the cold compile of the NEXT_STEP
        # graph ran past 15 min (N = 8, loaded machine); without them 122 s.
        self.compiled = torch.compile(self.function, fullgraph=True, dynamic=False, options=program.wrapper)
        self.started = False

    def _arguments(self, numbers: torch.Tensor, start_numbers: torch.Tensor, table: torch.Tensor) -> tuple:
        args, params = self.program._args(numbers, table)
        return args, params, StartConfig.view(self.start, start_numbers, args.config.task)

    def _start_config(self, numbers: torch.Tensor, start_numbers: torch.Tensor) -> StartConfig:
        return StartConfig.view(self.start, start_numbers, self.program._args(numbers, EpisodeParams(
            None, None, None, None, ()))[0].config.task)

    def _capacity(self, state: EpisodeState) -> int | None:
        """How many rows draw new episodes while no more reset: N // COMPACT_FRACTION (at least
        8) in a graph of fixed N (at N = 4096 with random actions about 100 rows reset per step);
        None (every row draws) in a graph of dynamic N or where that is not fewer than N."""
        n = state.x.shape[1]
        capacity = max(8, n // COMPACT_FRACTION) if self.program.static else None
        return capacity if capacity is not None and capacity < n else None

    def _kicks(self, start: StartConfig, state: EpisodeState, draws: tuple, episode: torch.Tensor,
               stepping: torch.Tensor | None) -> tuple | None:
        return kick_rows(start, self.draw, state, draws, episode, stepping, self.program.ops.dtype) \
            if self.kicks else None

    def _next_step(self, numbers: torch.Tensor, start_numbers: torch.Tensor, state: EpisodeState,
                   table: torch.Tensor, draws: tuple, action: torch.Tensor, old_obs: torch.Tensor,
                   pending: torch.Tensor) -> tuple:
        """NEXT_STEP: the rows `pending` (ended at the previous step) start their next episode,
        then every other row steps; returns (table, episode, state, obs, reward, flags, info)."""
        args, params, start = self._arguments(numbers, start_numbers, table)
        state, table, params, episode = draw_fresh_rows(args, (self._start_config, numbers, start_numbers), self.draw,
                                                        state, table, draws, pending, params, self._capacity(state))
        kicks = self._kicks(start, state, draws, episode, ~pending)
        return (table, episode) + step_rows(args, state, params, action, old_obs, kicks, pending.to(args.ops.dtype))

    def _same_step(self, numbers: torch.Tensor, start_numbers: torch.Tensor, state: EpisodeState,
                   table: torch.Tensor, draws: tuple, action: torch.Tensor, old_obs: torch.Tensor) -> tuple:
        """SAME_STEP: every row steps, the rows that end start their next episode and are
        observed afresh; returns (table, episode, state, obs, reward, flags, info, the ended
        rows' final obs and info)."""
        args, params, start = self._arguments(numbers, start_numbers, table)
        kicks = self._kicks(start, state, draws, draws[1], None)
        state, obs, reward, flags, info = step_rows(args, state, params, action, old_obs, kicks)
        state, table, fresh_params, episode = draw_fresh_rows(args, (self._start_config, numbers, start_numbers),
                                                              self.draw, state, table, draws, flags[2] != 0.0,
                                                              params, self._capacity(state))
        new_obs, new_info = refresh_rows(args, state, fresh_params, flags[2], obs, info)
        return table, episode, state, new_obs, reward, flags, new_info, obs, info

    def _disabled(self, numbers: torch.Tensor, start_numbers: torch.Tensor, state: EpisodeState,
                  table: torch.Tensor, draws: tuple, action: torch.Tensor, old_obs: torch.Tensor) -> tuple:
        """DISABLED: the kicks and the step; returns (state, obs, reward, flags, info)."""
        args, params, start = self._arguments(numbers, start_numbers, table)
        return step_rows(args, state, params, action, old_obs, self._kicks(start, state, draws, draws[1], None))


def bind_one_graph(env: Any, program: Program) -> Any:
    """`env`'s one-graph step, ``(state, table, draws, action, old_obs, pending)`` (`pending`: the
    rows NEXT_STEP resets now, unused in the other modes): its model variant's
    :class:`OneGraphStep` for its autoreset mode with its numbers (:func:`env_numbers`, M and L
    the configuration's, and :meth:`StartConfig.numbers`), returning the graph's outputs (in
    DISABLED after two Nones for the table and episode counters it does not advance). Its first
    call marks N dynamic (a program of dynamic N) and says when it compiles
    (:func:`announce_first_call`)."""
    cfg = env._cfg
    mode = env.autoreset_mode.name.lower()
    graph = program.one_graph(mode, cfg.disturbances.random_impulse_rate > 0.0, StartConfig.structure(cfg))
    numbers = env_numbers(env, cfg.params.quad_mass, cfg.params.cable_length)
    start_numbers = torch.tensor(StartConfig.numbers(cfg), dtype=torch.float64, device=env.device)
    compiled = graph.compiled

    def step(*tensors: Any) -> tuple:
        *inputs, pending = tensors
        if mode == "next_step":
            return compiled(numbers, start_numbers, *inputs, pending)
        out = compiled(numbers, start_numbers, *inputs)
        return (None, None) + out if mode == "disabled" else out

    def first_call(*tensors: Any) -> tuple:
        if not program.static:
            _mark_one_graph_dynamic(*(tensors if mode == "next_step" else tensors[:-1]))
        if graph.started:
            env._one_graph = step
            return step(*tensors)
        graph.started = True
        return announce_first_call(env, "_one_graph", step, f"one-graph step ({graph.mode})")(*tensors)

    return first_call


def _mark_one_graph_dynamic(state: EpisodeState, table: torch.Tensor, draws: tuple, action: torch.Tensor,
                            old_obs: torch.Tensor, *pending: torch.Tensor) -> None:
    """Mark the batch dimension N of a one-graph step's tensors dynamic (before a call that may compile)."""
    mark = torch._dynamo.maybe_mark_dynamic
    for tensor, dim in ((state.x, 1), (table, 1), (draws[0], 1), (action, 1), (old_obs, 0), (draws[1], 0),
                        (state.step, 0), (state.impulse_pointer, 0), *((p, 0) for p in pending)):
        mark(tensor, dim)
