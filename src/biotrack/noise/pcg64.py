"""numpy's per-run random streams, drawn inside compiled loops.

Run ``i`` of a simulation seeded ``seed`` draws from ``Generator(PCG64(SeedSequence(seed,
spawn_key=(i,))))``. This module computes the same streams in numba so that a compiled loop can draw
its noise step by step: ``SeedSequence``'s entropy mixing and ``PCG64``'s seeding (``run_state``), the
PCG64 XSL-RR generator (``next_uint64``) and numpy's ziggurat ``standard_normal``. Each number equals
numpy's to the bit (the tests check it against numpy itself), so a run gives the same numbers alone or
in any batch, compiled or not.

A generator is a tuple of four ``uint64`` words ``(state_hi, state_lo, inc_hi, inc_lo)`` (PCG64's
128-bit state and increment); each draw returns its number and the advanced generator, so compiled
loops keep it in registers.
"""

import math

import numpy as np
from numba import types

from .._jit import jit, kernel
from ._ziggurat import FI, KI, WI, ZIGGURAT_NOR_INV_R, ZIGGURAT_NOR_R

_U = np.uint64
_M32 = _U(0xFFFFFFFF)
_S32 = _U(32)
_S11 = _U(11)
_S58 = _U(58)
_S63 = _U(63)
_S64 = _U(64)
_ONE = _U(1)
_ZERO = _U(0)
# PCG's default 128-bit multiplier
_MULT_HI = _U(0x2360ED051FC65DA4)
_MULT_LO = _U(0x4385DF649FCCF645)
# SeedSequence's hash constants (numpy/random/bit_generator.pyx)
_INIT_A = _U(0x43B0D7E5)
_MULT_A = _U(0x931E8875)
_INIT_B = _U(0x8B51F9DD)
_MULT_B = _U(0x58F38DED)
_MIX_MULT_L = _U(0xCA01F9DD)
_MIX_MULT_R = _U(0x4973F715)
_XSHIFT = _U(16)
_POOL_SIZE = 4
_TO_DOUBLE = 1.0 / 9007199254740992.0


def seed_words(seed):
    """The seed as SeedSequence's entropy: 32-bit words, least significant first, padded to the pool size."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    seed = int(seed)
    words = []
    while True:
        words.append(seed & 0xFFFFFFFF)
        seed >>= 32
        if not seed:
            break
    words += [0] * (_POOL_SIZE - len(words))  # numpy pads so that spawn keys cannot collide
    return np.array(words, dtype=np.uint64)


# ---- SeedSequence -> PCG64 state --------------------------------------------------------------


@jit
def _hashmix(value, hash_const):
    """SeedSequence's hashmix on 32-bit words; returns (value, new hash constant)."""
    value = (value ^ hash_const) & _M32
    hash_const = (hash_const * _MULT_A) & _M32
    value = (value * hash_const) & _M32
    return value ^ (value >> _XSHIFT), hash_const


@jit
def _mix(x, y):
    result = (_MIX_MULT_L * x - _MIX_MULT_R * y) & _M32
    return result ^ (result >> _XSHIFT)


@jit
def _mul128(ah, al, bh, bl):
    """(a * b) mod 2**128 on (hi, lo) pairs of 64-bit words."""
    a0, a1 = al & _M32, al >> _S32
    b0, b1 = bl & _M32, bl >> _S32
    t = a0 * b0
    u = a1 * b0 + (t >> _S32)
    v = a0 * b1 + (u & _M32)
    mulhi = a1 * b1 + (u >> _S32) + (v >> _S32)
    return mulhi + al * bh + ah * bl, al * bl


@jit
def _add128(ah, al, bh, bl):
    lo = al + bl
    carry = _ONE if lo < al else _ZERO
    return ah + bh + carry, lo


@jit
def _step(g):
    """PCG's LCG step: state = state * multiplier + inc (mod 2**128)."""
    hi, lo = _mul128(g[0], g[1], _MULT_HI, _MULT_LO)
    hi, lo = _add128(hi, lo, g[2], g[3])
    return hi, lo, g[2], g[3]


_WORDS = types.uint64[::1]
_RUN_STREAM = (_WORDS, types.int64, types.int64)
"""(words, run, stream): one signature for every stream, so that a stream given as a constant does not
compile a kernel of its own (numba specialises a kernel on a constant argument's value)."""


@kernel(_WORDS(*_RUN_STREAM))
def seed_state(words, run, stream):
    """``SeedSequence(seed, spawn_key=(run,)).generate_state(4, uint64)`` for the seed's ``words`` (stream
    0), or with a ``stream`` > 0 that of spawn_key=(run, stream)."""
    n_seed = words.size
    run = _U(run)
    n_run = 2 if run >> _S32 else 1
    n_key = n_run + (1 if stream > 0 else 0)
    # mix_entropy: hash the entropy (seed words, then the spawn key's) into a pool of four words
    entropy = np.empty(n_seed + n_key, dtype=np.uint64)
    for i in range(n_seed):  # not a slice assignment: its shape check compiles an error message's formatting
        entropy[i] = words[i]
    entropy[n_seed] = run & _M32
    if n_run == 2:
        entropy[n_seed + 1] = run >> _S32
    if stream > 0:
        entropy[n_seed + n_run] = _U(stream)
    pool = np.empty(_POOL_SIZE, dtype=np.uint64)
    h = _INIT_A
    for i in range(_POOL_SIZE):
        pool[i], h = _hashmix(entropy[i] if i < entropy.size else _ZERO, h)
    for i_src in range(_POOL_SIZE):
        for i_dst in range(_POOL_SIZE):
            if i_src != i_dst:
                value, h = _hashmix(pool[i_src], h)
                pool[i_dst] = _mix(pool[i_dst], value)
    for i_src in range(_POOL_SIZE, entropy.size):
        for i_dst in range(_POOL_SIZE):
            value, h = _hashmix(entropy[i_src], h)
            pool[i_dst] = _mix(pool[i_dst], value)
    # generate_state(4, uint64): eight 32-bit words, paired little-endian into four 64-bit words
    h = _INIT_B
    out = np.zeros(4, dtype=np.uint64)
    for j in range(8):
        data = pool[j % _POOL_SIZE] ^ h
        h = (h * _MULT_B) & _M32
        data = (data * h) & _M32
        out[j // 2] |= (data ^ (data >> _XSHIFT)) << (_S32 if j % 2 else _ZERO)
    return out


@kernel(types.UniTuple(types.uint64, 4)(*_RUN_STREAM))
def run_state(words, run, stream):
    """The generator PCG64(SeedSequence(seed, spawn_key=(run,))) for the seed's ``words`` (stream 0), or
    with a ``stream`` > 0 that of spawn_key=(run, stream) (``noise.run_generator``: a run's other draws)."""
    out = seed_state(words, run, stream)
    # PCG64 seeding (pcg_setseq_128_srandom_r): seed = out[0:2], sequence = out[2:4], high word first
    inc_hi = (out[2] << _ONE) | (out[3] >> _S63)
    inc_lo = (out[3] << _ONE) | _ONE
    g = _step((_ZERO, _ZERO, inc_hi, inc_lo))
    hi, lo = _add128(g[0], g[1], out[0], out[1])
    return _step((hi, lo, inc_hi, inc_lo))


@jit
def _run_states(words, run_ids):
    states = np.empty((run_ids.size, 4), dtype=np.uint64)
    for i in range(run_ids.size):
        states[i, 0], states[i, 1], states[i, 2], states[i, 3] = run_state(words, run_ids[i], 0)
    return states


def run_states(seed, run_ids):
    """Generator words (len(run_ids), 4) of the given runs of a simulation seeded ``seed``."""
    return _run_states(seed_words(seed), np.ascontiguousarray(run_ids, dtype=np.int64))


# ---- drawing ----------------------------------------------------------------------------------


@jit
def next_uint64(g):
    """PCG64's next output and the advanced generator: step, then XSL-RR of the new state."""
    g = _step(g)
    x = g[0] ^ g[1]
    rot = g[0] >> _S58
    return (x >> rot) | (x << ((_S64 - rot) & _S63)), g


@jit
def next_double(g):
    """A uniform double in [0, 1) from the top 53 bits, and the advanced generator."""
    r, g = next_uint64(g)
    return np.float64(r >> _S11) * _TO_DOUBLE, g


@jit
def standard_normal(g):
    """numpy's ziggurat standard normal (random_standard_normal in numpy's distributions.c).

    The common case (a point inside the ziggurat's rectangles, 98.5% of draws) is kept small so that
    compiled loops inline it; the wedges and the tail are ``_normal_edge``'s.
    """
    r, g = next_uint64(g)
    idx, rabs, x = _rectangle_point(r)
    if rabs < KI[idx]:
        return x, g
    return _normal_edge(g, idx, rabs, x)


@jit
def _rectangle_point(r):
    """The ziggurat's layer idx (8 bits), the 52 random bits rabs and the signed point x of a draw r."""
    idx = r & _U(0xFF)
    r >>= _U(8)
    rabs = (r >> _ONE) & _U(0x000FFFFFFFFFFFFF)
    x = np.float64(rabs) * WI[idx]
    return idx, rabs, (-x if r & _ONE else x)


@jit
def _normal_edge(g, idx, rabs, x):
    """The rest of ``standard_normal`` for a draw outside the rectangles: the tail beyond r (idx 0) or a
    wedge, each accepted or rejected; a rejection starts a new draw."""
    while True:
        if idx == 0:  # the tail beyond r
            while True:
                u1, g = next_double(g)
                u2, g = next_double(g)
                xx = -ZIGGURAT_NOR_INV_R * math.log1p(-u1)
                yy = -math.log1p(-u2)
                if yy + yy > xx * xx:
                    return (-(ZIGGURAT_NOR_R + xx) if (rabs >> _U(8)) & _ONE else ZIGGURAT_NOR_R + xx), g
        u, g = next_double(g)
        if (FI[idx - 1] - FI[idx]) * u + FI[idx] < math.exp(-0.5 * x * x):
            return x, g
        r, g = next_uint64(g)  # rejected: draw again
        idx, rabs, x = _rectangle_point(r)
        if rabs < KI[idx]:
            return x, g


@jit
def standard_gamma(g, shape):
    """numpy's standard gamma draw for a shape > 1 (Marsaglia and Tsang, random_standard_gamma in
    numpy's distributions.c, with the ziggurat normals above), and the advanced generator."""
    b = shape - 1.0 / 3.0
    c = 1.0 / math.sqrt(9.0 * b)
    accepted = False
    result = 0.0
    while not accepted:
        x, g = standard_normal(g)
        v = 1.0 + c * x
        if v <= 0.0:  # draw the normal again
            continue
        v = v * v * v
        u, g = next_double(g)
        accepted = u < 1.0 - 0.0331 * (x * x) * (x * x) or math.log(u) < 0.5 * x * x + b * (1.0 - v + math.log(v))
        result = b * v
    return result, g


@jit
def chisquare(g, dof):
    """numpy's chi-square draw with ``dof`` > 2 degrees of freedom: 2 standard_gamma(dof / 2)."""
    x, g = standard_gamma(g, dof / 2.0)
    return 2.0 * x, g


@jit
def _standard_normals(words, run_ids, count):
    out = np.empty((run_ids.size, count))
    for i in range(run_ids.size):
        g = run_state(words, run_ids[i], 0)
        for k in range(count):
            out[i, k], g = standard_normal(g)
    return out


def standard_normals(seed, run_ids, count):
    """``count`` standard normal draws for each run, shape (len(run_ids), count), as numpy draws them."""
    return _standard_normals(seed_words(seed), np.ascontiguousarray(run_ids, dtype=np.int64), int(count))
