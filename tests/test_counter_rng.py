"""The counter-based generator (slungload_gym.counter_rng, issue 21 item 1).

* its words equal Random123's published known-answer vectors (philox4x32, 7 and 10 rounds) and
  an independent big-integer reference, on numpy (exact uint64 products and the int64 split
  products) and torch;
* numpy and torch (eager and compiled) give bitwise the same words and uniforms, normals to
  a few ulp;
* uniforms and normals pass Kolmogorov–Smirnov at n = 1e6 (p > 1e-3), neighbouring keys and
  counters are uncorrelated (|r| < 5e-3);
* a sub-env's draws depend only on (key, sub-env, episode), not on N or the other rows;
* bad inputs raise ValueErrors that name the parameter.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from slungload_gym import counter_rng as rng
from slungload_gym.counter_rng import NUMPY_WORDS, WordBackend

torch = pytest.importorskip("torch")

# Random123 tests/kat_vectors and tests/old_kat_vectors: name, rounds, counter (4 words),
# key (2 words), expected (4 words).
KAT_VECTORS = [
    (7, (0, 0, 0, 0), (0, 0), (0x5F6FB709, 0x0D893F64, 0x4F121F81, 0x4F730A48)),
    (7, (0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x5207DDC2, 0x45165E59, 0x4D8EE751, 0x8C52F662)),
    (7, (0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
     (0x4DFCCABA, 0x190A87F0, 0xC47362BA, 0xB6B5242A)),
    (10, (0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    (10, (0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    (10, (0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
     (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)),
    (7, (1, 0, 0, 0), (1, 0), (0x6B3257C3, 0x820C5486, 0x4DE08B66, 0x8771D665)),
    (7, (0, 1, 0, 0), (1, 0), (0x03DD87E3, 0xE457F6E9, 0x36C1EF7A, 0x2C08ABD7)),
    (7, (0, 0, 1, 0), (1, 0), (0x7B95D061, 0x973A01C3, 0x34A7320A, 0xB948BA2B)),
    (7, (0, 0, 0, 1), (1, 0), (0xEC3A83E6, 0x1B8A97B3, 0xD62F2558, 0x2BBEFC0B)),
    (7, (0, 0, 0x80000000, 0), (1, 0), (0x450F5C67, 0x5E4F567E, 0x3E5AE48E, 0xECA744C7)),
    (7, (0, 0, 0, 0xFFFFFFFF), (1, 0), (0x700B66CD, 0x833B8AF0, 0xE955C344, 0x17781353)),
]

BACKENDS = {
    "numpy": NUMPY_WORDS,
    "numpy-split": WordBackend(np, np.int64, wide_product=False),
    "torch": rng.torch_words("cpu"),
}
TORCH_CPU = BACKENDS["torch"]
if torch.cuda.is_available():
    BACKENDS["torch-cuda"] = rng.torch_words("cuda")
KEY = rng.key_from_seed(2026)
N_KS = 10 ** 6


# One thread (the project's rule; on a shared machine two threads ran these draws 7x slower).
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def as_numpy(x):
    return x.cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


def words_of(backend, counter, key, rounds=10):
    xp = backend.xp
    lanes = [xp.asarray(np.asarray(c, dtype=np.int64), device=backend.device) for c in counter]
    keys = [xp.asarray(np.asarray(k, dtype=np.int64), device=backend.device) for k in key]
    return np.stack([as_numpy(w).astype(np.uint64) for w in rng.philox4x32(lanes, keys, rounds=rounds, backend=backend)])


def reference_philox(counter, key, rounds=10):
    """Philox4x32 on Python integers (Salmon et al. 2011, eq. for the 4-word round), unmasked
    products and no array arithmetic: independent of the module's word tricks."""
    c, k = list(counter), list(key)
    for r in range(rounds):
        if r:
            k = [(k[0] + 0x9E3779B9) % 2 ** 32, (k[1] + 0xBB67AE85) % 2 ** 32]
        p0, p1 = 0xD2511F53 * c[0], 0xCD9E8D57 * c[2]
        c = [(p1 >> 32) ^ c[1] ^ k[0], p1 % 2 ** 32, (p0 >> 32) ^ c[3] ^ k[1], p0 % 2 ** 32]
    return c


@pytest.mark.parametrize("backend", BACKENDS.values(), ids=BACKENDS.keys())
@pytest.mark.parametrize("rounds,counter,key,expected", KAT_VECTORS)
def test_known_answer_vectors(backend, rounds, counter, key, expected):
    out = words_of(backend, [[c] for c in counter], [[k] for k in key], rounds)
    assert [int(w) for w in out[:, 0]] == list(expected)


@pytest.mark.parametrize("backend", BACKENDS.values(), ids=BACKENDS.keys())
def test_words_equal_big_integer_reference(backend):
    draws = np.random.default_rng(5).integers(0, 2 ** 32, size=(6, 300), dtype=np.uint64)
    draws[:, :4] = 0xFFFFFFFF  # the largest words: the products' carries
    out = words_of(backend, draws[:4], draws[4:])
    expected = np.array([reference_philox(draws[:4, n].tolist(), draws[4:, n].tolist())
                         for n in range(draws.shape[1])], dtype=np.uint64).T
    np.testing.assert_array_equal(out, expected)


def draws_on(backend, kind, **kwargs):
    rows = np.arange(3, dtype=np.int64)
    sub_env = backend.xp.asarray(rows, device=backend.device)
    episode = backend.xp.asarray(rows * 5 + 1, device=backend.device)
    return as_numpy(getattr(rng, kind)(KEY, sub_env, episode, 1001, backend=backend, **kwargs))


@pytest.mark.parametrize("kind,kwargs", [
    ("uniform", {}), ("uniform", dict(dtype="float32")), ("uniform", dict(low=-2.5, high=0.75)),
    ("uniform", dict(low=-1.0, high=3.0, dtype="float32", stream=rng.STREAM_KICKS, first_block=7))])
def test_uniform_bitwise_equal_across_backends(kind, kwargs):
    reference = draws_on(NUMPY_WORDS, kind, **kwargs)
    assert reference.shape == (3, 1001)
    for name, backend in BACKENDS.items():
        out = draws_on(backend, kind, **kwargs)
        assert out.dtype == reference.dtype, name
        np.testing.assert_array_equal(out, reference, err_msg=name)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_normal_equal_across_backends_to_ulps(dtype):
    reference = draws_on(NUMPY_WORDS, "normal", dtype=dtype)
    eps = np.finfo(reference.dtype).eps
    for name, backend in BACKENDS.items():
        out = draws_on(backend, "normal", dtype=dtype)
        assert out.dtype == reference.dtype, name
        np.testing.assert_allclose(out, reference, rtol=8 * eps, atol=8 * eps, err_msg=name)


def test_uniform_values_are_exact_fractions():
    u64 = rng.uniform(KEY, 0, 0, 4096)
    u32 = rng.uniform(KEY, 0, 0, 4096, dtype="float32")
    assert u64.dtype == np.float64 and u32.dtype == np.float32
    assert np.all(u64 * 2.0 ** 53 == np.floor(u64 * 2.0 ** 53)) and 0 <= u64.min() and u64.max() < 1
    assert np.all(u32 * 2.0 ** 24 == np.floor(u32 * 2.0 ** 24)) and 0 <= u32.min() and u32.max() < 1
    # 53 bits: the low bits are used (a 32-bit fraction would leave multiples of 2**-32)
    assert np.any((u64 * 2.0 ** 53) % 2 ** 21 != 0)


def test_bounds_hold_when_the_product_rounds_up():
    # [1, 1 + 2**-52) holds one float64: low + (high - low)·u rounds to high for every u > 1/2
    low, high = 1.0, 1.0 + 2.0 ** -52
    assert low + (high - low) * 0.75 == high
    for dtype, (lo, hi) in (("float64", (low, high)), ("float32", (1.0, 1.0 + 2.0 ** -23))):
        out = rng.uniform(KEY, 0, 0, 1000, low=lo, high=hi, dtype=dtype)
        assert np.all(out == lo), dtype


KS_CASES = {
    "uniform64": (dict(), stats.uniform.cdf),
    "uniform32": (dict(dtype="float32"), stats.uniform.cdf),
    "uniform[-3,5)": (dict(low=-3.0, high=5.0), stats.uniform(loc=-3.0, scale=8.0).cdf),
    "normal64": (dict(), stats.norm.cdf),
    "normal32": (dict(dtype="float32"), stats.norm.cdf),
}


@pytest.mark.parametrize("backend", [NUMPY_WORDS, BACKENDS["torch"]], ids=["numpy", "torch"])
@pytest.mark.parametrize("case", KS_CASES)
def test_kolmogorov_smirnov(backend, case):
    kwargs, cdf = KS_CASES[case]
    kind = "normal" if case.startswith("normal") else "uniform"
    values = as_numpy(getattr(rng, kind)(KEY, 3, 4, N_KS, backend=backend, **kwargs))
    assert values.shape == (N_KS,) and np.all(np.isfinite(values))
    assert stats.kstest(values.astype(np.float64), cdf).pvalue > 1e-3


def test_kolmogorov_smirnov_across_rows():
    """One value per row over 1e6 rows (sub-env i, episode i % 7): the row-wise stream is uniform too."""
    rows = np.arange(N_KS, dtype=np.int64)
    values = rng.uniform(KEY, rows, rows % 7, 1)[:, 0]
    assert stats.kstest(values, stats.uniform.cdf).pvalue > 1e-3


NEIGHBOURS = {
    "key word 0": dict(key=((KEY[0] + 1) % 2 ** 32, KEY[1])),
    "key word 1": dict(key=(KEY[0], (KEY[1] + 1) % 2 ** 32)),
    "sub-env": dict(sub_env=1),
    "episode": dict(episode=1),
    "stream": dict(stream=1),
    "block": dict(first_block=1),
}


@pytest.mark.parametrize("neighbour", NEIGHBOURS)
def test_neighbouring_keys_and_counters_uncorrelated(neighbour):
    base = dict(key=KEY, sub_env=0, episode=0, stream=0, first_block=0)
    other = dict(base, **NEIGHBOURS[neighbour])
    for kind in ("uniform", "normal"):
        draw = getattr(rng, kind)
        a, b = (draw(d["key"], d["sub_env"], d["episode"], N_KS, stream=d["stream"], first_block=d["first_block"])
                for d in (base, other))
        assert not np.array_equal(a, b)
        r = np.corrcoef(a, b)[0, 1]
        assert abs(r) < 5e-3, (kind, r)


def test_words_within_a_block_uncorrelated():
    words = rng.block_words(KEY, 0, 0, N_KS // 4)
    lanes = np.stack([w.astype(np.float64) for w in words])
    r = np.corrcoef(lanes)
    assert np.max(np.abs(r - np.eye(4))) < 5e-3


@pytest.mark.parametrize("backend", [NUMPY_WORDS, BACKENDS["torch"]], ids=["numpy", "torch"])
def test_sub_env_draws_independent_of_batch_size(backend):
    xp, device = backend.xp, backend.device
    rows = [0, 3, 6]
    single = {i: as_numpy(rng.uniform(KEY, i, 2 * i + 1, 9, backend=backend)) for i in rows}
    per_seed = {i: as_numpy(rng.normal(rng.key_from_seed(40 + i), 0, i, 9, backend=backend)) for i in rows}
    for n in (1, 7, 1000):
        sub_env = np.arange(n, dtype=np.int64)
        episode = 2 * sub_env + 1
        batch = as_numpy(rng.uniform(KEY, xp.asarray(sub_env, device=device), xp.asarray(episode, device=device),
                                     9, backend=backend))
        keyed = as_numpy(rng.normal(rng.keys_from_seeds(40, n, backend=backend), 0,
                                    xp.asarray(sub_env, device=device), 9, backend=backend))
        assert batch.shape == (n, 9)
        for i in (i for i in rows if i < n):
            np.testing.assert_array_equal(batch[i], single[i])
            np.testing.assert_array_equal(keyed[i], per_seed[i])


def test_inputs_of_any_integer_and_float_dtype_spelling():
    reference = rng.uniform(KEY, 3, 4, 5, dtype="float32")
    spellings = [dict(dtype=np.float32), dict(dtype=np.dtype("float32")), dict(dtype=torch.float32),
                 dict(dtype=np.dtype("float32"), backend=TORCH_CPU)]
    for kwargs in spellings:
        out = as_numpy(rng.uniform(KEY, 3, 4, 5, **kwargs))
        np.testing.assert_array_equal(out, reference, err_msg=str(kwargs))
    for sub_env in (np.int64(3), np.array(3, dtype=np.uint8), torch.tensor(3, dtype=torch.uint32),
                    torch.tensor([3], dtype=torch.int16)):
        np.testing.assert_array_equal(as_numpy(rng.uniform(KEY, sub_env, 4, 5, dtype="float32")).ravel(),
                                      reference, err_msg=repr(sub_env))
    numpy_key = tuple(np.array([k], dtype=np.uint64) for k in KEY)  # numpy words onto the torch backend
    np.testing.assert_array_equal(as_numpy(rng.uniform(numpy_key, np.array([3]), 4, 5, dtype="float32",
                                                       backend=TORCH_CPU))[0], reference)
    unchecked = rng.torch_words("cpu", check_values=False)
    np.testing.assert_array_equal(as_numpy(rng.uniform(KEY, torch.tensor([3]), 4, 5, dtype="float32",
                                                       backend=unchecked))[0], reference)


def test_longer_draws_extend_shorter_ones():
    long = rng.uniform(KEY, 2, 5, 11)
    np.testing.assert_array_equal(rng.uniform(KEY, 2, 5, 4), long[:4])
    np.testing.assert_array_equal(rng.uniform(KEY, 2, 5, 3, first_block=2), long[4:7])
    np.testing.assert_array_equal(rng.normal(KEY, 2, 5, 3), rng.normal(KEY, 2, 5, 8)[:3])
    # per-row block offsets: row r starts at block r
    rows = rng.uniform(KEY, 2, 5, 2, first_block=np.arange(4))
    np.testing.assert_array_equal(rows.ravel(), long[:8])


def test_keys_follow_gymnasium_seeding():
    from gymnasium.utils import seeding

    from slungload_gym import SlungLoadEnv

    generator, _ = seeding.np_random(123)
    generator.random(5)  # draws from np_random do not change the key
    assert rng.key_from_generator(generator) == rng.key_from_seed(123)
    env = SlungLoadEnv()
    env.reset(seed=77)
    assert rng.key_from_generator(env.np_random) == rng.key_from_seed(77)
    env.reset()  # an unseeded reset keeps the generator, so the key (the episode counter moves on)
    assert rng.key_from_generator(env.np_random) == rng.key_from_seed(77)
    fresh, _ = seeding.np_random(None)  # 128 bits of entropy: still a pure function of them
    assert rng.key_from_generator(fresh) == rng.key_from_seed(fresh.bit_generator.seed_seq.entropy)
    spawned = np.random.Generator(np.random.PCG64(np.random.SeedSequence(123).spawn(1)[0]))
    assert rng.key_from_generator(spawned) != rng.key_from_seed(123)


@pytest.mark.parametrize("seed", [0, 2026, 2 ** 32 - 3, 2 ** 64 - 2, 2 ** 96 - 1, 2 ** 128 - 5])
def test_keys_from_seeds_equal_single_seed_keys(seed):
    """Row i of a vector env seeded s gets the key of seed s + i (carries across word boundaries)."""
    expected = np.array([rng.key_from_seed(seed + i) for i in range(5)], dtype=np.uint64).T
    assert len({tuple(k) for k in expected.T}) == 5
    for name, backend in BACKENDS.items():
        keys = np.stack([as_numpy(k).astype(np.uint64) for k in rng.keys_from_seeds(seed, 5, backend=backend)])
        np.testing.assert_array_equal(keys, expected, err_msg=name)


BAD_INPUTS = [
    (dict(sub_env=-1), "sub_env"),
    (dict(sub_env=np.array([0, -3])), "sub_env"),
    (dict(sub_env=torch.tensor([0, -3])), "sub_env"),
    (dict(episode=2 ** 32), "episode"),
    (dict(episode=np.array([0.0, 1.0])), "episode"),
    (dict(episode=torch.tensor([1.0])), "episode"),
    (dict(episode=torch.tensor([2 ** 32])), "episode"),
    (dict(episode=np.array([True])), "episode"),
    (dict(episode=torch.tensor([True])), "episode"),
    (dict(episode=True), "episode"),
    (dict(key=(1, -1)), "key[1]"),
    (dict(key=(1,)), "key"),
    (dict(key=(np.array([1.5]), 0)), "key[0]"),
    (dict(count=0), "count"),
    (dict(count=2.0), "count"),
    (dict(stream=-1), "stream"),
    (dict(first_block=-1), "first_block"),
    (dict(first_block=2 ** 32 - 1), "first_block"),
    (dict(dtype="float16"), "dtype"),
    (dict(dtype=np.int64), "dtype"),
    (dict(dtype=torch.float16), "dtype"),
    (dict(dtype=torch.int32), "dtype"),
    (dict(low=1.0, high=1.0), "high"),
    (dict(low=float("nan")), "low"),
    (dict(high="1"), "high"),
]


@pytest.mark.parametrize("kwargs,name", BAD_INPUTS, ids=[f"{n}-{i}" for i, (_, n) in enumerate(BAD_INPUTS)])
def test_bad_inputs_name_the_parameter(kwargs, name):
    args = {**dict(key=KEY, sub_env=0, episode=0, count=4), **kwargs}
    with pytest.raises(ValueError, match=name.replace("[", r"\[").replace("]", r"\]")):
        rng.uniform(args.pop("key"), args.pop("sub_env"), args.pop("episode"), args.pop("count"), **args)


def test_bad_philox_inputs():
    with pytest.raises(ValueError, match="counter"):
        rng.philox4x32((0, 0, 0), (0, 0))
    with pytest.raises(ValueError, match=r"counter\[2\]"):
        rng.philox4x32((0, 0, 2 ** 32, 0), (0, 0))
    with pytest.raises(ValueError, match="rounds"):
        rng.philox4x32((0, 0, 0, 0), (0, 0), rounds=0)
    with pytest.raises(ValueError, match="np_random"):
        rng.key_from_generator(np.random.RandomState(0))
    with pytest.raises(ValueError, match="seed"):
        rng.keys_from_seeds(-1, 3)
    with pytest.raises(ValueError, match="seed"):
        rng.keys_from_seeds(2 ** 128 - 2, 3)
    with pytest.raises(ValueError, match="rows"):
        rng.keys_from_seeds(0, 0)
    with pytest.raises(ValueError, match="seed"):
        rng.key_from_seed(2 ** 128)


def draw_step(key0, key1, sub_env, episode, step):
    """A small function of the shape an engine step would use: draws for all rows, with
    per-row counters (each draw adds about 300 graph nodes, so the test keeps two)."""
    key = (key0, key1)
    initial = rng.normal(key, sub_env, episode, 6, stream=rng.STREAM_INITIAL_STATE, backend=TORCH_CPU)
    kicks = rng.uniform(key, sub_env, episode, 4, low=-1.0, high=3.0, dtype=torch.float32,
                        stream=rng.STREAM_KICKS, first_block=step, backend=TORCH_CPU)
    return initial, kicks



def test_compiles_without_graph_break_and_matches_eager_and_numpy():
    torch._dynamo.reset()
    n = 16
    args = (torch.full((n,), KEY[0]), torch.full((n,), KEY[1]), torch.arange(n), torch.arange(n) % 3,
            torch.arange(n) * 2)
    explanation = torch._dynamo.explain(draw_step)(*args)
    assert explanation.graph_break_count == 0 and explanation.graph_count == 1
    initial, kicks = torch.compile(draw_step, fullgraph=True)(*args)
    eager_initial, eager_kicks = draw_step(*args)
    assert initial.dtype == torch.float64 and kicks.dtype == torch.float32
    np.testing.assert_array_equal(kicks.numpy(), eager_kicks.numpy())
    np.testing.assert_allclose(initial.numpy(), eager_initial.numpy(), rtol=1e-15, atol=1e-15)
    key0, key1, sub_env, episode, step = (a.numpy() for a in args)
    np.testing.assert_array_equal(kicks.numpy(), rng.uniform((key0, key1), sub_env, episode, 4, low=-1.0, high=3.0,
                                                             dtype="float32", stream=rng.STREAM_KICKS,
                                                             first_block=step))


def test_import_does_not_import_torch():
    code = "import sys, slungload_gym, slungload_gym.counter_rng as r; r.uniform((1, 2), 0, 0, 3); " \
           "assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
