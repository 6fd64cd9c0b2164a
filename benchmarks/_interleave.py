"""What the before/after benchmarks share (``lag.py``, ``engines.py``, ``hybrid_events.py``,
``team.py``): an older package tree imported beside this one under another name, timed blocks
of env steps, those blocks interleaved across the envs compared, the clock they are timed on, and
the statistics read from the blocks.

Interleaving is the point: on a shared machine whose speed drifts or swings within seconds, one
block of each env per repeat (in a fixed or a rotating order) makes every env meet the same fast
and slow phases, so their ratio is steadier than that of separate runs.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

# "wall": wall-clock time. "cpu": this process's CPU time (time.process_time): on a machine shared
# with other jobs the time this process waits for a core does not count (with one torch thread the
# step runs on the main thread, so CPU time is its work; memory and cache contention still count).
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def import_baseline(directory: str | os.PathLike, name: str = "slungload_gym_old") -> str:
    """Make an older tree's package importable beside this one as `name` and return `name`.

    `directory` holds that package already renamed `name` (its imports are relative, so both
    load side by side), e.g. ``mkdir /tmp/old && git archive main slungload_gym | tar -x -C
    /tmp/old && mv /tmp/old/slungload_gym /tmp/old/slungload_gym_old``; or it is a checkout, whose
    ``slungload_gym/`` is then copied under `name` into a temporary folder."""
    directory = Path(directory)
    if not (directory / name).is_dir():
        folder = Path(tempfile.mkdtemp(prefix=f"{name}_"))
        shutil.copytree(directory / "slungload_gym", folder / name)
        directory = folder
    sys.path.insert(0, str(directory))
    importlib.invalidate_caches()
    return name


def load_module_file(path: str | os.PathLike, name: str) -> ModuleType:
    """The module of the file `path` loaded under the dotted `name` (e.g. an earlier
    ``slungload_gym/_hybrid.py`` as ``slungload_gym._hybrid_before``: its relative imports then
    resolve in this tree's package)."""
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def warm_up(env: Any, actions: list, steps: int = 3) -> None:
    """Reset `env` (seed 0) and step it `steps` times (first compiles, caches, allocations)."""
    env.reset(seed=0)
    for i in range(steps):
        env.step(actions[i % len(actions)])


def env_steps_per_second(env: Any, actions: list, seconds: float, clock: Callable[[], float] = time.perf_counter,
                         min_steps: int = 3, observe: Callable[[tuple], None] | None = None) -> float:
    """env-steps/s of one timed block: `env` stepped with `actions` cycled until at least `seconds`
    on `clock` and `min_steps` steps (``seconds = 0``: exactly `min_steps`). A single env (no
    ``num_envs``) is reset where its episode ends, inside the block as a vector env's autoreset
    is; ``observe`` receives each step's result."""
    width = getattr(env, "num_envs", None)
    steps, start = 0, clock()
    while True:
        result = env.step(actions[steps % len(actions)])
        if width is None and (result[2] or result[3]):
            env.reset()
        if observe is not None:
            observe(result)
        steps += 1
        elapsed = clock() - start
        if elapsed >= seconds and steps >= min_steps:
            return (width or 1) * steps / elapsed


def interleaved(blocks: dict[Any, Callable[[], float]], repeats: int, rotate: bool = False,
                setup: dict[Any, Callable[[], None]] | None = None) -> dict[Any, list[float]]:
    """The rates of `repeats` rounds of one block of each of `blocks` (key: a function that times
    one block and returns its rate), in the keys' order or, with `rotate`, that order rotated by
    one per round (each key leads in turn); ``setup[key]()`` runs before each block of that key."""
    keys, setup = list(blocks), setup or {}
    rates: dict[Any, list[float]] = {key: [] for key in keys}
    for r in range(repeats):
        shift = r % len(keys) if rotate else 0
        for key in keys[shift:] + keys[:shift]:
            if key in setup:
                setup[key]()
            rates[key].append(blocks[key]())
    return rates


def best(rates: dict[Any, list[float]]) -> dict[Any, float]:
    """The fastest block of each key."""
    return {key: max(values) for key, values in rates.items()}


def paired_ratio(rates: dict[Any, list[float]], a: Any, b: Any) -> float:
    """a / b as the median over the rounds of the ratio of their blocks in the same round (blocks
    close in time meet the same machine speed)."""
    return statistics.median(x / y for x, y in zip(rates[a], rates[b]))


def cpu_name() -> str:
    """The CPU's model name (/proc/cpuinfo), else what the platform module says."""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    return platform.processor() or platform.machine()
