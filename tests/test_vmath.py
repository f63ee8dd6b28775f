"""biotrack.vmath against numpy: accuracy in ulp over the whole domain, the edges, and vectorisation.

Every function is run through a compiled loop over arrays (``_elementwise``), so the code tested is the
code the compiled loop runs. Errors are counted as the number of doubles between a result and numpy's.
"""

import math
import platform
import re
from fractions import Fraction

import numba
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from llvmlite import binding as llvm

from biotrack import vmath

N = 400_000
MAX = np.finfo(np.float64).max
TINY = np.finfo(np.float64).smallest_subnormal
MIN_NORMAL = np.finfo(np.float64).smallest_normal
REDUCTION_LIMIT = 2.0**20 * math.pi / 2  # sin/cos: the three-part reduction is exact below it


def _elementwise(f, nargs):
    if nargs == 1:

        @numba.njit(error_model="numpy")
        def apply(a):
            out = np.empty_like(a)
            for i in range(a.size):
                out[i] = f(a[i])
            return out

    else:

        @numba.njit(error_model="numpy")
        def apply(a, b):
            out = np.empty_like(a)
            for i in range(a.size):
                out[i] = f(a[i], b[i])
            return out

    return apply


def _pairwise(f):
    """A compiled loop applying f, which returns a pair (sin, cos), over an array: the two arrays."""

    @numba.njit(error_model="numpy")
    def apply(a):
        s = np.empty_like(a)
        c = np.empty_like(a)
        for i in range(a.size):
            s[i], c[i] = f(a[i])
        return s, c

    return apply


_sincos, _sincos_turns, _sincos_small = _pairwise(vmath.sincos), _pairwise(vmath.sincos_turns), _pairwise(vmath.sincos_small)


FUNCTIONS = {
    "sin": (_elementwise(vmath.sin, 1), np.sin),
    "cos": (_elementwise(vmath.cos, 1), np.cos),
    "atan": (_elementwise(vmath.atan, 1), np.arctan),
    "log": (_elementwise(vmath.log, 1), np.log),
    "exp": (_elementwise(vmath.exp, 1), np.exp),
    "sincos_sin": (lambda a: _sincos(a)[0], np.sin),
    "sincos_cos": (lambda a: _sincos(a)[1], np.cos),
}
ATAN2 = _elementwise(vmath.atan2, 2)


def _ordered(v):
    """Doubles as integers in the order of their values (-0.0 and +0.0 both 0)."""
    i = np.asarray(v, dtype=np.float64).view(np.int64)
    return np.where(i < 0, -(i & 0x7FFFFFFFFFFFFFFF), i)


def ulp_error(got, want):
    """Doubles between got and want; 0 for two NaNs, huge for a NaN against a number."""
    got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
    d = np.abs(_ordered(got) - _ordered(want))
    d = np.where(np.isnan(got) & np.isnan(want), 0, d)
    return np.where(np.isnan(got) != np.isnan(want), np.iinfo(np.int64).max, d)


def assert_close(name, x, got, want, bound):
    err = ulp_error(got, want)
    worst = int(np.argmax(err))
    assert err[worst] <= bound, f"{name}({x.flat[worst]!r}) = {got.flat[worst]!r}, numpy {want.flat[worst]!r}: {err[worst]} ulp > {bound}"
    zero = want == 0  # the signs of zeros too
    assert np.array_equal(np.signbit(got[zero]), np.signbit(want[zero])), f"{name}: a zero of the wrong sign"


def run(name, x):
    f, ref = FUNCTIONS[name]
    with np.errstate(all="ignore"):
        return f(x), ref(x)


def _rng(label):
    return np.random.default_rng([ord(c) for c in label])  # a fixed stream per case


def uniform(lo, hi):
    return lambda rng: rng.uniform(lo, hi, N)


def log_uniform(lo, hi, signed=False):
    def draw(rng):
        x = np.exp(rng.uniform(np.log(lo), np.log(hi), N))
        return x * rng.choice([-1.0, 1.0], N) if signed else x

    return draw


def all_bits(positive=False):
    """Uniform in bits over the finite doubles."""

    def draw(rng):
        x = rng.integers(0, 2**64, N, dtype=np.uint64).view(np.float64)
        x = x[np.isfinite(x)]
        return np.abs(x) if positive else x

    return draw


TRIG_RANGES = {
    "[-10, 10]": uniform(-10, 10),
    "[-1e5, 1e5]": uniform(-1e5, 1e5),
    "|x| <= 2^20 pi/2": uniform(-REDUCTION_LIMIT, REDUCTION_LIMIT),
    "tiny |x|": log_uniform(TINY, 1e-3, signed=True),
}
# (function, range, draw, bound in ulp): the bounds are the measured maxima over these and larger samples
CASES = [(name, label, draw, 1) for name in ("sin", "cos", "sincos_sin", "sincos_cos") for label, draw in TRIG_RANGES.items()]
CASES += [
    ("atan", "[-10, 10]", uniform(-10, 10), 1),
    ("atan", "[-1e6, 1e6]", uniform(-1e6, 1e6), 1),
    ("atan", "[0.6, 2.5] (range switches)", uniform(0.6, 2.5), 1),
    ("atan", "all finite, uniform in bits", all_bits(), 1),
    ("log", "(0, 10]", uniform(TINY, 10), 1),
    ("log", "[0.999, 1.001]", uniform(0.999, 1.001), 1),
    ("log", "[1e-300, 1e300] log-uniform", log_uniform(1e-300, 1e300), 1),
    ("log", "subnormals", log_uniform(TINY, MIN_NORMAL), 1),
    ("log", "all positive finite, uniform in bits", all_bits(positive=True), 1),
    ("exp", "[-10, 10]", uniform(-10, 10), 1),
    ("exp", "[-1, 1] * 1e-6", uniform(-1e-6, 1e-6), 1),
    ("exp", "[-708.4, 709.78]", uniform(-708.4, 709.78), 1),
    ("exp", "[-746, -708] (subnormal results)", uniform(-746, -708), 1),
    ("exp", "all finite, uniform in bits", all_bits(), 1),
]


@pytest.mark.parametrize(("name", "label", "draw", "bound"), CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_accuracy_against_numpy(name, label, draw, bound):
    x = draw(_rng(name + label))
    got, want = run(name, x)
    assert_close(name, x, got, want, bound)


@pytest.mark.parametrize(
    ("label", "draw", "bound"),
    [
        ("[-10, 10]^2", lambda rng: (rng.uniform(-10, 10, N), rng.uniform(-10, 10, N)), 2),
        ("[-1e6, 1e6]^2", lambda rng: (rng.uniform(-1e6, 1e6, N), rng.uniform(-1e6, 1e6, N)), 2),
        ("near the axes", lambda rng: (rng.uniform(-1, 1, N) * 1e-12, rng.uniform(-10, 10, N)), 2),
        ("near the diagonals", lambda rng: (np.repeat([1.0, -1.0], N // 2) * (a := rng.uniform(1e-3, 1e3, N)), a * rng.choice([-1.0, 1.0], N)), 2),
        ("all finite, uniform in bits", lambda rng: (all_bits()(rng)[: N // 2], all_bits()(rng)[: N // 2]), 2),
    ],
)
def test_atan2_accuracy_against_numpy(label, draw, bound):
    y, x = draw(_rng("atan2" + label))
    n = min(y.size, x.size)
    y, x = y[:n], x[:n]
    assert_close("atan2", np.stack([y, x], axis=1), ATAN2(y, x), np.arctan2(y, x), bound)


SPECIAL = np.array([0.0, -0.0, TINY, -TINY, MIN_NORMAL, -MIN_NORMAL, 1.0, -1.0, MAX, -MAX, np.inf, -np.inf, np.nan])


@pytest.mark.parametrize("name", list(FUNCTIONS))
def test_edges(name):
    with np.errstate(over="ignore"):  # past +-MAX: +-inf
        x = np.concatenate([SPECIAL, np.nextafter(SPECIAL[:10], np.inf), np.nextafter(SPECIAL[:10], -np.inf)])
    got, want = run(name, x)
    if name in ("sin", "cos", "sincos_sin", "sincos_cos"):  # +-MAX are far beyond the reduction's range
        keep = ~(np.abs(x) > REDUCTION_LIMIT) | ~np.isfinite(x)
        x, got, want = x[keep], got[keep], want[keep]
    assert_close(name, x, got, want, 1)
    assert np.array_equal(np.isnan(got), np.isnan(want))


def test_trig_signs_and_specials():
    s, c = _sincos(np.array([-0.0, 0.0, np.inf, -np.inf, np.nan]))
    assert np.signbit(s[0]) and not np.signbit(s[1])
    assert list(c[:2]) == [1.0, 1.0]
    assert np.isnan(s[2:]).all() and np.isnan(c[2:]).all()


def test_sincos_is_sin_and_cos():
    rng = _rng("sincos")
    x = np.concatenate([rng.uniform(-1e6, 1e6, N), all_bits()(rng)])
    s, c = _sincos(x)
    np.testing.assert_array_equal(s, FUNCTIONS["sin"][0](x))
    np.testing.assert_array_equal(c, FUNCTIONS["cos"][0](x))


def _sincos_turns_reference(t):
    """sin and cos of 2 pi t in extended precision: quarter turns off exactly in doubles (4t - k), the rest
    as a long double (numpy's sin(2 pi t) rounds 2 pi t first, which is off by many ulp near the zeros)."""
    q = 4.0 * np.where(np.abs(t) <= 0.5, t, t - np.rint(t))  # whole turns off (exact)
    k = np.rint(q)
    f = (q - k).astype(np.longdouble) * np.longdouble("1.57079632679489661923132169163975144")
    ks, kc = np.sin(f).astype(float), np.cos(f).astype(float)
    m = np.mod(k, 4)
    quarters = [m == 0, m == 1, m == 2, m == 3]
    return np.select(quarters, [ks, kc, -ks, -kc]), np.select(quarters, [kc, -ks, -kc, ks])


@pytest.mark.skipif(np.finfo(np.longdouble).nmant < 63, reason="the reference needs x87 long doubles (64-bit mantissa)")
@pytest.mark.parametrize(
    ("label", "draw"),
    [
        ("(0, 1)", lambda rng: rng.random(N)),
        ("[-1e6, 1e6]", uniform(-1e6, 1e6)),
        ("near every eighth of a turn", lambda rng: np.repeat(np.arange(-8, 17) / 8, 4000) + rng.uniform(-1e-9, 1e-9, 25 * 4000)),
        ("tiny |t|", log_uniform(TINY, 1e-3, signed=True)),
        ("all finite, uniform in bits", all_bits()),
    ],
)
def test_sincos_turns_is_within_1_ulp_of_sin_and_cos_of_2_pi_t(label, draw):
    t = draw(_rng("turns" + label))
    s, c = _sincos_turns(t)
    want_s, want_c = _sincos_turns_reference(t)
    assert_close("sincos_turns sin", t, s, want_s, 1)
    assert_close("sincos_turns cos", t, c, want_c, 1)


def test_sincos_turns_specials():
    s, c = _sincos_turns(np.array([0.0, -0.0, 0.25, 0.5, 1.0, 2.0**60, np.inf, -np.inf, np.nan]))
    assert list(s[:6]) == [0.0, -0.0, 1.0, 0.0, 0.0, 0.0] and np.signbit(s[1])
    assert list(c[:6]) == [1.0, 1.0, 0.0, -1.0, 1.0, 1.0]
    assert np.isnan(s[6:]).all() and np.isnan(c[6:]).all()


def test_sincos_small_is_sincos_bit_for_bit_below_its_bound():
    rng = _rng("small")
    x = np.concatenate([rng.uniform(-vmath.SMALL_ANGLE, vmath.SMALL_ANGLE, N), log_uniform(TINY, vmath.SMALL_ANGLE, signed=True)(rng),
                        [0.0, -0.0, vmath.SMALL_ANGLE, -vmath.SMALL_ANGLE]])
    s, c = _sincos_small(x)
    s_full, c_full = _sincos(x)
    np.testing.assert_array_equal(s, s_full)
    np.testing.assert_array_equal(c, c_full)
    assert np.array_equal(np.signbit(s), np.signbit(s_full))


def test_trig_near_multiples_of_pi_over_2():
    """The reduction's hard cases: the doubles nearest k pi/2 (and their neighbours), up to k = 2^20."""
    rng = _rng("multiples")
    k = np.concatenate([np.arange(1, 5000), rng.integers(1, 2**20, 20000), np.arange(2**20 - 2000, 2**20 + 1)]).astype(np.float64)
    base = k * (np.pi / 2)
    x = np.concatenate([base, np.nextafter(base, np.inf), np.nextafter(base, -np.inf), -base])
    x = x[np.abs(x) <= REDUCTION_LIMIT]
    for name in ("sin", "cos"):
        got, want = run(name, x)
        assert_close(name, x, got, want, 1)


def test_trig_beyond_the_reduction_range():
    """Past 2^20 pi/2 the absolute error grows as |x| 2^-52 (the result is meaningless once that passes 1);
    every finite x still gives a finite value in [-1, 1]."""
    rng = _rng("far")
    x = log_uniform(REDUCTION_LIMIT, 2.0**52, signed=True)(rng)
    s, c = _sincos(x)
    for got, want in ((s, np.sin(x)), (c, np.cos(x))):
        ratio = np.abs(got - want) / np.abs(x)
        assert ratio.max() <= 2.0**-52, f"{ratio.max() / 2.0**-53} |x| 2^-53"
    x = np.concatenate([all_bits()(rng), log_uniform(2.0**52, MAX, signed=True)(rng), [MAX, -MAX]])
    s, c = _sincos(x)
    assert (np.abs(s) <= 1.0).all() and (np.abs(c) <= 1.0).all()


def test_atan_edges():
    got = FUNCTIONS["atan"][0](np.array([np.inf, -np.inf, -0.0, 0.0, MAX, -TINY]))
    np.testing.assert_array_equal(got, np.arctan([np.inf, -np.inf, -0.0, 0.0, MAX, -TINY]))
    assert np.signbit(got[2]) and not np.signbit(got[3])


def test_atan2_at_every_edge():
    """Every pair of signed zeros, subnormals, normals, the largest double, infinities and NaN, as numpy."""
    v = np.array([0.0, TINY, MIN_NORMAL, 1e-300, 0.5, 1.0, 3.0, 1e300, MAX, np.inf])
    v = np.concatenate([v, -v, [np.nan]])
    y, x = (a.ravel() for a in np.meshgrid(v, v))
    got, want = ATAN2(y, x), np.arctan2(y, x)
    assert_close("atan2", np.stack([y, x], axis=1), got, want, 1)
    exact = (y == 0) | (x == 0) | np.isinf(y) | np.isinf(x) | np.isnan(y) | np.isnan(x)
    np.testing.assert_array_equal(got[exact], want[exact])  # the special values exactly, zeros' signs included
    assert np.array_equal(np.signbit(got[exact & (want == 0)]), np.signbit(want[exact & (want == 0)]))


def test_log_edges():
    got = FUNCTIONS["log"][0](np.array([0.0, -0.0, -TINY, -1.0, -np.inf, np.inf, np.nan, 1.0]))
    assert list(got[:2]) == [-np.inf, -np.inf]
    assert np.isnan(got[2:5]).all() and got[5] == np.inf and np.isnan(got[6])
    assert got[7] == 0.0 and not np.signbit(got[7])


def test_exp_thresholds():
    """Overflow above 709.78, the normal/subnormal boundary near -708.4 and underflow near -745.13,
    each approached one double at a time from both sides."""
    x = []
    for t in (709.782712893384, -708.3964185322641, -745.1332191019411, -745.1332191019412, -744.44007192138, 0.0):
        step = np.nextafter(t, np.inf) - t
        x.append(t + step * np.arange(-200, 201))
    x = np.concatenate(x + [[np.inf, -np.inf, np.nan, 710.0, -746.0, 1e300, -1e300, MAX, -MAX]])
    got, want = run("exp", x)
    assert_close("exp", x, got, want, 1)
    assert np.array_equal(np.isinf(got), np.isinf(want)) and np.array_equal(got == 0, want == 0)
    assert np.isnan(got[-7])


@pytest.mark.parametrize("name", ["sin", "cos", "atan", "log", "exp"])
@given(x=st.floats(allow_nan=True, allow_infinity=True))
def test_any_double(name, x):
    x = np.array([x])
    got, want = run(name, x)
    if name in ("sin", "cos") and abs(x[0]) > REDUCTION_LIMIT and np.isfinite(x[0]):
        assert abs(got[0]) <= 1.0
    else:
        assert_close(name, x, got, want, 1)


@given(y=st.floats(allow_nan=True, allow_infinity=True), x=st.floats(allow_nan=True, allow_infinity=True))
def test_atan2_any_pair(y, x):
    y, x = np.array([y]), np.array([x])
    assert_close("atan2", np.stack([y, x], axis=1), ATAN2(y, x), np.arctan2(y, x), 2)


# ---- fma -----------------------------------------------------------------------------------------------


@numba.njit(error_model="numpy")
def _fmas(a, b, c):
    out = np.empty_like(a)
    for i in range(a.size):
        out[i] = vmath.fma(a[i], b[i], c[i])
    return out


def _exact_fma(a, b, c):
    """a b + c rounded once, from exact rational arithmetic (the standard library's), finite operands."""
    exact = Fraction(a) * Fraction(b) + Fraction(c)
    try:
        return math.copysign(0.0, a * b + c) if exact == 0 else float(exact)
    except OverflowError:
        return math.inf if exact > 0 else -math.inf


def _same(got, want):
    return (math.isnan(got) and math.isnan(want)) or (got == want and math.copysign(1, got) == math.copysign(1, want))


FMA_CASES = [
    (0.1, 10.0, -1.0),  # 2^-54 exactly, where a b + c in two roundings gives 0
    (1.0 + 2**-52, 1.0 - 2**-52, -1.0),  # -2^-104
    (1e308, 10.0, -1e308),  # the product overflows, the result too
    (1e308, 10.0, -math.inf), (math.inf, 0.0, 1.0), (math.inf, 2.0, -math.inf), (math.nan, 1.0, 1.0), (1.0, 1.0, math.nan),
    (2.0**-540, 2.0**-540, 0.0),  # underflows to +0
    (-(2.0**-540), 2.0**-540, -0.0),  # to -0
    (3.0, -0.0, 0.0), (-0.0, 0.0, -0.0), (2.0, 3.0, -6.0),  # zeros: IEEE 754's signs
    (TINY, 0.5, TINY),  # a subnormal result, rounded to even
]


@pytest.mark.parametrize("a, b, c", FMA_CASES)
def test_fma_rounds_once_at_the_edges(a, b, c):
    want = a * b + c if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)) else _exact_fma(a, b, c)
    want = c if (math.isfinite(a) and math.isfinite(b) and not math.isfinite(c)) else want
    got = _fmas(np.array([a]), np.array([b]), np.array([c]))[0]
    assert _same(got, want), (got, want)
    assert _same(vmath._fma_python(a, b, c), want)  # the plain-Python twin (NUMBA_DISABLE_JIT) too


@given(a=st.floats(allow_nan=False, allow_infinity=False), b=st.floats(allow_nan=False, allow_infinity=False),
       c=st.floats(allow_nan=False, allow_infinity=False), cancel=st.booleans())
def test_fma_is_the_exact_result_rounded_once(a, b, c, cancel):
    if cancel and math.isfinite(a * b):
        c = -(a * b)  # the rounding error of a b, exactly
    got = _fmas(np.array([a]), np.array([b]), np.array([c]))[0]
    assert _same(got, _exact_fma(a, b, c))
    assert _same(vmath._fma_python(a, b, c), got)


# ---- vectorisation --------------------------------------------------------------------------------------

PACKED = re.compile(r"\bv(?:fn?m(?:add|sub)\w*|mul|add|sub)pd\s+[^\n]*%[yz]mm")
LIBM = re.compile(r"\$(?:sin|cos|sincos|atan|atan2|log|exp|fma)\b")  # a libm function's address, loaded to call it


def _lanes_asm(f, nargs):
    """The assembly of a loop over lanes applying f (16 lanes as it runs; a run-time count, as the compiled loop's)."""
    if nargs == 1:

        @numba.njit(error_model="numpy")
        def lanes(a, out):
            for j in range(a.size):
                out[j] = f(a[j])

        lanes(np.linspace(0.1, 3.0, 16), np.empty(16))
    elif nargs == 2:

        @numba.njit(error_model="numpy")
        def lanes(a, b, out):
            for j in range(a.size):
                out[j] = f(a[j], b[j])

        lanes(np.linspace(0.1, 3.0, 16), np.linspace(-3.0, 3.0, 16), np.empty(16))
    else:

        @numba.njit(error_model="numpy")
        def lanes(a, out, out2):
            for j in range(a.size):
                out[j], out2[j] = f(a[j])

        lanes(np.linspace(0.1, 3.0, 16), np.empty(16), np.empty(16))
    return lanes.inspect_asm(lanes.signatures[0])


needs_avx = pytest.mark.skipif(
    platform.machine().lower() not in ("x86_64", "amd64") or "+avx2" not in llvm.get_host_cpu_features().flatten(),
    reason="the packed-instruction check reads x86-64 AVX2 assembly",
)


@needs_avx
def test_the_detector_sees_a_libm_call():
    asm = _lanes_asm(numba.njit(lambda x: math.sin(x)), 1)
    assert LIBM.search(asm) and not PACKED.search(asm)


@needs_avx
@pytest.mark.parametrize(
    ("name", "nargs"),
    [("sin", 1), ("cos", 1), ("sincos", 3), ("sincos_turns", 3), ("sincos_small", 3), ("atan", 1), ("atan2", 2), ("log", 1), ("exp", 1)],
)
def test_vectorises(name, nargs):
    asm = _lanes_asm(getattr(vmath, name), nargs)
    assert PACKED.search(asm), f"{name}: no packed double arithmetic on ymm/zmm registers"
    assert not LIBM.search(asm), f"{name}: calls libm ({LIBM.search(asm).group()})"
