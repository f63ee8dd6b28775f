"""Scalar float64 maths that LLVM can vectorise: fma, sqrt, sin, cos, sincos (and its forms for turns and
small angles), atan, atan2, log and exp.

The compiled loop runs many lanes (robots) through the same formulas. A call to libm's ``sin`` per lane
stops LLVM's loop vectoriser, and numba has no vector maths library to call instead; these functions are
written only in arithmetic, comparisons turned into selects and LLVM intrinsics (``fma``, ``sqrt``,
``fabs``, ``rint``, ``floor``, ``copysign``; numba's own ``math.sqrt`` and ``np.sqrt`` call libm's), so once
inlined into a loop over lanes the whole loop body vectorises into packed instructions. Each takes and
returns float64 scalars. numba compiles each once (``jit_inline``) and LLVM inlines it where it is
called; a loop over lanes then needs a trip count known only as it runs (a constant one is unrolled
before the inlining, and the unrolled calls are not vectorised).

Algorithms (every branch of the originals computed, then chosen by selects):

- ``fma(a, b, c)``: a b + c rounded once (IEEE 754's fusedMultiplyAdd), one instruction in a loop over
  lanes where two would be; the same bits on every machine (LLVM's ``llvm.fma``, never a contraction
  left to the compiler), and in plain Python the exact sum of fractions rounded. ``dot3`` is the
  three-term dot product through it. The polynomials of sin, cos and log below, and the formulas of
  the compiled loop, fuse their products into their sums with it.
- ``sin``, ``cos``, ``sincos``: Cody–Waite reduction by pi/2 with fdlibm's three-part pi/2
  (pio2_1..pio2_3 and their tails, k = rint(x 2/pi)), then the fdlibm (FreeBSD msun) ``__kernel_sin`` and
  ``__kernel_cos`` polynomials on [-pi/4, pi/4]; the quadrant picks one of them and a sign.
  ``sincos_turns(t)`` (sin and cos of 2 pi t) takes whole quarter turns off t exactly and gives the
  kernels (4t - k) pi/2; ``sincos_small(x)`` gives them x itself (|x| below pi/4, no reduction).
- ``atan``: Cephes' ``atan`` (ranges split at 0.66 and tan(3pi/8), rational approximation P/Q).
  ``atan2`` reduces to atan(q) with q = min(|x|, |y|) / max(|x|, |y|) in [0, 1] and adds the octant's
  multiple of pi/2 in two parts; its zeros, infinities and NaN follow numpy (C99 Annex F).
- ``log``: fdlibm's ``__ieee754_log`` (x = m 2^k with m in [sqrt(2)/2, sqrt(2)), f = m - 1,
  s = f/(2 + f), Lg1..Lg7); subnormals are first scaled by 2^54.
- ``exp``: fdlibm's ``__ieee754_exp`` (x = k ln2 + r, Cody–Waite ln2 in two parts, P1..P5); 2^k is applied
  as two factors 2^(k//2) 2^(k - k//2), so results rounding to subnormals are rounded once, correctly.

Accuracy, as the largest distance to numpy's result counted in doubles (ulp), measured over millions of
random arguments (uniform in value over the ranges given, and uniform in bits over all doubles) and the edges:

- ``fma``: correctly rounded, its zeros, infinities and NaN as IEEE 754's.
- ``sin``, ``cos``, ``sincos``: 1 ulp for |x| <= 1.6e6 (2^20 pi/2, the exactness limit of the
  reduction). Beyond it k pi/2 is no longer exact and the absolute error grows as |x|: below 2^-52 |x|
  for |x| < 2^52 (measured 1.4 2^-53 |x|), so the result means little past 1e10 and nothing past 2^52;
  for every finite x it is finite and in [-1, 1]. inf and NaN give NaN, sin(-0.0) is -0.0.
  ``sincos_turns``: 1 ulp of sin and cos of the exact 2 pi t for every finite t (against extended
  precision); ``sincos_small``: ``sincos``'s numbers bit for bit for |x| <= ``SMALL_ANGLE``.
- ``atan``: 1 ulp; ``atan2``: 2 ulp, every edge exactly as numpy.
- ``log``: 1 ulp over all positive doubles, subnormals included; log(0) = -inf, log(x < 0) = NaN,
  log(inf) = inf.
- ``exp``: 1 ulp over [-708.4, 709.78]; results in the subnormal range are within 1 subnormal step;
  inf above 709.782712893384, 0 below -745.1332191019412, exp(-inf) = 0.
- NaN in, NaN out for all.
"""

import math

import numpy as np
from llvmlite import ir
from numba import types

from biotrack._jit import intrinsic, jit_inline

__all__ = ["atan", "atan2", "cos", "dot3", "exp", "fma", "log", "sin", "sincos", "sincos_small", "sincos_turns"]


@intrinsic(python=lambda x: np.float64(x).view(np.int64))
def _bits(typingctx, x):
    """The bits of a float64 as an int64 (a bitcast, no conversion)."""
    if x != types.float64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic(python=lambda b: np.int64(b).view(np.float64))
def _from_bits(typingctx, b):
    """The float64 whose bits are the int64 ``b``."""
    if b != types.int64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


@intrinsic(python=lambda condition, a, b: a if condition else b)
def select(typingctx, condition, a, b):
    """a where ``condition`` else b, as one LLVM ``select``: no branch, whatever numba would make of ``a if
    condition else b`` (a branch LLVM may leave in the loop, where it stops the vectoriser)."""
    t = typingctx.unify_pairs(a, b) if isinstance(condition, types.Boolean) else None
    if not isinstance(t, (types.Float, types.Integer, types.Boolean)):
        return None

    def codegen(context, builder, signature, args):
        c, x, y = args
        _, ta, tb = signature.args
        return builder.select(c, context.cast(builder, x, ta, t), context.cast(builder, y, tb, t))

    return t(condition, a, b), codegen


@intrinsic(python=lambda x: math.sqrt(x) if x >= 0.0 else math.nan)
def _sqrt(typingctx, x):
    """LLVM's sqrt (correctly rounded; NaN below 0): numba's math.sqrt and np.sqrt call libm's, which does not vectorise."""
    if x != types.float64:
        return None

    def codegen(context, builder, signature, args):
        return builder.call(builder.module.declare_intrinsic("llvm.sqrt", [ir.DoubleType()]), args)

    return types.float64(types.float64), codegen


@jit_inline
def sqrt(x):
    """The square root, correctly rounded as math.sqrt's (NaN for x < 0), in a form that vectorises."""
    return _sqrt(x)


def _fma_python(a, b, c):
    """a b + c rounded once, in plain Python: the exact value as a fraction, rounded by float() (correctly)."""
    from fractions import Fraction  # here, not at import: only NUMBA_DISABLE_JIT runs this (fractions costs 2 ms to import)

    a, b, c = float(a), float(b), float(c)
    if not (math.isfinite(a) and math.isfinite(b)):
        return a * b + c  # the product infinite or NaN, as a b is
    if not math.isfinite(c):
        return c  # a finite product leaves an infinite or NaN addend as it is
    exact = Fraction(a) * Fraction(b) + Fraction(c)
    if exact == 0:
        return a * b + c  # exact zeros: their sign as IEEE 754 adds them (a b is exact then or cancels c)
    try:
        return float(exact)
    except OverflowError:
        return math.inf if exact > 0 else -math.inf


@intrinsic(python=_fma_python)
def _fma(typingctx, a, b, c):
    """LLVM's fma: one instruction where the CPU has it, else libm's fma (correctly rounded either way)."""
    if not (a == types.float64 and b == types.float64 and c == types.float64):
        return None

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        return builder.call(builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d])), args)

    return types.float64(types.float64, types.float64, types.float64), codegen


@jit_inline
def fma(a, b, c):
    """a b + c rounded once (IEEE 754's fusedMultiplyAdd), the same bits on every machine; in a loop over
    lanes one instruction for a multiplication and an addition."""
    return _fma(a, b, c)


@jit_inline
def dot3(a0, a1, a2, b0, b1, b2):
    """a0 b0 + a1 b1 + a2 b2, the second and third products fused into their additions (``fma``)."""
    return fma(a2, b2, fma(a1, b1, a0 * b0))


# 1.5 2^52: adding it to |v| < 2^51 leaves v's integer part in the low bits of the mantissa
_MAGIC = 6755399441055744.0
_MAGIC_BITS = 0x4338000000000000


# ---- sin, cos -------------------------------------------------------------------------------------------

_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2
_PIO2_1T = 6.07710050650619224932e-11  # pi/2 - pio2_1
_PIO2_2 = 6.07710050630396597660e-11  # second 33 bits
_PIO2_2T = 2.02226624879595063154e-21
_PIO2_3 = 2.02226624871116645580e-21  # third 33 bits
_PIO2_3T = 8.47842766036889956997e-32
_R_MAX = 0.7854  # just above pi/4: a reduced argument beyond it comes only from |x| far past the range

_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10

_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


@jit_inline
def _reduce(x):
    """x = k pi/2 + (y0 + y1), |y0 + y1| <= pi/4: k as a float and the reduced argument in two parts."""
    fn = np.rint(x * _INVPIO2) + 0.0  # + 0.0: k = -0 would turn x = -0 into +0
    r = x - fn * _PIO2_1  # exact for |fn| < 2^20
    t = r
    w = fn * _PIO2_2
    r = t - w
    w = fn * _PIO2_2T - ((t - r) - w)
    t = r
    w = fn * _PIO2_3
    r = t - w
    w = fn * _PIO2_3T - ((t - r) - w)
    y0 = r - w
    y1 = (r - y0) - w
    # far beyond the range y0 is garbage: keep it where the kernels stay within [-1, 1] (NaN passes)
    big = abs(y0) > _R_MAX
    y0 = math.copysign(_R_MAX, y0) if big else y0
    y1 = 0.0 if big else y1
    return fn, y0, y1


@jit_inline
def _kernel_sin(x, y):
    """sin(x + y) for |x + y| <= pi/4, y the tail of x (fdlibm k_sin.c)."""
    z = x * x
    w = z * z
    r = fma(z * w, fma(z, _S6, _S5), fma(z, fma(z, _S4, _S3), _S2))
    v = z * x
    return x - fma(-v, _S1, fma(z, fma(-v, r, 0.5 * y), -y))  # x - ((z (y/2 - v r) - y) - v S1)


@jit_inline
def _kernel_cos(x, y):
    """cos(x + y) for |x + y| <= pi/4, y the tail of x (fdlibm k_cos.c)."""
    z = x * x
    w = z * z
    r = fma(w * w, fma(z, fma(z, _C6, _C5), _C4), z * fma(z, fma(z, _C3, _C2), _C1))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + fma(z, r, -(x * y)))


@jit_inline
def _quadrant(fn):
    """k mod 2 and (k mod 4) // 2, as floats, for k = fn an integer."""
    half = np.floor(0.5 * fn)
    return fn - 2.0 * half, half - 2.0 * np.floor(0.5 * half)


@jit_inline
def _in_quadrant(fn, ks, kc):
    """(sin, cos) of k pi/2 + y from ks, kc = sin(y), cos(y), for k = fn an integer."""
    odd, neg = _quadrant(fn)
    s = kc if odd != 0.0 else ks
    c = ks if odd != 0.0 else kc
    return (-s if neg != 0.0 else s), (-c if odd != neg else c)


@jit_inline
def sincos(x):
    """(sin(x), cos(x)) from one reduction, float64 -> (float64, float64)."""
    fn, y0, y1 = _reduce(x)
    return _in_quadrant(fn, _kernel_sin(y0, y1), _kernel_cos(y0, y1))


_PIO2_HI = 1.57079632679489655800e00  # pi/2 rounded to a double
_PIO2_LO = 6.12323399573676603587e-17  # pi/2 - _PIO2_HI


@jit_inline
def sincos_turns(t):
    """(sin(2 pi t), cos(2 pi t)), the angle given in turns (a Box-Muller transform's, ``noise.philox``).

    Whole quarter turns come off exactly (f = 4t - k, for every finite t), so the polynomials see
    f pi/2 in [-pi/4, pi/4] rounded once, and 2 pi t itself is never rounded (sincos(2 pi t) is off by
    up to 4e-16 in the angle, so by many ulp near the zeros of sin and cos)."""
    q = 4.0 * (t if abs(t) <= 0.5 else t - np.rint(t))  # whole turns off first, exactly (4t may overflow)
    fn = np.rint(q) + 0.0
    f = q - fn
    y0 = f * _PIO2_HI
    return _in_quadrant(fn, _kernel_sin(y0, f * _PIO2_LO), _kernel_cos(y0, f * _PIO2_LO))


SMALL_ANGLE = 0.78
"""Largest |x| for ``sincos_small``: below pi/4, where ``sincos``'s reduction leaves x as it is."""


@jit_inline
def sincos_small(x):
    """(sin(x), cos(x)) for |x| <= ``SMALL_ANGLE``, with no reduction: ``sincos``'s numbers there, bit for
    bit (its reduction gives k = 0 and x itself); beyond it, meaningless (the caller checks |x|)."""
    return _kernel_sin(x, 0.0), _kernel_cos(x, 0.0)


@jit_inline
def sin(x):
    """sin(x), float64 -> float64 (1 ulp for |x| <= 1.6e6): ``sincos``'s first."""
    return sincos(x)[0]


@jit_inline
def cos(x):
    """cos(x), float64 -> float64 (1 ulp for |x| <= 1.6e6): ``sincos``'s second."""
    return sincos(x)[1]


# ---- atan, atan2 ----------------------------------------------------------------------------------------

_T3P8 = 2.41421356237309504880  # tan(3 pi/8)
_MOREBITS = 6.123233995736765886130e-17  # pi/2 - double(pi/2)
_PIO2 = 1.57079632679489661923
_PIO4 = 0.78539816339744830962
_PI = 3.14159265358979323846

_P0 = -8.750608600031904122785e-01
_P1 = -1.615753718733365076637e01
_P2 = -7.500855792314704667340e01
_P3 = -1.228866684490136173410e02
_P4 = -6.485021904942025371773e01
_Q0 = 2.485846490142306297962e01
_Q1 = 1.650270098316988542046e02
_Q2 = 4.328810604912902668951e02
_Q3 = 4.853903996359136964868e02
_Q4 = 1.945506571482613964425e02


@jit_inline
def _atan_core(r):
    """atan(r) for |r| <= tan(pi/8) (Cephes' rational approximation)."""
    z = r * r
    p = (((_P0 * z + _P1) * z + _P2) * z + _P3) * z + _P4
    q = ((((z + _Q0) * z + _Q1) * z + _Q2) * z + _Q3) * z + _Q4
    return r + r * (z * p / q)


@jit_inline
def atan(x):
    """atan(x), float64 -> float64 (1 ulp)."""
    a = abs(x)
    high = a > _T3P8
    mid = a > 0.66
    # the three ranges as num/den: x, -1/x and (x-1)/(x+1), with one division
    num = -1.0 if high else (a - 1.0 if mid else a)
    den = a if high else (a + 1.0 if mid else 1.0)
    base = _PIO2 if high else (_PIO4 if mid else 0.0)
    extra = _MOREBITS if high else (0.5 * _MOREBITS if mid else 0.0)
    z = base + (_atan_core(num / den) + extra)
    return math.copysign(z, x)


@jit_inline
def atan2(y, x):
    """atan2(y, x), float64, float64 -> float64 (2 ulp; numpy's values at zeros, infinities and NaN)."""
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    num = ax if swap else ay
    den = ay if swap else ax
    q = num / den  # in [0, 1]; NaN for 0/0, inf/inf or a NaN
    q = 0.0 if ay == 0.0 and ax == 0.0 else q  # written as selects: a NaN fails both
    q = 1.0 if ay == math.inf and ax == math.inf else q
    mid = q > 0.66
    t = _atan_core((q - 1.0) / (q + 1.0) if mid else q) + (0.5 * _MOREBITS if mid else 0.0)
    t = _PIO4 + t if mid else t  # atan(q) in [0, pi/4]
    west = math.copysign(1.0, x) < 0.0
    # atan2 = base + sign t, base in {0, pi/2, pi} kept as a double and its tail
    base_hi = (_PIO2 if swap else _PI) if west else (_PIO2 if swap else 0.0)
    base_lo = (_MOREBITS if swap else 2.0 * _MOREBITS) if west else (_MOREBITS if swap else 0.0)
    st = t if swap == west else -t
    return math.copysign(base_hi + (st + base_lo), y)


# ---- log, exp -------------------------------------------------------------------------------------------

_LN2_HI = 6.93147180369123816490e-01  # k ln2_hi is exact for |k| < 2^20
_LN2_LO = 1.90821492927058770002e-10
_TWO54 = 1.80143985094819840000e16
_MIN_NORMAL = 2.2250738585072014e-308

_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01


@jit_inline
def log(x):
    """Natural logarithm, float64 -> float64 (1 ulp; log(0) = -inf, log(x < 0) = NaN)."""
    tiny = x < _MIN_NORMAL
    xs = x * _TWO54 if tiny else x
    b = _bits(xs)
    hx = b >> 32
    k = (hx >> 20) - (1023 + 54 if tiny else 1023)
    hx = hx & 0xFFFFF
    i = (hx + 0x95F64) & 0x100000
    # m = x 2^-k normalised into [sqrt(2)/2, sqrt(2))
    m = _from_bits(((hx | (i ^ 0x3FF00000)) << 32) | (b & 0xFFFFFFFF))
    k = k + (i >> 20)
    dk = _from_bits(k + _MAGIC_BITS) - _MAGIC  # float(k), without an int -> float conversion
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * fma(w, fma(w, _LG6, _LG4), _LG2)
    t2 = z * fma(w, fma(w, fma(w, _LG7, _LG5), _LG3), _LG1)
    r = t2 + t1
    hfsq = 0.5 * f * f
    wide = ((hx - 0x6147A) | (0x6B851 - hx)) > 0  # m beyond about 1.4 or 1.2: the half f^2 form is kept
    with_hfsq = dk * _LN2_HI - ((hfsq - (s * (hfsq + r) + dk * _LN2_LO)) - f)
    plain = dk * _LN2_HI - ((s * (f - r) - dk * _LN2_LO) - f)
    res = with_hfsq if wide else plain
    res = math.inf if x == math.inf else res
    res = -math.inf if x == 0.0 else res
    return res if x >= 0.0 else math.nan  # x < 0 or NaN


_INVLN2 = 1.44269504088896338700e00
_EXP_HIGH = 710.0  # beyond exp's overflow (709.78) and underflow (-745.13) thresholds:
_EXP_LOW = -746.0  # x is clamped there, which keeps k within two exponents' reach

_E1 = 1.66666666666666019037e-01
_E2 = -2.77777777770155933842e-03
_E3 = 6.61375632143793436117e-05
_E4 = -1.65339022054652515390e-06
_E5 = 4.13813679705723846039e-08


@jit_inline
def _pow2(k):
    """2.0**k for an integer-valued float k in [-1022, 1023]."""
    return _from_bits((_bits(k + _MAGIC) - _MAGIC_BITS + 1023) << 52)


@jit_inline
def exp(x):
    """e^x, float64 -> float64 (1 ulp; inf above 709.78, 0 below -745.13)."""
    xc = _EXP_HIGH if x > _EXP_HIGH else x  # a NaN passes both
    xc = _EXP_LOW if xc < _EXP_LOW else xc
    k = np.rint(xc * _INVLN2)
    hi = xc - k * _LN2_HI
    lo = k * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_E1 + t * (_E2 + t * (_E3 + t * (_E4 + t * _E5))))
    y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)  # e^r
    # 2^k in two factors: the first product is exact, the second rounds once (to inf, or a subnormal)
    k1 = np.floor(0.5 * k)
    return (y * _pow2(k1)) * _pow2(k - k1)
