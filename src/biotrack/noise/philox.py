"""The Gaussian noise of the closed loop: a counter-based stream, Philox4x32-10, keyed by run.

Run ``i`` of a simulation seeded ``seed`` has the key (k0, k1) = ``SeedSequence(seed, spawn_key=(i,))
.generate_state(2, uint32)``. Row k of its draws (``cycle``: the process noise lambda_k, then the
measurement noise mu_k, 6 standard normals) is two Philox4x32-10 blocks (Salmon, Moraes, Dror and
Shaw, "Parallel random numbers: as easy as 1, 2, 3", SC 2011; Random123's known answers are the tests)
of the counters (k_lo, k_hi, b, 0), b = 0, 1: the eight 32-bit words (w0, ..., w7). Normals 2j and
2j + 1 (j = 0, 1, 2) are Box-Muller's of a radius uniform u_j from the word pair (w_2j, w_2j+1),

    u = ((w_a 2^32 + w_b) >> 11 + 1/2) 2^-53  in (0, 1)  (its top 53 bits),

and an angle uniform t_j = (s_j + 1/2) 2^-32 of a 32-bit word s_j: w6, w7, and for the third the bits the
radii leave (the low 11 of w1 and of w3, the top 10 of the low 11 of w5, in that order from the top):

    sqrt(-2 ln u) cos(2 pi t),  sqrt(-2 ln u) sin(2 pi t)

(``vmath.sincos_turns``: the angle in turns, so 2 pi t is not rounded). A row takes 255 of its 256
bits; angles of 53 bits too would take a third block, half as many rounds again. A draw is a pure
function of (seed, run, k): no state is carried, runs and steps need no order, and a block of runs
draws its rows in SIMD lanes (the multiplications are 32 x 32 -> 64 bit).

The functions take and return ``uint64`` words (holding 32-bit values), as ``noise.pcg64`` does.
"""


import numpy as np

from .. import vmath
from .._jit import jit, jit_inline
from .pcg64 import seed_state, seed_words

_U = np.uint64
_M32 = _U(0xFFFFFFFF)
_S32 = _U(32)
_S11 = _U(11)
_M0, _M1 = _U(0xD2511F53), _U(0xCD9E8D57)  # the round's multipliers
_W0, _W1 = _U(0x9E3779B9), _U(0xBB67AE85)  # the key's Weyl increments
ROUNDS = 10
BLOCKS = 2
"""Philox blocks a row of 6 normals takes."""
_TO_DOUBLE = 1.0 / 9007199254740992.0
_TO_TURN = 1.0 / 4294967296.0
_M11 = _U(0x7FF)


@jit_inline
def philox4x32(c0, c1, c2, c3, k0, k1):
    """Philox4x32-10 of the counter (c0, c1, c2, c3) under the key (k0, k1): four 32-bit words."""
    k0, k1 = k0 & _M32, k1 & _M32  # known to be 32-bit words, each product is one 32 x 32 -> 64 bit multiply
    for _ in range(ROUNDS):
        p0 = _M0 * c0
        p1 = _M1 * c2
        c0, c1, c2, c3 = (p1 >> _S32) ^ c1 ^ k0, p1 & _M32, (p0 >> _S32) ^ c3 ^ k1, p0 & _M32
        k0 = (k0 + _W0) & _M32
        k1 = (k1 + _W1) & _M32
    return c0, c1, c2, c3


@jit_inline
def _uniform(hi, lo):
    """A radius uniform in (0, 1): the top 53 bits of the 64-bit word hi 2^32 + lo."""
    return (np.float64(((hi << _S32) | lo) >> _S11) + 0.5) * _TO_DOUBLE


@jit_inline
def _turn(s):
    """An angle uniform in (0, 1), in turns, from the 32-bit word s (exact)."""
    return (np.float64(s) + 0.5) * _TO_TURN


@jit_inline
def _box_muller(u, t):
    """Two standard normals from the radius uniform u and the angle uniform t."""
    r = vmath.sqrt(-2.0 * vmath.log(u))
    s, c = vmath.sincos_turns(t)  # of the angle 2 pi t, never rounded
    return r * c, r * s


@jit_inline
def normal_row(key, k):
    """Row k of a run's draws: six standard normals from the run's key (k0, k1) (``run_key``)."""
    k0, k1 = key
    lo, hi = _U(k) & _M32, _U(k) >> _S32
    w0, w1, w2, w3 = philox4x32(lo, hi, _U(0), _U(0), k0, k1)
    w4, w5, w6, w7 = philox4x32(lo, hi, _U(1), _U(0), k0, k1)
    spare = ((w1 & _M11) << _U(21)) | ((w3 & _M11) << _U(10)) | ((w5 & _M11) >> _U(1))  # the radii's unused bits
    n0, n1 = _box_muller(_uniform(w0, w1), _turn(w6))
    n2, n3 = _box_muller(_uniform(w2, w3), _turn(w7))
    n4, n5 = _box_muller(_uniform(w4, w5), _turn(spare))
    return n0, n1, n2, n3, n4, n5


@jit
def run_key(words, run):
    """Run ``run``'s key: ``SeedSequence(seed, spawn_key=(run,)).generate_state(2, uint32)`` for the seed's words."""
    first = seed_state(words, run, 0)[0]
    return first & _M32, first >> _S32


@jit
def _rows(words, run_ids, rows):
    out = np.empty((run_ids.size, rows, 6))
    for i in range(run_ids.size):
        key = run_key(words, run_ids[i])
        for k in range(rows):
            out[i, k, 0], out[i, k, 1], out[i, k, 2], out[i, k, 3], out[i, k, 4], out[i, k, 5] = normal_row(key, k)
    return out


def normal_rows(seed, run_ids, rows):
    """Rows 0 .. rows - 1 of the given runs' draws, shape (len(run_ids), rows, 6)."""
    return _rows(seed_words(seed), np.ascontiguousarray(run_ids, dtype=np.int64), int(rows))
