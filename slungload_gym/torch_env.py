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
and the one-graph step (with ``compile=True`` compiled once per model variant and process:
:class:`~slungload_gym.torch_program.Program`), autograd (:meth:`~TorchSlungLoadVectorEnv.set_episode_params`,
:meth:`~TorchSlungLoadVectorEnv.detach`), pickling, and ``_TensorInfo``, its one conversion of
the info values. :class:`NumpyView` shows it to numpy clients.
"""

from __future__ import annotations

from typing import Any, Mapping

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
from .config import EnvConfig
from .functional import EpisodeParams, EpisodeState
from .observation import observation_bounds
from .torch_program import (CONFIGURATION_KEYS, CONFIGURATION_VALUE, EPISODE_PARAMETER, InfoLayout, bind_one_graph,
                            constant_rows, kernels, observation_table)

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



def _detached(value: Any) -> Any:
    """`value` with every tensor in it (through tuples and named tuples) detached from its graph;
    a tensor outside any graph is returned itself, so that the parameter table kept for the
    compiled step still recognises its rows after :meth:`detach` (else the step recompiles)."""
    if isinstance(value, torch.Tensor):
        return value.detach() if value.requires_grad else value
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
        compile: run the step under ``torch.compile``. With ``episode_draws="counter"`` (the v2
            ids) each :meth:`step` is one compiled call in every autoreset mode, the autoreset's
            draws and writes included (:class:`~slungload_gym.torch_program.OneGraphStep`); with
            the legacy draws the reset of ended sub-envs runs on the host, outside the compiled
            kernel. Masks never cause recompiles. A process compiles each model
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
    ops: eagerly for the rows that reset, or, compiled, inside the one-graph step for every row,
    selected with ``where`` (the same values: each draw is a pure function of its counter).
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
        """The step, refresh and reset-step kernels: this class's methods, or compiled (once);
        compiled with ``episode_draws="counter"``, the one-graph step too."""
        self._kernel, self._refresh, self._reset_step, self.compiled, program = kernels(self, compile)
        counter = isinstance(self._draws, episode_start.CounterDraws)
        self._one_graph = bind_one_graph(self, program) if program is not None and counter else None

    # -- copies: pickle and deepcopy rebuild the ops namespace and the kernels -------------------------
    _UNPICKLED = ("ops", "_kernel", "_refresh", "_reset_step", "_one_graph", "_renderer")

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
        info = self._infos.publish(self._infos.layout.convert(cfg, result, self._params, self.ops, n), self._params)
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
        # Out of place: info values may alias the episode parameters.
        self._set_parameter_table(self._scatter_rows(self._parameter_table(), values, idx, keep))

    def _set_parameter_table(self, table: torch.Tensor) -> None:
        """Make the rows of `table` (P, N) the episode parameters (m, k̄ with the lag, the task's),
        the table kept with them."""
        fresh, gain = table.unbind(0), self._params.attitude_gain
        self._params = self._params._replace(load_mass=fresh[0], attitude_gain=None if gain is None else fresh[1],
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
        """The (N, D) observation from its components (:func:`observation_table`)."""
        return observation_table(components, self._obs_bounds, self.obs_dtype, self.num_envs, finite, old_obs)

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

    # -- one compiled call per step (compile=True, episode_draws="counter") ------------------------------
    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """One control period of every sub-env, with Gymnasium's autoreset (``autoreset_mode``).

        Compiled with ``episode_draws="counter"`` (the v2 ids), the whole step (action map,
        kicks, RK4, projection, evaluation, the autoreset's Philox draws and their ``where``
        into the done rows, info) is one compiled call in every autoreset mode
        (:class:`~slungload_gym.torch_program.OneGraphStep`); outside it only the actions are
        validated, the info is published and, with DISABLED, the ended rows refused (SAME_STEP:
        ``final_obs`` and ``final_info`` are added where a row ended, read after the call). Eager,
        with the legacy ``np_random`` draws, a differentiable env, a render mode or tensor-valued
        M or L (:meth:`set_episode_params`): the host autoreset of
        :meth:`~slungload_gym._batched.BatchedEngine.step` (the compiled kernel, then host draws
        and scatters)."""
        params = self._params
        if self._one_graph is None or self.render_mode is not None or self.differentiable or params is None \
                or type(params.quad_mass) is not float or type(params.cable_length) is not float:
            return super().step(actions)
        a = self._action_rows(actions)
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED and bool(self._needs_reset.any()):
            super().step(actions)  # raises: an ended sub-env cannot step with autoreset DISABLED
        tensors = (self._state, self._parameter_table(), (self._draws.word_table(), self._draws.episode), a, self._obs)
        with torch.no_grad():
            out = self._one_graph(*tensors, self._needs_reset)
        table, episode, state, obs, reward, flags, info = out[:7]
        terminated, truncated, done = (flags != 0.0).unbind(0)
        final = None
        if mode == AutoresetMode.SAME_STEP and bool(done.any()):  # with the ended episodes' parameters
            final = self._final_info(out[7], out[8], done)
        if table is not None:
            self._set_parameter_table(table)
            self._draws.advance(episode)
        self._state, self._leaves, self._obs = state, None, obs
        if mode != AutoresetMode.SAME_STEP:
            self._needs_reset = done
        info = self._with_masks(self._publish_info(info), self._all_rows)
        if final is not None:
            info.update(final)
        return obs, reward, terminated, truncated, info

    def _parameter_table(self) -> torch.Tensor:
        """The episode parameters (m, k̄ with the lag, the task's) as one (P, N) table: the kept
        one while they are its rows (surely so while ``_params`` is the EpisodeParams made with
        it), else a new one, kept from now on."""
        cached, params = self._param_table, self._params
        if cached is not None and cached[2] is params:
            return cached[0]
        gain = params.attitude_gain
        rows = (params.load_mass,) + (() if gain is None else (gain,)) + tuple(params.task_params)
        if cached is None or len(cached[1]) != len(rows) or any(a is not b for a, b in zip(cached[1], rows)):
            self._set_parameter_table(torch.stack([torch.broadcast_to(c, (self.num_envs,)) for c in rows]))
        return self._param_table[0]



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


class _TensorInfo:
    """The torch engine's info values of one env: its kernels' info (:class:`InfoLayout`), published
    with the configuration's constants as cached expanded (stride-0, read-only) rows."""

    def __init__(self, cfg: EnvConfig, n: int, dtype: torch.dtype, device: torch.device) -> None:
        self.cfg, self.n, self.dtype, self.device = cfg, n, dtype, device
        self.kinds = dict(functional.info_spec(cfg))
        self.layout = InfoLayout(self.kinds, dtype, device)
        self._constant_rows: dict[tuple, torch.Tensor] = {}

    def publish(self, info: dict[str, Any], params: EpisodeParams) -> dict[str, torch.Tensor]:
        """`info` with its constant entries as cached expanded (stride-0, read-only) rows, and
        the episode parameters `params` in place of ``EPISODE_PARAMETER``."""
        published, rows = {}, self._constant_rows
        for key, value in info.items():  # (a loop: one lookup per constant, no call, when cached)
            if isinstance(value, torch.Tensor):
                published[key] = value
            elif value is EPISODE_PARAMETER:
                published[key] = getattr(params, key)
            else:
                row = rows.get((key, value))
                published[key] = row if row is not None else self.constant_row(key, value)
        return published

    def constant_row(self, key: str, value: Any) -> torch.Tensor:
        """The info's constant `value` of `key` (``CONFIGURATION_VALUE``: the configuration's
        number) as cached (N,) or (N, k) expanded rows (:func:`constant_rows`)."""
        if value is CONFIGURATION_VALUE:
            value = getattr(self.cfg, CONFIGURATION_KEYS[key])
        cache_key = (key, value)
        if cache_key not in self._constant_rows:
            self._constant_rows[cache_key] = constant_rows(self.kinds[key], value, self.n, self.dtype, self.device)
        return self._constant_rows[cache_key]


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
