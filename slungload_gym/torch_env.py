"""The torch engine :class:`TorchSlungLoadVectorEnv`: the same pure step
(:func:`slungload_gym.functional.step`) on ``(N,)`` torch tensors, on CPU or CUDA, eager or
under ``torch.compile``, and optionally differentiable.

Build it with ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point",
backend="torch", device="cpu"|"cuda", dtype=torch.float64|torch.float32, compile=False|True,
differentiable=False|True)``. Importing this module imports torch; ``import slungload_gym``
does not.

What both batched engines share (options, seeding, reset masks, random kicks, rendering, the
autoreset algorithm) is :class:`~slungload_gym._batched.BatchedEngine`; this engine adds its
tensors: the device and dtype, the (D, N) state table, the step, reset-step and refresh kernels
(with ``compile=True`` compiled once per model variant and process, :class:`_Program`), autograd (:meth:`~TorchSlungLoadVectorEnv.set_episode_params`,
:meth:`~TorchSlungLoadVectorEnv.detach`), pickling, and ``_TensorInfo``, its one conversion of
the info values. :class:`NumpyView` shows it to numpy clients.
"""

from __future__ import annotations

import functools
import math
import shutil
import sys
import time
import types
import warnings
from typing import Any, Mapping, NamedTuple

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from . import _validate, episode_start, functional
from ._batched import BatchedEngine
from .bodies import flatten, unflatten
from ._hybrid import MIN_LENGTH_RATIO
from ._kernel import project_components
from ._ops import torch_ops
from .config import EnvConfig, StepConfig
from .functional import EpisodeParams, EpisodeState, StepResult
from .observation import observation_bounds

_PARAMETER_KEYS = ("load_mass", "attitude_gain")  # info keys that are EpisodeParams fields
_EPISODE_PARAMETER = "episode parameter"  # marks them in a kernel's info (see _InfoLayout.convert)
_CONFIGURATION_KEYS = {"reward_alive": "alive_bonus"}  # info keys that are numbers of the configuration
_CONFIGURATION_VALUE = "configuration value"  # marks them in a kernel's info (see _InfoLayout.convert)
_PARAMETER_LIMITS = {"quad_mass": _validate.MASS_RANGE, "load_mass": _validate.MASS_RANGE,  # set_episode_params
                     "cable_length": _validate.CABLE_LENGTH_RANGE, "attitude_gain": (0.0, _validate.MAX_RATE)}

__all__ = ["TorchSlungLoadVectorEnv", "NumpyView"]

_TORCH_DTYPES = {torch.float64: torch.float64, torch.float32: torch.float32, "float64": torch.float64,
                 "float32": torch.float32, np.float64: torch.float64, np.float32: torch.float32}


def _torch_dtype(dtype: Any) -> torch.dtype:
    if isinstance(dtype, np.dtype):
        dtype = dtype.type
    try:
        return _TORCH_DTYPES[dtype]
    except (KeyError, TypeError):
        raise ValueError(f"dtype must be torch.float64 or torch.float32, got {dtype!r}") from None


def _check_device(device: torch.device, given: Any) -> None:
    """A ValueError naming ``device`` unless tensors can live there: "meta" holds no data, and
    a backend this build or machine lacks ("mps" off macOS, "cuda" without a GPU, "cuda:7" with
    one GPU, "xla" without torch_xla) fails only at the first allocation, deep in the reset."""
    if device.type == "meta":
        raise ValueError(f"device {given!r}: meta tensors hold no data; use 'cpu' or an accelerator such as 'cuda'")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {given!r}: CUDA is not available on this machine")
    try:
        torch.zeros(1, device=device)
    except Exception as error:  # RuntimeError, NotImplementedError, AssertionError (backend not built)
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ValueError(f"device {given!r} is not available on this machine ({reason[:160]})") from None


def _host_tensor(rows: np.ndarray, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """Host values as an engine tensor: int64 indices as they are, floats in `dtype`, on `device`.
    Where no cast is due, torch.from_numpy (on CPU a view, as torch.as_tensor gives, at a third of
    its cost), moved to the device."""
    if rows.dtype != np.int64 and (rows.dtype != np.float64 or dtype != torch.float64):
        return torch.as_tensor(rows, dtype=dtype, device=device)
    tensor = torch.from_numpy(rows)
    return tensor if device.type == "cpu" else tensor.to(device)


def _have_cpp_compiler() -> bool:
    return any(shutil.which(name) for name in ("c++", "g++", "clang++"))


def _detached(value: Any) -> Any:
    """`value` with every tensor in it (through tuples and named tuples) detached from its graph."""
    if isinstance(value, torch.Tensor):
        return value.detach()
    if isinstance(value, tuple):
        items = [_detached(item) for item in value]
        return type(value)(*items) if hasattr(value, "_fields") else tuple(items)
    return value


class TorchSlungLoadVectorEnv(BatchedEngine):
    """N sub-environments as ``(N,)`` torch tensors, stepped by the package's one pure step.

    Args:
        num_envs, max_episode_steps, render_mode, render_fps, autoreset_mode, **env_kwargs: as
            :class:`~slungload_gym.vector_env.SlungLoadVectorEnv` (every option works).
        device: torch device of every tensor ("cpu", "cuda", ...).
        dtype: torch.float64 (default) or torch.float32 for the physics. Observations use the
            env's ``observation_dtype`` (float32 by default) on ``device``.
        compile: run the step under ``torch.compile`` (the reset of ended sub-envs runs outside
            the compiled graph, so masks never cause recompiles). A process compiles each model
            variant once per size regime: the configuration's numbers (gains, weights, limits,
            masses, wind, dt, task sizes, the episode length) are the graph's data, so a further
            env that differs only in them reuses it; the first N of a variant gets a graph of that
            N (the fastest), a second N one graph for every further N. Structural options
            (attitude loop, cable model, task kind, substeps, which disturbances are on, dtype,
            device) select another graph.
            On CPU without a
            C++ compiler it warns and falls back to eager; with ``cable_model="hybrid"`` too (the
            event location is host-driven).
        differentiable: keep the autograd graph through the step (off by default: rollouts run
            under ``torch.no_grad()``). Gradients flow to actions, to the initial state given as
            ``reset(options={"state": tensor})`` or :meth:`set_state`, and to the physical
            parameters set with :meth:`set_episode_params` (M, m, L, k̄ as tensors), through
            RK4 and the projection. They stop at autoreset boundaries: a reset row starts from a
            fresh, constant state. With ``cable_model="hybrid"`` gradients flow through both phases
            and the jerks; their flow through the located event times is not checked.

    Everything returned is a torch tensor on ``device``: observations (N, D), rewards (N,),
    terminated and truncated (N,) bool, and every info value (with ``_key`` bool masks). Info
    values that are constant for the configuration (``reward_alive``, ``attitude_gain`` without
    the lag, ...) are shared read-only rows (expanded, stride 0): copy them before writing. Actions
    may be tensors, arrays or lists of shape (N, 3). With SAME_STEP autoreset,
    ``info["final_obs"]`` is a dense (N, D) tensor whose rows are valid where
    ``info["_final_obs"]`` is true.

    Seeding and resets: from the same seed, states and actions both engines produce the same
    rollouts (to rounding), autoresets included. With ``episode_draws="legacy"`` (v1) episodes and
    kicks are drawn on the host by the same numpy code and generator as the numpy engine, then
    moved to the device; with ``episode_draws="counter"`` (v2) by Philox on the device with torch
    ops (eager, outside a compiled step).
    """

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, render_mode: str | None = None,
                 render_fps: float | None = None, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 device: Any = "cpu", dtype: Any = torch.float64, compile: bool = False,
                 differentiable: bool = False, **env_kwargs: Any) -> None:
        try:
            self.device = torch.device(device)
        except (RuntimeError, TypeError):
            raise ValueError(f"device must be a torch device such as 'cpu' or 'cuda', got {device!r}") from None
        _check_device(self.device, device)
        self.dtype = _torch_dtype(dtype)
        for name, flag in (("compile", compile), ("differentiable", differentiable)):
            if not isinstance(flag, (bool, np.bool_)):
                raise ValueError(f"{name} must be a bool, got {flag!r}")
        self.differentiable = bool(differentiable)
        self.ops = torch_ops(self.device, self.dtype)
        self._tolerance = functional.manifold_tolerance(self.dtype)  # a given state's residual on Ω_x
        super().__init__(num_envs, max_episode_steps, render_mode, render_fps, autoreset_mode, env_kwargs)
        cfg = self._cfg
        # The rewards' space (not a Gymnasium attribute; TorchRL's GymWrapper reads it): (N,) of
        # the engine's dtype, so its reward spec matches the tensors returned. Unbounded, so that
        # sums of rewards (TorchRL's RewardSum) inherit a spec they satisfy; each is in [0, alive_bonus].
        self.reward_space = spaces.Box(-np.inf, np.inf, shape=(self.num_envs,),
                                       dtype=np.float64 if self.dtype == torch.float64 else np.float32)
        self.obs_dtype = _torch_dtype(cfg.observation_dtype.type)
        low, high = observation_bounds(cfg)
        self._obs_bounds = (low.astype(np.float64).tolist(), high.astype(np.float64).tolist())
        # The physical state lives in one (D, N) table, held packed as self._state.x (a reset
        # writes its rows in one scatter, a compiled step takes one tensor); episode_state and
        # the functional calls here see it as a tuple of rows.
        self._leaves: tuple | None = None  # detach(leaves=True)'s components
        self._param_table: tuple | None = None  # (P, N) table of the episode parameters, its rows, their EpisodeParams
        self._infos = _TensorInfo(cfg, self.num_envs, self.dtype, self.device)
        self._bind_kernels(bool(compile))

    def _check_config(self, cfg: EnvConfig) -> None:
        if cfg.hybrid and self.dtype != torch.float64:
            raise ValueError("dtype must be torch.float64 with cable_model='hybrid' (its events are located to "
                             f"1e-12 s, below float32's resolution), got {self.dtype!r}")

    def _draw_device(self) -> torch.device:
        return self.device  # the counter-based draws run on the device, with torch ops

    def _bind_kernels(self, compile: bool) -> None:
        """The step, refresh and reset-step kernels: this class's methods, or compiled (once)."""
        self._kernel, self._refresh, self._reset_step, self.compiled = _kernels(self, compile)

    # -- copies: pickle and deepcopy rebuild the ops namespace and the kernels -------------------------
    _UNPICKLED = ("ops", "_kernel", "_refresh", "_reset_step", "_renderer")

    def __getstate__(self) -> dict[str, Any]:
        state = {key: value for key, value in self.__dict__.items() if key not in self._UNPICKLED}
        for key, value in state.items():  # a differentiable env's graph does not travel: its values do
            if isinstance(value, torch.Tensor) and value.grad_fn is not None:
                state[key] = value.detach()
        state["_state"] = _detached(state.get("_state"))
        state["_params"] = _detached(state.get("_params"))
        state["_param_table"] = _detached(state.get("_param_table"))
        state["_leaves"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.ops = torch_ops(self.device, self.dtype)
        self._renderer = None
        self._bind_kernels(state["compiled"])

    # -- conversion ------------------------------------------------------------------------------
    def _tensor(self, value: Any, dtype: Any = None) -> torch.Tensor:
        return torch.as_tensor(value, dtype=self.dtype if dtype is None else dtype, device=self.device)

    def _step_context(self) -> Any:
        # torch.enable_grad() or torch.no_grad() (entered at once: use it in a `with`), at half
        # no_grad's cost (no decorator check on construction).
        return torch.set_grad_enabled(self.differentiable)

    def _engine_mask(self, mask: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(mask, dtype=torch.bool, device=self.device)

    def _engine_rows(self, rows: np.ndarray) -> torch.Tensor:
        return self._tensor(rows)

    @staticmethod
    def _host(value: torch.Tensor) -> np.ndarray:
        return (value.detach() if value.requires_grad else value).cpu().numpy()  # no copy on CPU

    @staticmethod
    def _public(rows: torch.Tensor) -> torch.Tensor:
        return rows

    def _observation(self) -> torch.Tensor:
        return self._obs

    def _trail_point(self) -> np.ndarray:
        return self._table[0:3, 0].detach().cpu().numpy().astype(np.float64)

    # -- accessors --------------------------------------------------------------------------------
    def set_episode_params(self, *, quad_mass: Any = None, load_mass: Any = None, cable_length: Any = None,
                           attitude_gain: Any = None) -> None:
        """Replace physical parameters of the current episodes by tensors (scalars or (N,)),
        e.g. with ``requires_grad=True`` in differentiable mode. Each value is validated as the
        constructor validates it (real and finite; masses in [1e-4, 1e4] kg, the cable length in
        [1e-3, 1e3] m, the attitude gain in (0, 1e6] 1/s; shape (), (1,) or (N,)) and moved to
        the engine's device and dtype (its graph kept). A new ``cable_length`` moves the state
        onto its Ω_x with the package's projection (centre of mass and momentum kept, the cable
        vector rescaled to L), as the next step's projection would; with the hybrid cable only
        the taut rows are projected, and a slack row must fit within the new length. The
        observation is not recomputed; the next step uses the new values."""
        self._require_reset()
        params = self._params
        updates = {}
        for name, value in (("quad_mass", quad_mass), ("load_mass", load_mass), ("cable_length", cable_length),
                            ("attitude_gain", attitude_gain)):
            if value is None:
                continue
            if name == "attitude_gain" and not self._cfg.lagged:
                raise ValueError("attitude_gain needs an environment built with attitude_gain")
            tensor = _parameter_tensor(value, name, *_PARAMETER_LIMITS[name], self.num_envs, self.device, self.dtype)
            if name in ("load_mass", "attitude_gain"):
                tensor = torch.broadcast_to(tensor, (self.num_envs,))
            updates[name] = tensor
        new_params = params._replace(**updates)
        if "cable_length" in updates:
            with self._step_context():
                self._set_table(_onto_cable_length(self._table, new_params, params.cable_length,
                                                   self._state.cable_taut))
        self._params = new_params

    def detach(self, leaves: bool = False) -> torch.Tensor:
        """Cut the autograd graph of the current state, observation and episode parameters in
        place (truncated backpropagation through time between windows); nothing is moved,
        re-validated or recomputed. Returns the current observation.

        ``leaves=True`` makes the physical state and the observation fresh leaves that require
        grad, so that every step of the next window has inputs that require grad (a compiled step
        then needs one graph, not a second one for each window's first step).
        """
        self._require_reset()
        obs = self._obs.detach()
        self._state, self._params = _detached(self._state), _detached(self._params)
        if leaves:
            # Each component a leaf (as episode_state.x shows them); the table is their stack.
            leaves_x = tuple(c.clone().requires_grad_() for c in self._table.detach().unbind(0))
            self._set_table(torch.stack(leaves_x))
            self._leaves = leaves_x
            obs = obs.requires_grad_()
        else:
            self._set_table(self._table.detach())
        self._obs = obs
        return obs

    @property
    def episode_state(self) -> EpisodeState:
        """The frozen :class:`~slungload_gym.functional.EpisodeState` (x as a tuple of (N,)
        tensors; the step counter a float tensor of the engine's dtype)."""
        self._require_reset()
        return self._rows_state()

    def _rows_state(self) -> EpisodeState:
        x = self._leaves if self._leaves is not None else tuple(self._table.unbind(0))
        return self._state._replace(x=unflatten(x))

    @property
    def observation(self) -> torch.Tensor:
        """The current observations (N, D), as the last reset or step returned them."""
        self._require_reset()
        return self._obs

    @property
    def elapsed_steps(self) -> torch.Tensor:
        self._require_reset()
        return self._state.step.to(torch.int64)

    @property
    def state(self) -> torch.Tensor:
        """Physical states (N, 12 or 15) as a tensor (part of the graph in differentiable mode)."""
        self._require_reset()
        return self._table.t().contiguous()

    @state.setter
    def state(self, value: Any) -> None:
        self.set_state(value)

    def reference(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(p_ref, v_ref), each (N, 3), at the sub-envs' current times."""
        self._require_reset()
        p, v = self._cfg.task.reference(self.time, self._params.task_params, self.ops)
        n = self.num_envs
        return (torch.stack([torch.broadcast_to(self._tensor(c), (n,)) for c in p], dim=1),
                torch.stack([torch.broadcast_to(self._tensor(c), (n,)) for c in v], dim=1))

    # -- reset ------------------------------------------------------------------------------------
    def _observe_reset(self, mask: np.ndarray, keep: torch.Tensor, given_state: Any) -> tuple[torch.Tensor, dict]:
        """Every row observed; the reset rows' observations replace the old ones. A ``state``
        option given as a tensor is kept (with its graph) in differentiable mode."""
        cfg, n = self._cfg, self.num_envs
        if isinstance(given_state, torch.Tensor) and self.differentiable and given_state.shape[-1] == cfg.state_dim:
            x = torch.broadcast_to(given_state.to(self.device, self.dtype), (n, cfg.state_dim))
            self._set_table(torch.where(keep[None, :], x.t(), self._table))
        result = functional.observe(cfg, self._rows_state(), self._params, self.ops)
        obs = self._assemble(result.observation)
        self._obs = obs if self._obs is None else torch.where(keep[:, None], obs, self._obs)
        info = self._infos.publish(self._infos.convert(result, self._params, self.ops), self._params)
        return self._obs, self._with_masks(info, keep)

    def _allocate(self) -> None:
        n, cfg = self.num_envs, self._cfg
        p = cfg.params
        zeros = torch.zeros(n, dtype=self.dtype, device=self.device)
        self._state = EpisodeState(torch.zeros(cfg.state_dim, n, dtype=self.dtype, device=self.device), zeros.clone(),
                                   torch.zeros(n, dtype=torch.int64, device=self.device),
                                   torch.ones(n, dtype=torch.bool, device=self.device) if cfg.hybrid else None)
        self._params = EpisodeParams(p.quad_mass, zeros + p.load_mass, p.cable_length,
                                     zeros + 1.0 if cfg.lagged else None,
                                     tuple(zeros for _ in range(cfg.task.num_params)))

    @property
    def _table(self) -> torch.Tensor:
        """The physical state, (D, N)."""
        return self._state.x

    def _set_table(self, table: torch.Tensor, **fields: Any) -> None:
        """Make `table` (D, N) the physical state (and replace other EpisodeState fields)."""
        self._leaves = self._leaves if table is self._state.x else None
        self._state = self._state._replace(x=table, **fields)

    def _reset_rows(self, mask: np.ndarray, overrides: Mapping[str, np.ndarray], keep: torch.Tensor) -> None:
        """New episodes for the rows in `mask` (`keep`: the same mask on the device), drawn as the
        numpy engine draws them: on the host (numpy, ``np_random``) then moved to the device, or
        (``episode_draws="counter"``) on the device with torch ops; other rows are kept.
        Gradients stop at the reset rows."""
        episode = self._draws.episodes(self.np_random, mask, overrides)  # host numpy, or on the device (Philox)
        idx = _host_tensor(mask.nonzero()[0], self.dtype, self.device)  # (the 1-D mask's np.flatnonzero)
        # One table (P + D, count) of the new parameters and states, moved to the device at once
        # (concatenated from the transposed blocks: contiguous as it is made).
        columns = [episode["load_mass"][None]] \
            + ([] if self._params.attitude_gain is None else [episode["attitude_gain"][None]]) \
            + [episode["task_params"].T, episode["state"].T]
        if isinstance(episode["state"], torch.Tensor):
            table, host_states = self._tensor(torch.cat(columns, 0)), None
        else:
            table, host_states = np.concatenate(columns, 0), episode["state"]
            if self.device.type != "cpu":
                table = _host_tensor(table, self.dtype, self.device)
        parameter_count = table.shape[0] - episode["state"].shape[1]  # m[, k̄] and the task's q
        parameters, states = table[:parameter_count], table[parameter_count:]
        if isinstance(parameters, np.ndarray):  # on CPU: numpy takes the views faster than torch
            dtype, device = self.dtype, self.device
            parameters, states = _host_tensor(parameters, dtype, device), _host_tensor(states, dtype, device)
        self._reset_parameter_rows(idx, keep, parameters)
        self._reset_state_rows(idx, keep, states, host_states)

    def _scatter_rows(self, table: torch.Tensor, values: torch.Tensor, idx: torch.Tensor, keep: torch.Tensor
                      ) -> torch.Tensor:
        """`table` (P, N) with its columns `idx` replaced by `values` (P, count), out of place;
        in differentiable mode gradients stop at those rows (`keep`, the same rows as a mask)."""
        if not self.differentiable:
            return table.index_copy(1, idx, values)  # (no graph to cut: a graph-free env's table has none)
        return torch.where(keep[None, :], table.detach().index_copy(1, idx, values), table)

    def _reset_parameter_rows(self, idx: torch.Tensor, keep: torch.Tensor, values: torch.Tensor) -> None:
        """The episode parameters (m, k̄ with the lag, the task's) of the rows `idx` from `values`
        (P, count), as :meth:`_reset_rows` draws them."""
        params = self._params
        gain = params.attitude_gain
        # Out of place: info values may alias the episode parameters. Their (P, N) table is kept
        # between resets while the parameters are its rows (surely so while _params is the
        # EpisodeParams this method made last).
        cached = self._param_table
        if cached is None or cached[2] is not params:
            old = (params.load_mass,) + (() if gain is None else (gain,)) + tuple(params.task_params)
            if cached is None or len(cached[1]) != len(old) or any(a is not b for a, b in zip(cached[1], old)):
                n = self.num_envs
                cached = (torch.stack([torch.broadcast_to(c, (n,)) for c in old]), (), None)
        table = self._scatter_rows(cached[0], values, idx, keep)
        fresh = table.unbind(0)
        self._params = params._replace(load_mass=fresh[0], attitude_gain=None if gain is None else fresh[1],
                                       task_params=tuple(fresh[1 if gain is None else 2:]))
        self._param_table = (table, fresh, self._params)

    def _reset_state_rows(self, idx: torch.Tensor, keep: torch.Tensor, values: torch.Tensor,
                          host_states: np.ndarray | None) -> None:
        """The physical states of the rows `idx` from `values` (D, count) (`host_states`: the
        same (count, D) on the host, or None: taken from `values`), their step and impulse
        pointer at 0 and their cable phase, then the reset kicks under the new episode parameters."""
        cfg = self._cfg
        graph_free = not self.differentiable
        state = self._state
        if graph_free:
            # The state table, step and pointer are this env's own buffers (observations, infos and
            # `state` are fresh tensors): write the reset rows in place, in one scatter each.
            self._table.index_copy_(1, idx, values)
            table = self._table
        else:
            table = self._scatter_rows(self._table, values, idx, keep)
        pointer, taut = state.impulse_pointer, state.cable_taut
        if cfg.hybrid:
            taut = taut.clone()
            states = self._host(values.T) if host_states is None else host_states  # float64 (Philox draws)
            taut[idx] = torch.as_tensor(episode_start.cable_taut(cfg, states, self._tolerance), device=self.device)
        if cfg.disturbances.impulses or cfg.hybrid:  # the hybrid cable: a separating full-length cable jerks
            kicked = functional.reset_kicks(cfg, self._params, unflatten(table.unbind(0)), self.ops, taut)
            table = torch.where(keep[None, :], torch.stack(flatten(kicked[0])), table)
            pointer = torch.where(keep, kicked[1], pointer)
            if cfg.hybrid:
                taut = torch.where(keep, kicked[2], taut)
        elif graph_free:
            pointer.index_fill_(0, idx, 0)
        else:
            pointer = torch.where(keep, torch.zeros_like(pointer), pointer)
        if graph_free:
            step = state.step
            step.index_fill_(0, idx, 0)
        else:
            step = torch.where(keep, torch.zeros_like(state.step), state.step)
        if not (table is state.x and step is state.step and pointer is state.impulse_pointer
                and taut is state.cable_taut):  # (else every row was written in place)
            self._set_table(table, step=step, impulse_pointer=pointer, cable_taut=taut)

    def _set_state(self, given: Any, checked: np.ndarray, taut: np.ndarray | None) -> None:
        """The given tensor itself becomes the state (its graph kept in differentiable mode; it is
        never written), else the validated host copy."""
        n, dim = self.num_envs, self._cfg.state_dim
        if isinstance(given, torch.Tensor) and given.shape[-1] == dim:
            x = torch.broadcast_to(given.to(self.device, self.dtype), (n, dim))
        else:
            x = self._tensor(checked)
        table = x.t().contiguous()
        if taut is not None:
            released, taut = functional.release_boundary(self._cfg, self._params, unflatten(table.unbind(0)),
                                                         torch.as_tensor(taut, device=self.device), self.ops)
            table = torch.stack(flatten(released))
        self._set_table(table, cable_taut=taut)
        result = functional.observe(self._cfg, self._rows_state(), self._params, self.ops)
        self._obs = self._assemble(result.observation)

    # -- step -----------------------------------------------------------------------------------------
    def _assemble(self, components: tuple, finite: torch.Tensor | None = None, old_obs: torch.Tensor | None = None
                  ) -> torch.Tensor:
        """The (N, D) observation from its components (:func:`_observation_table`)."""
        return _observation_table(components, self._obs_bounds, self.obs_dtype, self.num_envs, finite, old_obs)

    def _transition(self, actions: torch.Tensor, kicks: tuple | None, fresh: torch.Tensor | None) -> tuple:
        if fresh is not None:
            packed, obs, reward, flags, info = self._reset_step(self._state, self._params, actions, self._obs, kicks,
                                                                fresh.to(self.dtype))
        else:
            packed, obs, reward, flags, info = self._kernel(self._state, self._params, actions, self._obs, kicks)
        self._state, self._leaves = packed, None
        terminated, truncated, done = (flags != 0.0).unbind(0)
        return obs, reward, terminated, truncated, done, info

    def _observe_fresh_rows(self, rows: torch.Tensor, obs: torch.Tensor, info: dict) -> tuple:
        return self._refresh(self._state, self._params, rows.to(self.dtype), obs, info)

    def _publish_info(self, info: dict[str, Any], final: bool = False) -> dict[str, torch.Tensor]:
        return self._infos.publish(info, self._params)

    @staticmethod
    def _final_observations(obs: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        return obs  # dense (N, D): rows valid where info["_final_obs"]

    def _action_rows(self, actions: Any) -> torch.Tensor:
        return _action_table(actions, self.num_envs, self.dtype, self.device)



def _parameter_tensor(value: Any, name: str, low: float, high: float, n: int, device: torch.device,
                      dtype: torch.dtype) -> torch.Tensor:
    """`value` (a number, array or tensor of shape (), (1,) or (n,)) as a tensor of `dtype` on
    `device`, within [low, high] (low excluded when 0), or a ValueError naming `name`."""
    if isinstance(value, torch.Tensor):
        if value.dtype == torch.bool or value.is_complex():
            raise ValueError(f"{name} must be real numbers (not {value.dtype}), got {value!r}")
        tensor = value.to(device=device, dtype=dtype)
    else:
        tensor = torch.as_tensor(_validate.real_array(value, name), dtype=dtype, device=device)
    if tuple(tensor.shape) not in ((), (1,), (n,)):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got shape {tuple(tensor.shape)}")
    checked = tensor.detach()
    inside = (checked > low) if low == 0.0 else (checked >= low)
    if not bool(torch.all(torch.isfinite(checked) & inside & (checked <= high))):
        bound = f"(0, {high:g}]" if low == 0.0 else f"[{low:g}, {high:g}]"
        raise ValueError(f"{name} must be finite and lie in {bound}, got {value!r}")
    return tensor


def _onto_cable_length(table: torch.Tensor, params: EpisodeParams, old_length: Any, taut: torch.Tensor | None
                       ) -> torch.Tensor:
    """The state table (D, N) projected onto Ω_x of ``params.cable_length`` (only the `taut`
    rows with the hybrid cable, where a slack row must satisfy 0.05·L <= |P − p| <= L).

    The move is x + (Π_L(x) − Π_L₀(x)), L₀ the length the state lies on (Π the package's
    projection): the same as Π_L(x) to rounding, with its gradient in L, and exactly x when
    L = L₀, so a parameter that only becomes a tensor (to take gradients) changes nothing."""
    n = table.shape[1]
    x = tuple(table.unbind(0))
    M, m = params.quad_mass, params.load_mass
    moved = project_components(x, M, m, params.cable_length)
    unmoved = project_components(x, M, m, old_length)
    projected = tuple(torch.broadcast_to(c + (a - b), (n,)) for c, a, b in zip(x, moved, unmoved))
    if taut is not None:
        length = torch.linalg.vector_norm(torch.stack(x[6:9]) - torch.stack(x[0:3]), dim=0).detach()
        L = torch.broadcast_to(torch.as_tensor(params.cable_length, dtype=table.dtype, device=table.device).detach(),
                               (n,))
        bad = ~taut & ((length > L) | (length < MIN_LENGTH_RATIO * L))
        if bool(bad.any()):
            raise ValueError(f"cable_length must lie in [|P - p|, |P - p|/{MIN_LENGTH_RATIO}] for the slack "
                             f"rows {torch.nonzero(bad).flatten().tolist()} (their span |P - p| is "
                             f"{length[bad].tolist()} m)")
        projected = tuple(torch.where(taut, c, old) for c, old in zip(projected, x))
    return torch.stack(projected)


def _action_table(actions: Any, n: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """Actions (n, 3) as validated (3, n) rows of `dtype` on `device`: each component
    contiguous, so that inductor vectorises the step."""
    host = None
    if type(actions) is np.ndarray and actions.dtype in _validate.HOST_FLOAT_DTYPES:
        host = actions  # checked below (shape, finite)
    elif not isinstance(actions, torch.Tensor):
        host = _validate.real_array(actions, "actions")  # float64, finite
    elif actions.dtype == torch.bool or actions.is_complex():
        raise ValueError(f"actions must be real numbers (not {actions.dtype})")
    elif actions.device.type == "cpu" and not actions.requires_grad and actions.dtype != torch.bfloat16:
        host = actions.numpy()  # (bfloat16 has no numpy dtype: it takes the tensor path)
    if host is not None:  # numpy transposes 4x faster than torch
        if host.shape != (n, 3):
            raise ValueError(f"actions must have shape ({n}, 3), got shape {host.shape}")
        host = np.ascontiguousarray(host.T, dtype=np.float64 if dtype == torch.float64 else np.float32)
        if not np.isfinite(host).all():
            raise ValueError("actions must be finite (NaN or inf)")
        return torch.from_numpy(host).to(device)
    a = actions.to(device=device, dtype=dtype)
    if tuple(a.shape) != (n, 3):
        raise ValueError(f"actions must have shape ({n}, 3), got shape {tuple(a.shape)}")
    if not bool((a.detach() * 0.0).sum() == 0.0):  # 0·a is NaN where a is not finite (one reduction)
        raise ValueError("actions must be finite (NaN or inf)")
    return torch.stack(a.unbind(1))


class _InfoLayout:
    """The info values' kinds (``INFO_SPEC``) as a kernel converts them: (N,) or (N, k) tensors
    of the engine's dtype (int64 for kind "i"). Structural (one per compiled model variant): the
    configuration and N come with each call.

    Values that are Python numbers for the configuration stay numbers, so that a compiled step
    does not write them out every step; the episode parameters themselves (the load mass, the
    attitude gain) are ``_EPISODE_PARAMETER`` (a compiled step that returned its own input would
    rebuild it as a view on every call) and the configuration's own numbers (the alive bonus,
    data in a compiled step) ``_CONFIGURATION_VALUE``: :meth:`_TensorInfo.publish` turns them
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
            if key in _CONFIGURATION_KEYS:
                info[key] = _CONFIGURATION_VALUE
            elif key in _PARAMETER_KEYS and value is getattr(params, key) and value.dtype == dtype \
                    and value.shape == (n,):
                info[key] = _EPISODE_PARAMETER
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
            value, new = (v if isinstance(v, torch.Tensor) else self._constant(kind, v, n) for v in (value, new))
            merged[key] = torch.where(_row_mask(rows, value) != 0.0, new, value)
        return merged

    def _constant(self, kind: str, value: Any, n: Any) -> torch.Tensor:
        """A number of the kernel's info as its (N,) or (N, k) rows."""
        base = torch.as_tensor(value if kind == "v" else (value,), dtype=torch.int64 if kind == "i" else self.dtype,
                               device=self.device)
        return base.expand(n, len(base)) if kind == "v" else base.expand(n)


class _TensorInfo:
    """The torch engine's info values of one env: its kernels' info (:class:`_InfoLayout`), published
    with the configuration's constants as cached expanded (stride-0, read-only) rows."""

    def __init__(self, cfg: EnvConfig, n: int, dtype: torch.dtype, device: torch.device) -> None:
        self.cfg, self.n, self.dtype, self.device = cfg, n, dtype, device
        self.kinds = dict(functional.info_spec(cfg))
        self.layout = _InfoLayout(self.kinds, dtype, device)
        self._constant_rows: dict[tuple, torch.Tensor] = {}

    def convert(self, result: StepResult, params: EpisodeParams, ops: Any) -> dict[str, Any]:
        """The info values of `result` as a kernel's info (:meth:`_InfoLayout.convert`)."""
        return self.layout.convert(self.cfg, result, params, ops, self.n)

    def publish(self, info: dict[str, Any], params: EpisodeParams) -> dict[str, torch.Tensor]:
        """`info` with its constant entries as cached expanded (stride-0, read-only) rows, and
        the episode parameters `params` in place of ``_EPISODE_PARAMETER``."""
        published, rows = {}, self._constant_rows
        for key, value in info.items():  # (a loop: one lookup per constant, no call, when cached)
            if isinstance(value, torch.Tensor):
                published[key] = value
            elif value is _EPISODE_PARAMETER:
                published[key] = getattr(params, key)
            else:
                row = rows.get((key, value))
                published[key] = row if row is not None else self.constant_row(key, value)
        return published

    def constant_row(self, key: str, value: Any) -> torch.Tensor:
        if value is _CONFIGURATION_VALUE:
            value = getattr(self.cfg, _CONFIGURATION_KEYS[key])
        cache_key = (key, value)
        if cache_key not in self._constant_rows:
            kind = self.kinds[key]
            base = torch.as_tensor(value if kind == "v" else (value,), dtype=torch.int64 if kind == "i" else self.dtype,
                                   device=self.device)
            self._constant_rows[cache_key] = base.expand(self.n, len(base)) if kind == "v" else base.expand(self.n)
        return self._constant_rows[cache_key]

    def merge(self, rows: torch.Tensor, info: dict[str, Any], fresh: dict[str, Any]) -> dict[str, Any]:
        """The kernel info `info` with the rows `rows` (0/1) taken from `fresh` (pure)."""
        return self.layout.merge(rows, info, fresh, self.n)


def _observation_table(components: tuple, bounds: tuple, obs_dtype: torch.dtype, n: Any,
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


class _KernelArgs(NamedTuple):
    """What a kernel reads besides its tensors: the step's configuration (an :class:`EnvConfig`,
    or a :class:`~slungload_gym.config.StepConfig` of data in a compiled kernel), the info
    layout, the observation's bounds and dtype, the episode length and the ops namespace."""

    config: Any
    layout: _InfoLayout
    bounds: tuple
    max_steps: Any
    ops: Any
    obs_dtype: torch.dtype


def _step_rows(args: _KernelArgs, state: EpisodeState, params: EpisodeParams, action: torch.Tensor,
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
    obs = _observation_table(result.observation, args.bounds, args.obs_dtype, n, result.finite, old_obs)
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


def _refresh_rows(args: _KernelArgs, state: EpisodeState, params: EpisodeParams, rows: torch.Tensor,
                  obs: torch.Tensor, info: dict) -> tuple:
    """Observation and info of the fresh episodes in `rows` (0/1, `state` packed), merged into
    obs and info (pure; compiled with ``compile=True``)."""
    n = state.x.shape[1]
    fresh = functional.observe(args.config, state._replace(x=unflatten(state.x.unbind(0))), params, args.ops)
    obs = torch.where(rows[:, None] != 0.0, _observation_table(fresh.observation, args.bounds, args.obs_dtype, n), obs)
    return obs, args.layout.merge(rows, info, args.layout.convert(args.config, fresh, params, args.ops, n), n)


_KERNELS = ("step", "step with resets", "reset observation")  # as _kernels returns them (after the env)


class _Program:
    """The compiled kernels of one model variant (:func:`_model_variant`) at one N, or at every N
    (`static` False: N a dynamic dimension), shared by every env of the process with that variant,
    whatever its numbers: each kernel takes the env's numbers (the configuration's
    :class:`~slungload_gym.config.StepConfig` numbers, the observation bounds, the episode length,
    M and L) as one 1-D float64 tensor (:func:`_program_key` says which program an env gets)."""

    def __init__(self, structure: tuple, cfg: EnvConfig, dtype: torch.dtype, device: torch.device,
                 obs_dtype: torch.dtype, static: bool) -> None:
        self.structure, self.obs_dim, self.obs_dtype, self.static = structure, cfg.obs_dim, obs_dtype, static
        self.ops = torch_ops(device, dtype)
        self.layout = _InfoLayout(dict(functional.info_spec(cfg)), dtype, device)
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

    def _args(self, numbers: torch.Tensor, params: Any) -> tuple[_KernelArgs, EpisodeParams]:
        """The kernel's arguments read from `numbers` (:func:`_env_numbers`' layout), and the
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
        return _KernelArgs(config, self.layout, bounds, max_steps, self.ops, self.obs_dtype), params

    def _step(self, numbers: torch.Tensor, state: EpisodeState, params: EpisodeParams, action: torch.Tensor,
              old_obs: torch.Tensor, random_kicks: Any, rows: torch.Tensor | None = None) -> tuple:
        args, params = self._args(numbers, params)
        return _step_rows(args, state, params, action, old_obs, random_kicks, rows)

    def _refresh(self, numbers: torch.Tensor, state: EpisodeState, params: EpisodeParams, rows: torch.Tensor,
                 obs: torch.Tensor, info: dict) -> tuple:
        args, params = self._args(numbers, params)
        return _refresh_rows(args, state, params, rows, obs, info)


_FUSION_LIMITS = {"realize_acc_reads_threshold": 200, "realize_opcount_threshold": 200}
_PROGRAMS: dict[tuple, _Program] = {}  # the process's compiled model variants, by _program_key


def _model_variant(env: TorchSlungLoadVectorEnv) -> tuple:
    """What selects a compiled graph besides N: the step's structure, the engine's dtype and
    device, and the observation dtype."""
    return (StepConfig.structure(env._cfg), env.dtype, env.device, env.obs_dtype)


def _program_key(env: TorchSlungLoadVectorEnv) -> tuple:
    """(model variant, N) for the first size of a variant in the process, and for N = 1 (a size
    dynamo specialises): a graph of fixed N, the fastest (a graph of dynamic N keeps some
    intermediates in memory: its step took 1.15-1.3x as long at N = 4096); (model variant, None),
    N dynamic, for every further size: one more compile, then any N reuses it."""
    variant, n = _model_variant(env), env.num_envs
    if (variant, n) in _PROGRAMS or n == 1 or not any(key[0] == variant and key[1] != 1 for key in _PROGRAMS):
        return variant, n
    return variant, None


def _env_numbers(env: TorchSlungLoadVectorEnv, quad_mass: Any, cable_length: Any) -> torch.Tensor:
    """`env`'s numbers as a compiled kernel reads them (:meth:`_Program._args`): the observation's
    low and high bounds, the episode length, M and L (NaN where tensors of the episode), then
    :meth:`StepConfig.numbers`."""
    low, high = env._obs_bounds
    own = tuple(value if type(value) is float else math.nan for value in (quad_mass, cable_length))
    values = (*low, *high, float(env.max_episode_steps), *own, *StepConfig.numbers(env._cfg))
    return torch.tensor(values, dtype=torch.float64, device=env.device)


def _kernels(env: TorchSlungLoadVectorEnv, compile: bool) -> tuple:
    """`env`'s step, refresh and reset-step kernels (eager, or its model variant's compiled
    kernels bound to its numbers, behind :func:`announce_first_call`), and whether they are compiled."""
    args = _KernelArgs(env._cfg, env._infos.layout, env._obs_bounds, env.max_episode_steps, env.ops, env.obs_dtype)
    eager = (functools.partial(_step_rows, args), functools.partial(_refresh_rows, args),
             functools.partial(_step_rows, args))
    if compile and env._cfg.hybrid:
        warnings.warn("compile=True with cable_model='hybrid': locating slack and jerk events takes host-side "
                      "decisions (graph breaks, minute-long compiles); running eager", RuntimeWarning, stacklevel=3)
        return (*eager, False)
    if not compile:
        return (*eager, False)
    if env.device.type == "cpu" and not _have_cpp_compiler():
        warnings.warn("compile=True needs a C++ compiler for torch.compile on CPU (none found): running eager",
                      RuntimeWarning, stacklevel=3)
        return (*eager, False)
    key = _program_key(env)
    if key not in _PROGRAMS:
        _PROGRAMS[key] = _Program(key[0][0], env._cfg, env.dtype, env.device, env.obs_dtype, key[1] is not None)
    program = _PROGRAMS[key]
    bound = tuple(_bound_kernel(env, program, index) for index in range(3))
    return bound[0], bound[2], bound[1], True


def _bound_kernel(env: TorchSlungLoadVectorEnv, program: _Program, index: int) -> Any:
    """The program's kernel `index` as `env` calls it, ``(state, params, *rest)``: with its numbers
    (kept while M and L are the same objects), and M and L as None where they are floats (in the
    numbers). Its first call marks N dynamic and says when it compiles (:func:`announce_first_call`)."""
    compiled = program.kernels[index]
    cache: list = [None, None, None]

    def kernel(state: EpisodeState, params: EpisodeParams, *rest: Any) -> tuple:
        quad_mass, cable_length = params.quad_mass, params.cable_length
        if quad_mass is not cache[0] or cable_length is not cache[1]:
            cache[:] = quad_mass, cable_length, _env_numbers(env, quad_mass, cable_length)
        return compiled(cache[2], state, _kernel_params(env, params), *rest)

    attr = ("_kernel", "_reset_step", "_refresh")[index]

    def first_call(state: EpisodeState, params: EpisodeParams, *rest: Any) -> tuple:
        if not program.static:
            _mark_batch_dynamic(state, _kernel_params(env, params), rest, index)
        if program.started[index]:
            setattr(env, attr, kernel)
            return kernel(state, params, *rest)
        program.started[index] = True
        return announce_first_call(env, attr, kernel, _KERNELS[index])(state, params, *rest)

    return first_call


def _kernel_params(env: TorchSlungLoadVectorEnv, params: EpisodeParams) -> Any:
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
    object (and at most 8 entries in it): each compiled model variant (:class:`_Program`) and
    each team env gets its own."""
    func = method.__func__
    copy = types.FunctionType(func.__code__.replace(), func.__globals__, func.__name__, func.__defaults__,
                              func.__closure__)
    copy.__kwdefaults__, copy.__qualname__ = func.__kwdefaults__, func.__qualname__
    return types.MethodType(copy, method.__self__)


def _numpy(tensor: torch.Tensor, memo: dict) -> np.ndarray:
    """`tensor` as a numpy array, converted once per `memo` (a CPU tensor without a graph is
    viewed directly: no detach, no copy); a stride-0 row comes out read-only."""
    array = memo.get(id(tensor))
    if array is None:
        array = tensor.numpy() if tensor.is_cpu and not tensor.requires_grad else tensor.detach().cpu().numpy()
        if 0 in array.strides:
            array = array.view()
            array.flags.writeable = False
        memo[id(tensor)] = array
    return array


def _row_mask(rows: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """The (N,) row mask shaped to broadcast against an (N, ...) value."""
    return rows.reshape(rows.shape + (1,) * (value.dim() - 1))


class NumpyView(VectorWrapper):
    """A torch-engine vector env seen through numpy at the boundary (for SB3 and other numpy
    clients): actions in as arrays, observations, rewards, flags and infos out as numpy arrays;
    a SAME_STEP ``final_obs`` becomes Gymnasium's object array (row i set where it ended)."""

    def __init__(self, env: VectorEnv) -> None:
        super().__init__(env)

    @staticmethod
    def _array(value: Any, memo: dict | None = None) -> Any:
        """Tensors as numpy arrays (each tensor once: the ``_key`` masks share one), through dicts.
        Stride-0 rows (the info's constants) come out read-only."""
        memo = {} if memo is None else memo
        if isinstance(value, torch.Tensor):
            return _numpy(value, memo)
        if isinstance(value, dict):
            out = {}
            for key, item in value.items():  # one level inline: an info dict is mostly tensors
                out[key] = _numpy(item, memo) if isinstance(item, torch.Tensor) else \
                    NumpyView._array(item, memo) if isinstance(item, dict) else item
            return out
        return value

    def reset(self, *, seed: Any = None, options: Any = None):
        obs, info = self.env.reset(seed=seed, options=options)
        return self._array(obs), self._array(info)

    def step(self, actions: Any):
        obs, reward, terminated, truncated, info = self.env.step(actions)
        info = self._array(info)
        if "final_obs" in info:
            dense, rows = info["final_obs"], info["_final_obs"]
            final = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(rows):
                final[i] = dense[i]
            info["final_obs"] = final
        return (self._array(obs), self._array(reward).astype(np.float64), self._array(terminated),
                self._array(truncated), info)
