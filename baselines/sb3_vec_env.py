"""Stable-Baselines3 ``VecEnv`` adapter for Gymnasium vector environments with SAME_STEP autoreset.

``SB3VecEnvAdapter(vector_env)`` lets SB3 algorithms (PPO, SAC, ...) and wrappers (``VecMonitor``,
``VecNormalize``) drive a native batched ``gymnasium.vector.VectorEnv`` such as
``slungload_gym.vector_env.SlungLoadVectorEnv`` without one Python env object per sub-env.

Conventions (those of SB3's ``DummyVecEnv``):

* ``step_wait()`` returns ``(obs, rewards float32 (N,), dones bool (N,), infos list of N dicts)`` with
  ``dones = terminated | truncated``. Because the vector env autoresets in the SAME step, ``obs[i]`` of a
  done sub-env is already the first observation of its next episode, exactly as in ``DummyVecEnv``.
* Every info dict has ``"TimeLimit.truncated"`` (``truncated and not terminated``). A done sub-env's dict
  also holds ``"terminal_observation"`` (``info["final_obs"][i]``), the final step's info
  (``info["final_info"]`` row i; by default only its per-sub-env scalars such as ``"termination"``,
  ``"reward_*"``, see ``done_info_keys``) and ``"episode"`` when a Gymnasium ``RecordEpisodeStatistics``
  vector wrapper supplied it; the reset info of its new episode goes to ``self.reset_infos[i]``
  (rows built lazily on access).
* Cheap per-step infos: building N fresh dicts costs ~75 ns each (~300 us per step at N=4096), so by
  default every NON-done sub-env gets the same shared, read-only ``{"TimeLimit.truncated": False}``
  (a dict subclass: reading, ``.copy()``, ``deepcopy`` and pickling give/behave like plain dicts;
  writing raises ``TypeError``). SB3 only writes into done sub-envs' infos, which are fresh dicts.
  ``writable_infos=True`` gives fresh dicts everywhere (as ``DummyVecEnv``). The vector env's per-step
  info of non-done sub-envs is not copied: pass ``info_keys=("tension", ...)`` to copy the listed keys
  into every dict (implies fresh dicts), or read ``adapter.last_vector_info`` (the raw dict of arrays).
* ``reset()`` returns obs only and uses ``self._seeds`` / ``self._options`` once (SB3 2.x). Seeds
  ``[s, s+1, ..., s+N-1]`` (what ``VecEnv.seed(s)`` sets) are passed as the single int ``s``; other
  seed lists are passed as lists. Options must be the same for all sub-envs (one ``options`` dict is
  given to the vector env); differing per-sub-env options raise ``ValueError``.
* ``get_attr`` / ``set_attr`` / ``env_method`` act on the vector env (searching through its Gymnasium
  vector wrappers) and broadcast: ``get_attr(name)`` gives a list with one entry per requested index;
  a numpy array whose leading axis has length ``num_envs`` is split per sub-env (e.g. ``load_mass``),
  anything else is repeated. ``env_method`` calls the method once. ``render()`` shows sub-env 0 only.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

import slungload_gym  # noqa: F401  (registers the slungload_gym/* ids that make_sb3_vec_env takes)

__all__ = ["SB3VecEnvAdapter", "SharedStepInfo", "make_sb3_vec_env", "vector_info_row", "vector_info_rows", "InfoColumns"]

_SKIP_RESET_KEYS = frozenset({"final_obs", "_final_obs", "final_info", "_final_info", "episode", "_episode"})


class InfoColumns:
    """Sub-envs ``indices``' entries of a Gymnasium vector info dict (arrays of leading length N with
    optional ``_key`` masks, nested dicts), copied column by column (one fancy-index per key, so the
    cost grows with the number of keys rather than keys x indices); ``rows()`` builds the per-index
    dicts. Numeric scalars become Python scalars; array rows are copies."""

    __slots__ = ("count", "keys", "columns", "partial")

    def __init__(self, info: dict[str, Any], indices: Sequence[int], skip: frozenset[str] = frozenset(),
                 select: str | frozenset[str] = "all"):
        """``select``: ``"all"``, ``"scalars"`` (only entries with one value per sub-env: 1-D arrays,
        lists; no nested dicts or (N, k) arrays) or a set of key names."""
        self.count = len(indices)
        self.keys: list[str] = []  # present for every index
        self.columns: list[Sequence[Any]] = []
        self.partial: list[tuple[str, Sequence[Any], list[bool]]] = []  # masked off for some indices
        if not self.count:
            return
        index_array = np.asarray(indices, dtype=np.intp)
        presence: dict[int, Any] = {}  # id(mask) -> its rows at indices (masks are often one shared array)
        scalars = select == "scalars"
        if not isinstance(skip, frozenset) or not isinstance(select, (str, frozenset)):  # (hashable for the plan)
            skip, select = frozenset(skip), select if isinstance(select, str) else frozenset(select)
        for key, mask_key in _entry_plan(tuple(info), skip, select):
            value = info[key]
            if scalars and (isinstance(value, dict) or (isinstance(value, np.ndarray) and value.ndim != 1)):
                continue
            mask = None if mask_key is None else info[mask_key]
            present = None
            if mask is not None:
                present = presence.get(id(mask), False)
                if present is False:
                    present = np.asarray(mask)[index_array].tolist()
                    present = None if all(present) else () if not any(present) else present
                    presence[id(mask)] = present
                if present == ():
                    continue
            if isinstance(value, dict):
                column: Sequence[Any] = InfoColumns(value, indices).rows()
            elif isinstance(value, np.ndarray) and value.ndim >= 1:
                selected = value[index_array]
                column = selected.tolist() if selected.ndim == 1 and selected.dtype != object else list(selected)
            else:
                try:
                    column = [value[i] for i in indices]
                except (TypeError, IndexError, KeyError):
                    column = [value] * self.count  # a batch-wide scalar
            if present is None:
                self.keys.append(key)
                self.columns.append(column)
            else:
                self.partial.append((key, column, present))

    def rows(self) -> list[dict[str, Any]]:
        if self.keys:
            keys = self.keys
            rows = [dict(zip(keys, values)) for values in zip(*self.columns)]
        else:
            rows = [{} for _ in range(self.count)]
        for key, column, present in self.partial:
            for row, item, here in zip(rows, column, present):
                if here:
                    row[key] = item
        return rows


@functools.lru_cache(maxsize=64)
def _entry_plan(keys: tuple[str, ...], skip: frozenset[str], select: str | frozenset[str]) -> tuple:
    """(key, its ``_key`` mask's key or None) for the keys of an info dict that are neither masks nor in
    ``skip`` and that ``select`` names ("all" and "scalars": every key; the scalars' test needs the
    values). Worked out once per key set: a vector env gives the same keys at every step."""
    present = frozenset(keys)
    plan = []
    for key in keys:
        if key in skip or (key[:1] == "_" and key[1:] in present):
            continue  # skipped, or a mask
        if select != "all" and select != "scalars" and key not in select:
            continue
        plan.append((key, "_" + key if "_" + key in present else None))
    return tuple(plan)


def vector_info_rows(info: dict[str, Any], indices: Sequence[int], skip: frozenset[str] = frozenset()) -> list[dict[str, Any]]:
    """One dict per index in ``indices`` of a Gymnasium vector info dict (see ``InfoColumns``)."""
    return InfoColumns(info, indices, skip).rows()


def vector_info_row(info: dict[str, Any], index: int, skip: frozenset[str] = frozenset()) -> dict[str, Any]:
    """Sub-env ``index``'s entries of a Gymnasium vector info dict (see ``vector_info_rows``)."""
    return vector_info_rows(info, [index], skip)[0]


class SharedStepInfo(dict):
    """Read-only info dict shared by all non-done sub-envs (see module doc); copies are plain dicts."""

    __slots__ = ()

    def _read_only(self, *args: Any, **kwargs: Any) -> None:
        raise TypeError(
            "this info dict is shared read-only by the sub-envs that did not finish this step; "
            "create SB3VecEnvAdapter(..., writable_infos=True) to get one writable dict per sub-env"
        )

    __setitem__ = __delitem__ = update = pop = popitem = setdefault = clear = __ior__ = _read_only  # type: ignore[assignment]

    def __reduce__(self):
        return (dict, (dict(self),))

    def __copy__(self) -> dict[str, Any]:
        return dict(self)

    def __deepcopy__(self, memo: dict) -> dict[str, Any]:
        return dict(self)


_NOT_DONE_INFO = SharedStepInfo({"TimeLimit.truncated": False})


def _copy_obs(obs: VecEnvObs) -> VecEnvObs:
    if isinstance(obs, dict):
        return {key: np.array(value) for key, value in obs.items()}
    if isinstance(obs, tuple):
        return tuple(np.array(value) for value in obs)
    return np.array(obs)


def _obs_row(obs: Any, index: int) -> Any:
    if isinstance(obs, dict):
        return {key: np.array(value[index]) for key, value in obs.items()}
    if isinstance(obs, np.ndarray) and obs.dtype == object:
        return obs[index]  # Gymnasium's final_obs: each element is that sub-env's own array
    return np.array(obs[index])  # a row of a batch buffer: copy


class SB3VecEnvAdapter(VecEnv):
    """SB3 ``VecEnv`` view of a Gymnasium ``VectorEnv`` that autoresets in the SAME step (see module doc).

    :param vector_env: the Gymnasium vector env, e.g. ``gym.make_vec(id, N, vectorization_mode="vector_entry_point")``.
    :param info_keys: keys of the vector env's step info copied into every sub-env's info dict each step.
    :param done_info_keys: which entries of the vector env's final-step info (and reset info) go into a
        done sub-env's info dict (and ``reset_infos``): ``"scalars"`` (default: one value per sub-env,
        e.g. ``termination``, ``reward_*``, ``tension``; skips (N, k) arrays and nested dicts other than
        ``episode``), ``"all"``, or a sequence of key names (``()`` = only SB3's own keys).
    :param writable_infos: give every sub-env a fresh info dict each step (DummyVecEnv-like, slower)
        instead of one shared read-only dict for the sub-envs that did not finish.
    :param copy_obs: copy the returned observation batch (needed when the vector env reuses its buffer,
        because SB3 stores ``obs`` only after the next ``step``); costs one (N, obs_dim) copy.
    """

    def __init__(self, vector_env: VectorEnv, info_keys: Sequence[str] = (), copy_obs: bool = True,
                 writable_infos: bool = False, done_info_keys: str | Sequence[str] = "scalars"):
        if not isinstance(vector_env, (VectorEnv, VectorWrapper)):
            raise TypeError(f"vector_env must be a gymnasium.vector.VectorEnv, got {type(vector_env).__name__}")
        mode = vector_env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if isinstance(mode, str):
            mode = AutoresetMode(mode)
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"SB3VecEnvAdapter needs a vector env with autoreset_mode SAME_STEP (SB3 semantics), got {mode}; "
                "e.g. gym.make_vec(id, N, vectorization_mode='vector_entry_point', autoreset_mode='same_step') "
                "or SyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP)"
            )
        self.venv = vector_env
        self.info_keys = tuple(info_keys)
        if isinstance(done_info_keys, str):
            if done_info_keys not in ("scalars", "all"):
                raise ValueError(f"done_info_keys must be 'scalars', 'all' or a sequence of keys, got {done_info_keys!r}")
            self.done_info_keys: str | frozenset[str] = done_info_keys
        else:
            self.done_info_keys = frozenset(done_info_keys)
        self.copy_obs = bool(copy_obs)
        self.writable_infos = bool(writable_infos) or bool(self.info_keys)
        self.last_vector_info: dict[str, Any] = {}
        self._actions: np.ndarray | None = None
        self._pending_reset_infos: list[tuple[list[int], InfoColumns]] = []
        super().__init__(vector_env.num_envs, vector_env.single_observation_space, vector_env.single_action_space)
        self.metadata = {**vector_env.metadata, **self.metadata}

    @property
    def reset_infos(self) -> list[dict[str, Any]]:
        """Reset info of each sub-env's current episode (built on first access after autoresets)."""
        if self._pending_reset_infos:
            for indices, columns in self._pending_reset_infos:
                for i, row in zip(indices, columns.rows()):
                    self._reset_infos[i] = row
            self._pending_reset_infos.clear()
        return self._reset_infos

    @reset_infos.setter
    def reset_infos(self, value: list[dict[str, Any]]) -> None:
        self._pending_reset_infos = []
        self._reset_infos = value

    # --- core API -----------------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        obs, info = self.venv.reset(seed=self._batch_seed(), options=self._batch_options())
        self.last_vector_info = info
        self.reset_infos = InfoColumns(info, range(self.num_envs), _SKIP_RESET_KEYS, self.done_info_keys).rows()
        self._reset_seeds()
        self._reset_options()
        return _copy_obs(obs) if self.copy_obs else obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without a preceding step_async(actions)")
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        self.last_vector_info = info
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool)
        dones = terminated | truncated
        n = self.num_envs
        if self.info_keys:
            columns = [(key, info[key].tolist() if isinstance(info[key], np.ndarray) else info[key]) for key in self.info_keys]
            infos = [{"TimeLimit.truncated": False} for _ in range(n)]
            for key, column in columns:
                for d, value in zip(infos, column):
                    d[key] = value
        elif self.writable_infos:
            infos = [{"TimeLimit.truncated": False} for _ in range(n)]
        else:
            infos = [_NOT_DONE_INFO] * n
        if dones.any():
            self._fill_done_infos(infos, np.flatnonzero(dones).tolist(), terminated, truncated, info)
        if self.copy_obs:
            obs = _copy_obs(obs)
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def _fill_done_infos(self, infos, done_indices, terminated, truncated, info) -> None:
        if "final_obs" not in info:
            raise RuntimeError("vector env reported done sub-envs but no info['final_obs'] (not SAME_STEP autoreset?)")
        final_obs = info["final_obs"]
        final_info = info.get("final_info")
        select = self.done_info_keys
        final_rows = InfoColumns(final_info, done_indices, select=select).rows() if final_info and select else None
        episode = info.get("episode")
        episode_rows = None
        if isinstance(episode, dict):
            episode_rows = vector_info_rows(episode, done_indices)
            mask = info.get("_episode")
            present = [True] * len(done_indices) if mask is None else np.asarray(mask)[done_indices].tolist()
        if select:
            self._pending_reset_infos.append((done_indices, InfoColumns(info, done_indices, _SKIP_RESET_KEYS, select)))
        if len(self._pending_reset_infos) >= 32:  # bound the memory held while nobody reads reset_infos
            self.reset_infos  # noqa: B018  (materialises)
        time_limit = (truncated & ~terminated)[done_indices].tolist()
        for j, i in enumerate(done_indices):
            d = final_rows[j] if final_rows is not None else {}
            if self.writable_infos:
                infos[i].update(d)
                d = infos[i]
            else:
                infos[i] = d
            if episode_rows is not None and present[j]:
                d["episode"] = episode_rows[j]
            d["terminal_observation"] = _obs_row(final_obs, i)
            d["TimeLimit.truncated"] = time_limit[j]

    def close(self) -> None:
        self.venv.close()

    def _batch_seed(self) -> int | list[int | None] | None:
        seeds = list(self._seeds)
        if all(s is None for s in seeds):
            return None
        first = seeds[0]
        if first is not None and seeds == [first + i for i in range(self.num_envs)]:
            return int(first)
        return seeds

    def _batch_options(self) -> dict[str, Any] | None:
        options = self._options
        if all(not o for o in options):
            return None
        if any(o != options[0] for o in options[1:]):
            raise ValueError(
                "SB3VecEnvAdapter passes one options dict to the vector env; set_options() got different "
                "options per sub-env (give batched values inside one dict instead)"
            )
        return dict(options[0])

    # --- attributes / methods -------------------------------------------------------------------
    def _owner_of(self, name: str) -> Any:
        obj: Any = self.venv
        while True:
            try:
                getattr(obj, name)
                return obj
            except AttributeError:
                pass
            if isinstance(obj, VectorWrapper):
                obj = obj.env
            else:
                raise AttributeError(f"{type(self.venv).__name__} (and its vector wrappers) has no attribute {name!r}")

    def _split(self, value: Any, indices: list[int]) -> list[Any]:
        if isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == self.num_envs:
            return [value[i] for i in indices]
        return [value for _ in indices]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        indices = list(self._get_indices(indices))
        # VecEnv.__init__ asks for render_mode before self.venv may have it through wrappers
        return self._split(getattr(self._owner_of(attr_name), attr_name), indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        indices = list(self._get_indices(indices))
        try:
            owner = self._owner_of(attr_name)
            current = getattr(owner, attr_name)
        except AttributeError:
            owner, current = self.venv, None
        if indices == list(range(self.num_envs)):
            setattr(owner, attr_name, value)
        elif isinstance(current, np.ndarray) and current.ndim >= 1 and current.shape[0] == self.num_envs:
            current[indices] = value
        else:
            raise ValueError(
                f"cannot set {attr_name!r} for a subset of sub-envs: the vector env holds one value for all of them"
            )

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        indices = list(self._get_indices(indices))
        result = getattr(self._owner_of(method_name), method_name)(*method_args, **method_kwargs)
        return self._split(result, indices)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        indices = list(self._get_indices(indices))
        obj: Any = self.venv
        while True:
            if isinstance(obj, wrapper_class):
                return [True for _ in indices]
            if isinstance(obj, VectorWrapper):
                obj = obj.env
            else:
                break
        sub_envs = getattr(obj, "envs", None)  # SyncVectorEnv keeps real gym.Envs
        if isinstance(sub_envs, (list, tuple)) and len(sub_envs) == self.num_envs:
            from stable_baselines3.common.env_util import is_wrapped

            return [is_wrapped(sub_envs[i], wrapper_class) for i in indices]
        return [False for _ in indices]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        if frames is None:
            return [None]
        if isinstance(frames, np.ndarray) and frames.ndim == 3:
            return [frames]
        return [np.asarray(frames[0])]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """Frame of sub-env 0 (``rgb_array``), or the vector env's own ``human`` rendering."""
        return super().render(mode=mode)

    @property
    def vector_env(self) -> VectorEnv:
        return self.venv


def make_sb3_vec_env(env_id: str, num_envs: int, info_keys: Iterable[str] = (), **env_kwargs: Any) -> SB3VecEnvAdapter:
    """``SB3VecEnvAdapter(gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point",
    autoreset_mode="same_step", **env_kwargs))``.

    With ``backend="torch"`` (e.g. ``compile=True``) the torch engine is converted to numpy at the
    boundary (:class:`slungload_gym.torch_env.NumpyView`)."""
    env_kwargs.setdefault("autoreset_mode", AutoresetMode.SAME_STEP)
    vector_env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **env_kwargs)
    if env_kwargs.get("backend") == "torch":
        from slungload_gym.torch_env import NumpyView

        vector_env = NumpyView(vector_env)
    return SB3VecEnvAdapter(vector_env, info_keys=tuple(info_keys))
