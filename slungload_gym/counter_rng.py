"""Counter-based random draws (Philox4x32-10) written once over an array namespace.

A counter-based generator is a pure function ``words = philox(counter, key)``: no state is
carried from one draw to the next, so any draw can be computed anywhere, in any order, in one
vectorised operation (Salmon, Moraes, Dror & Shaw, "Parallel random numbers: as easy as 1, 2, 3",
SC'11; the generator of Random123's ``philox4x32_10`` and cuRAND's ``Philox_4x32_10``; JAX's
default, Threefry-2x32, is its sibling from the same paper). This module computes it with
integer array operations only, so numpy, torch on CPU and torch on CUDA give bitwise the same
words, and the torch path traces under ``torch.compile(fullgraph=True)`` without a graph break.

**Words.** :func:`philox4x32` maps a 4-word counter and a 2-word key (each word an integer
array in [0, 2³²), broadcast together) to 4 words. The words are held as ``uint64`` on numpy (the exact
32×32 → 64-bit product is one multiply) and as ``int64`` on torch (torch's unsigned types lack
arithmetic on CPU and CUDA), where the 32×32 product is split into two 32×16-bit products that
stay below 2⁴⁸, so no step overflows. :class:`WordBackend` holds that one difference; the
rounds are written once. It is checked against Random123's published known-answer vectors.

**Draws.** The counter of a draw encodes where it belongs: ``(block j, episode k, sub-env i,
stream s)``.

* ``j`` counts 4-word blocks within one episode (the draw index; ``first_block`` shifts it, e.g.
  by ``step · blocks_per_step`` for per-step kicks, per row if an array);
* ``k`` the episode of that sub-env (0 after a seeded reset, +1 at each further reset);
* ``i`` the sub-env index (or 0 when every sub-env has its own key, see below);
* ``s`` the purpose of the draw (initial state, per-episode parameters, kicks, ...), so that
  adding a draw of one purpose never shifts another.

So episode k of sub-env i is a pure function of ``(key, i, k)``: independent of N, of the other
rows and of when each sub-env resets. Value ``v`` of a draw comes from block ``v // per_block``,
so a longer draw extends a shorter one (prefix property). Per block:

* :func:`uniform` float64: 2 values from 53 bits each (``(w₀ >> 5)·2²⁶ + (w₁ >> 6)``, times
  2⁻⁵³), float32: 4 values from 24 bits each (``(w >> 8)·2⁻²⁴``); both exact, on [0, 1),
  scaled to [low, high) (a value that rounds up to ``high`` is moved to the float below it);
* :func:`normal`: 2 standard normals by Box–Muller from two float64 uniforms,
  ``√(−2 ln(1 − u₁))·(cos, sin)(2π u₂)``, computed in float64 (cast to float32 when asked), so
  the tail reaches 8.57σ. ``log``/``cos``/``sin`` are not correctly rounded in every libm, so
  normals agree across numpy and torch to a few ulp, not bitwise; words and uniforms are bitwise.

**Keys.** A key is 2 words. :func:`key_from_seed` hashes a seed into one (Philox of the seed's
words under a fixed key). :func:`key_from_generator` gives the key of the env's ``np_random``
right after ``super().reset(seed=seed)``: ``key_from_seed`` of its seed sequence's entropy,
which is the seed (``seed=None``: Gymnasium's 128 bits of fresh entropy), so Gymnasium's seeding
convention holds and the key does not depend on what else was drawn. :func:`keys_from_seeds` gives the keys
of seeds ``s … s + N − 1`` in one array operation (at N = 65536 building N Generators instead
took 5.8 s on the loaded development machine).

**Wired into the engines** by :class:`~slungload_gym.episode_start.CounterDraws` (the option
``episode_draws="counter"``, set by the v2 ids; the v1 ids keep the legacy ``np_random`` stream):

* At ``reset(seed=s)`` row i of an env of N rows (N = 1: the single env) gets the key of seed
  ``s + i`` (:func:`keys_from_seeds`, on the engine's device; the single env's equals
  :func:`key_from_generator` of its ``np_random``), sub-env index 0 and episode 0; a first reset
  without a seed gives every row the key of ``np_random`` and sub-env index i. Each further
  reset of a row is its next episode. So row i draws exactly what a single env seeded ``s + i``
  draws (the ``SyncVectorEnv`` convention), on every engine.
* Episode start: one :func:`uniform` call of 16 values per episode
  (``stream=STREAM_INITIAL_STATE``; the mass, the gain, the task's draws and the initial state
  each in fixed slots, :func:`~slungload_gym.episode_start.counter_episodes`).
* Random kicks of control period t: one :func:`uniform_and_normal` call (2 uniforms, 3
  normals) from block ``3·t`` (``stream=STREAM_KICKS``,
  :func:`~slungload_gym.episode_start.counter_kicks`). ``STREAM_PARAMETERS`` is not used yet.
* The torch engine draws on its device with torch ops: eagerly for the rows that reset
  (gathered by index), or, compiled, inside its one-graph step for all N rows, selected with
  ``where(done, new, old)`` (no host draw, no scatter, one graph:
  :class:`~slungload_gym.torch_program.OneGraphStep`).
  ``sub_env`` is for callers that share one key over rows (the unseeded first reset above, or
  the quads of a team).
* Pass ``backend=torch_words(device)`` (or let it be inferred from a tensor argument: that too
  traces without a graph break). Each Philox call adds about 300 nodes to a traced graph (10
  rounds of about 25 integer operations): draw all of a reset's values with one call (one
  stream, enough values, then slice) rather than one call per quantity.

Importing this module does not import torch; :func:`torch_words` does.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from ._validate import integer, is_tensor

__all__ = [
    "PHILOX_ROUNDS", "STREAM_INITIAL_STATE", "STREAM_PARAMETERS", "STREAM_KICKS",
    "WordBackend", "NUMPY_WORDS", "torch_words", "backend_for", "philox4x32", "block_words",
    "uniform", "normal", "uniform_and_normal", "key_from_generator", "key_from_seed", "keys_from_seeds", "SEED_KEY",
]

# Philox4x32 constants (Salmon et al. 2011, section 4.2; Random123 philox.h): the round
# multipliers and the Weyl key increments (golden ratio and sqrt(3) - 1, in 32 bits).
PHILOX_M0, PHILOX_M1 = 0xD2511F53, 0xCD9E8D57
PHILOX_W0, PHILOX_W1 = 0x9E3779B9, 0xBB67AE85
PHILOX_ROUNDS = 10
WORD_MASK = 0xFFFFFFFF
WORD_LIMIT = 1 << 32
SEED_LIMIT = 1 << 128  # seeds are hashed as four words
# The key under which seeds are hashed into keys (the first 64 bits of e, as Random123's kat
# vectors use those of pi): any fixed value would do.
SEED_KEY = (0xB7E15162, 0x8AED2A6A)

# Stream tags (counter word 3): one per purpose of a draw.
STREAM_INITIAL_STATE, STREAM_PARAMETERS, STREAM_KICKS = 0, 1, 2

_VALUES_PER_BLOCK = {("uniform", 64): 2, ("uniform", 32): 4, ("normal", 64): 2, ("normal", 32): 2}


class WordBackend:
    """How 32-bit words are held and multiplied on one array namespace.

    ``wide_product``: the namespace's word dtype holds the exact 64-bit product of two words
    (numpy ``uint64``); otherwise (``int64``) the product is split into 16-bit halves of the
    multiplier. ``device`` places the arrays it creates. ``check_values``: check that counter
    and key arrays lie in range (off: no host synchronisation per draw on CUDA in eager mode).
    """

    def __init__(self, xp: Any, word_dtype: Any, *, wide_product: bool, device: Any = None,
                 check_values: bool = True) -> None:
        self.xp = xp
        self.word_dtype = word_dtype
        self.wide_product = wide_product
        self.device = device
        self.check_values = check_values

    def mulhilo(self, word: Any, multiplier: int) -> tuple[Any, Any]:
        """The high and low 32-bit words of ``word · multiplier`` (exact)."""
        if self.wide_product:
            product = word * multiplier
            return product >> 32, product & WORD_MASK
        # word·M = (word·M_hi)·2¹⁶ + word·M_lo, each partial product < 2⁴⁸
        high_part = word * (multiplier >> 16)
        low_sum = word * (multiplier & 0xFFFF) + ((high_part & 0xFFFF) << 16)  # < 2⁴⁸ + 2³²
        return (high_part >> 16) + (low_sum >> 32), low_sum & WORD_MASK

    def words(self, value: Any, name: str) -> Any:
        """`value` (an int or an integer array of words in [0, 2³²)) in this backend's word
        dtype, or a ValueError naming `name`."""
        return self.counter(value, name, limit=WORD_LIMIT)

    def counter(self, value: Any, name: str, limit: int) -> Any:
        """`value` as words in [0, limit), or a ValueError naming `name` (the range is checked
        when ``check_values`` is set, and never under torch.compile, where values are unknown)."""
        xp = self.xp
        if isinstance(value, (list, tuple)):
            value = np.asarray(value)
        if not hasattr(value, "dtype") or getattr(value, "ndim", 1) == 0 and isinstance(value, np.ndarray):
            value = integer(value, name, minimum=0, maximum=limit - 1)
            return xp.asarray(value, dtype=self.word_dtype, device=self.device)
        if not _is_integer_dtype(value.dtype):
            raise ValueError(f"{name} must hold integers, got dtype {value.dtype}")
        if xp is not np:  # a numpy array onto the device; torch's unsigned types lack min and max
            value = xp.astype(xp.asarray(value, device=self.device), self.word_dtype)
        if self.check_values and not self.tracing() and math.prod(value.shape):
            low, high = int(xp.min(value)), int(xp.max(value))
            if low < 0 or high >= limit:
                raise ValueError(f"{name} must lie in [0, {limit}), got values in [{low}, {high}]")
        return xp.asarray(xp.astype(value, self.word_dtype), device=self.device)

    def tracing(self) -> bool:
        """Whether a torch.compile trace is running (values are not known then)."""
        if self.xp is np:
            return False
        import torch

        return torch.compiler.is_compiling()


def _is_integer_dtype(dtype: Any) -> bool:
    if isinstance(dtype, np.dtype):
        return dtype.kind in "iu"
    return not (dtype.is_floating_point or dtype.is_complex) and str(dtype) != "torch.bool"


NUMPY_WORDS = WordBackend(np, np.uint64, wide_product=True)


def torch_words(device: Any = None, *, check_values: bool = True) -> WordBackend:
    """The torch backend (int64 words, split products) on `device` (imports torch)."""
    import array_api_compat.torch as torch_xp

    return WordBackend(torch_xp, torch_xp.int64, wide_product=False, device=device, check_values=check_values)


def backend_for(*values: Any) -> WordBackend:
    """The torch backend on the device of the first tensor among `values`, else numpy's."""
    for value in values:
        if is_tensor(value):
            return torch_words(value.device)
    return NUMPY_WORDS


def philox4x32(counter: Sequence[Any], key: Sequence[Any], *, rounds: int = PHILOX_ROUNDS,
               backend: WordBackend | None = None) -> tuple[Any, Any, Any, Any]:
    """Philox4x32-`rounds` of a 4-word `counter` and a 2-word `key` (ints or integer arrays of
    words in [0, 2³²), broadcast together): 4 word arrays in the backend's word dtype."""
    backend = backend_for(*counter, *key) if backend is None else backend
    if len(counter) != 4:
        raise ValueError(f"counter must have 4 words, got {len(counter)}")
    if len(key) != 2:
        raise ValueError(f"key must have 2 words, got {len(key)}")
    rounds = integer(rounds, "rounds", minimum=1, maximum=16)
    c0, c1, c2, c3 = (backend.words(word, f"counter[{n}]") for n, word in enumerate(counter))
    k0, k1 = (backend.words(word, f"key[{n}]") for n, word in enumerate(key))
    return _rounds((c0, c1, c2, c3), (k0, k1), rounds, backend)


def _rounds(counter: tuple, key: tuple, rounds: int, backend: WordBackend) -> tuple[Any, Any, Any, Any]:
    c0, c1, c2, c3 = counter
    k0, k1 = key
    zero = (c0 ^ c1 ^ c2 ^ c3 ^ k0 ^ k1) & 0  # every lane and key word broadcast to one shape
    c0, c1, c2, c3, k0, k1 = c0 + zero, c1 + zero, c2 + zero, c3 + zero, k0 + zero, k1 + zero
    for round_index in range(rounds):
        if round_index:  # the key schedule: a Weyl sequence (Random123 _philox4x32bumpkey)
            k0, k1 = (k0 + PHILOX_W0) & WORD_MASK, (k1 + PHILOX_W1) & WORD_MASK
        hi0, lo0 = backend.mulhilo(c0, PHILOX_M0)
        hi1, lo1 = backend.mulhilo(c2, PHILOX_M1)
        c0, c1, c2, c3 = hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0
    return c0, c1, c2, c3


def block_words(key: Sequence[Any], sub_env: Any, episode: Any, blocks: int, *, stream: int = 0,
                first_block: Any = 0, backend: WordBackend | None = None) -> tuple[Any, Any, Any, Any]:
    """The 4 words of blocks ``first_block … first_block + blocks − 1`` of ``(key, sub_env,
    episode, stream)``: each of shape ``rows + (blocks,)``, where ``rows`` is the broadcast shape
    of the key words, `sub_env`, `episode` and `first_block` (ints or integer arrays)."""
    backend = backend_for(*key, sub_env, episode, first_block) if backend is None else backend
    if len(key) != 2:
        raise ValueError(f"key must have 2 words, got {len(key)}")
    blocks = integer(blocks, "blocks", minimum=1, maximum=WORD_LIMIT)
    stream = integer(stream, "stream", minimum=0, maximum=WORD_MASK)
    xp = backend.xp
    k0, k1 = (backend.words(word, f"key[{n}]")[..., None] for n, word in enumerate(key))
    sub_env = backend.words(sub_env, "sub_env")[..., None]
    episode = backend.words(episode, "episode")[..., None]
    first = backend.counter(first_block, "first_block", limit=WORD_LIMIT - blocks + 1)[..., None]
    block = first + xp.arange(blocks, dtype=backend.word_dtype, device=backend.device)
    stream_word = xp.asarray(stream, dtype=backend.word_dtype, device=backend.device)
    return _rounds((block, episode, sub_env, stream_word), (k0, k1), PHILOX_ROUNDS, backend)


def _float_bits(dtype: Any) -> int:
    """64 or 32 for a float64/float32 dtype (a name, a numpy or a torch dtype), else a ValueError."""
    for bits, name in ((64, "float64"), (32, "float32")):
        if isinstance(dtype, str):
            found = dtype == name
        elif isinstance(dtype, (type, np.dtype)):
            found = np.dtype(dtype) == np.dtype(name)
        else:  # a torch dtype (float16 and bfloat16 have 2 bytes)
            found = bool(getattr(dtype, "is_floating_point", False)) and getattr(dtype, "itemsize", 0) * 8 == bits
        if found:
            return bits
    raise ValueError(f"dtype must be float64 or float32, got {dtype!r}")


def _unit_values(words: tuple, bits: int, backend: WordBackend) -> Any:
    """Uniform values on [0, 1) from block words, ``rows + (blocks, per_block)``, exact."""
    xp = backend.xp
    if bits == 64:
        pairs = [((words[n] >> 5) << 26) + (words[n + 1] >> 6) for n in (0, 2)]  # 53 bits
        return xp.stack([xp.astype(p, xp.float64) for p in pairs], axis=-1) * 2.0 ** -53
    return xp.stack([xp.astype(w >> 8, xp.float32) for w in words], axis=-1) * 2.0 ** -24


def _draw_blocks(key: Sequence[Any], sub_env: Any, episode: Any, count: int, kind: tuple[str, int],
                 stream: int, first_block: Any, backend: WordBackend | None) -> tuple[tuple, int, WordBackend]:
    backend = backend_for(*key, sub_env, episode, first_block) if backend is None else backend
    count = integer(count, "count", minimum=1, maximum=1 << 40)
    blocks = -(-count // _VALUES_PER_BLOCK[kind])
    words = block_words(key, sub_env, episode, blocks, stream=stream, first_block=first_block, backend=backend)
    return words, count, backend


def _flatten(values: Any, count: int, xp: Any) -> Any:
    """``rows + (blocks, per_block)`` → ``rows + (count,)`` (values in draw order)."""
    return xp.reshape(values, values.shape[:-2] + (values.shape[-2] * values.shape[-1],))[..., :count]


def uniform(key: Sequence[Any], sub_env: Any, episode: Any, count: int, *, low: Any = 0.0, high: Any = 1.0,
            dtype: Any = "float64", stream: int = 0, first_block: Any = 0,
            backend: WordBackend | None = None) -> Any:
    """`count` uniform values on [low, high) per row, shape ``rows + (count,)``.

    float64 values carry 53 random bits, float32 values 24 (see the module docstring); `low`
    and `high` are floats or arrays broadcast against the result (``high > low`` checked for
    floats).
    """
    if not hasattr(low, "shape") and not hasattr(high, "shape"):
        low = float(_finite(low, "low"))
        high = float(_finite(high, "high"))
        if not high > low:
            raise ValueError(f"high must be > low, got low={low!r}, high={high!r}")
    backend = backend_for(*key, sub_env, episode, first_block, low, high) if backend is None else backend
    bits = _float_bits(dtype)
    words, count, backend = _draw_blocks(key, sub_env, episode, count, ("uniform", bits), stream,
                                         first_block, backend)
    xp = backend.xp
    unit = _flatten(_unit_values(words, bits, backend), count, xp)
    if isinstance(low, float) and low == 0.0 and high == 1.0:
        return unit
    float_dtype = xp.float64 if bits == 64 else xp.float32
    low_array = xp.asarray(low, dtype=float_dtype, device=backend.device)
    high_array = xp.asarray(high, dtype=float_dtype, device=backend.device)
    scaled = low_array + (high_array - low_array) * unit
    return xp.where(scaled < high_array, scaled, xp.nextafter(high_array, low_array))


def _finite(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    return float(value)


def normal(key: Sequence[Any], sub_env: Any, episode: Any, count: int, *, dtype: Any = "float64",
           stream: int = 0, first_block: Any = 0, backend: WordBackend | None = None) -> Any:
    """`count` standard normal values per row, shape ``rows + (count,)``, by Box–Muller from
    two 53-bit uniforms per pair (computed in float64, cast to float32 when asked)."""
    backend = backend_for(*key, sub_env, episode, first_block) if backend is None else backend
    bits = _float_bits(dtype)
    words, count, backend = _draw_blocks(key, sub_env, episode, count, ("normal", bits), stream,
                                         first_block, backend)
    xp = backend.xp
    values = _box_muller(_unit_values(words, 64, backend), count, xp)
    return values if bits == 64 else xp.astype(values, xp.float32)


def _box_muller(unit: Any, count: int, xp: Any) -> Any:
    """``rows + (count,)`` standard normals from float64 unit pairs ``rows + (blocks, 2)``."""
    radius = xp.sqrt(-2.0 * xp.log(1.0 - unit[..., 0]))  # 1 − u ∈ (0, 1]: finite radius ≤ 8.57
    angle = (2.0 * math.pi) * unit[..., 1]
    pairs = xp.stack([radius * xp.cos(angle), radius * xp.sin(angle)], axis=-1)
    return _flatten(pairs, count, xp)


def uniform_and_normal(key: Sequence[Any], sub_env: Any, episode: Any, uniforms: int, normals: int, *,
                       stream: int = 0, first_block: Any = 0, backend: WordBackend | None = None
                       ) -> tuple[Any, Any]:
    """`uniforms` float64 uniforms on [0, 1) and `normals` standard normals per row from one
    Philox call (half the operations of two calls): the values of ``uniform(..., uniforms,
    first_block=f)`` and of ``normal(..., normals, first_block=f + ⌈uniforms/2⌉)``, bitwise."""
    backend = backend_for(*key, sub_env, episode, first_block) if backend is None else backend
    uniforms = integer(uniforms, "uniforms", minimum=1, maximum=1 << 40)
    normals = integer(normals, "normals", minimum=1, maximum=1 << 40)
    uniform_blocks = -(-uniforms // 2)
    count = 2 * (uniform_blocks + -(-normals // 2))
    words, _, backend = _draw_blocks(key, sub_env, episode, count, ("uniform", 64), stream, first_block, backend)
    unit = _unit_values(words, 64, backend)
    xp = backend.xp
    normal_values = _box_muller(unit[..., uniform_blocks:, :], normals, xp)
    return _flatten(unit[..., :uniform_blocks, :], uniforms, xp), normal_values


def key_from_seed(seed: int) -> tuple[int, int]:
    """The key of `seed` (an int in [0, 2¹²⁸)): words 0 and 1 of Philox4x32-10 of the seed's
    four 32-bit words (low first) under :data:`SEED_KEY`, so keys of neighbouring seeds are
    unrelated and :func:`keys_from_seeds` computes them in one array operation."""
    seed = integer(seed, "seed", minimum=0, maximum=SEED_LIMIT - 1)
    counter = [(seed >> (32 * n)) & WORD_MASK for n in range(4)]
    words = philox4x32(counter, SEED_KEY, backend=NUMPY_WORDS)
    return int(words[0]), int(words[1])


def keys_from_seeds(seed: int, rows: int, *, backend: WordBackend | None = None) -> tuple[Any, Any]:
    """The keys of seeds ``seed, seed + 1, …, seed + rows − 1`` (``seed + rows ≤ 2¹²⁸``) as two
    ``(rows,)`` word arrays: row i equals ``key_from_seed(seed + i)``, the key of a single env
    seeded ``seed + i`` (the ``SyncVectorEnv`` seeding). No host loop: one Philox call, on the
    backend's device."""
    backend = NUMPY_WORDS if backend is None else backend
    rows = integer(rows, "rows", minimum=1, maximum=WORD_LIMIT)
    seed = integer(seed, "seed", minimum=0, maximum=SEED_LIMIT - rows)
    xp = backend.xp
    carry = xp.arange(rows, dtype=backend.word_dtype, device=backend.device)
    counter = []
    for n in range(4):  # seed + i in four words, the carry propagated (i < 2³², so each carry ≤ 1)
        word = carry + ((seed >> (32 * n)) & WORD_MASK)
        counter.append(word & WORD_MASK)
        carry = word >> 32
    words = _rounds(tuple(counter), tuple(xp.asarray(k, dtype=backend.word_dtype, device=backend.device)
                                          for k in SEED_KEY), PHILOX_ROUNDS, backend)
    return words[0], words[1]


def key_from_generator(np_random: np.random.Generator) -> tuple[int, int]:
    """The key of a numpy Generator: the env's ``np_random`` after ``reset(seed=...)``.

    Gymnasium seeds it with ``SeedSequence(seed)`` (``seed=None``: 128 bits of fresh entropy),
    so the key is :func:`key_from_seed` of that entropy: a function of the seed alone, whatever
    was drawn from the generator before. A generator with another seed sequence (a list of
    entropy words, a spawn key) gives 2 words drawn from it.
    """
    if not isinstance(np_random, np.random.Generator):
        raise ValueError(f"np_random must be a numpy.random.Generator, got {type(np_random).__name__}")
    seed_sequence = getattr(np_random.bit_generator, "seed_seq", None)
    if isinstance(seed_sequence, np.random.SeedSequence) and isinstance(seed_sequence.entropy, int) \
            and not seed_sequence.spawn_key and 0 <= seed_sequence.entropy < SEED_LIMIT:
        return key_from_seed(seed_sequence.entropy)
    words = np_random.integers(0, WORD_LIMIT, size=2, dtype=np.uint64)
    return int(words[0]), int(words[1])
