r"""Vectorisable sine, cosine and logarithm for the twin's kernels (compiled, branch-free).

numba has no vector math library here (no SVML), so a loop over arms that calls ``math.sin``
or ``math.log`` stays scalar. These functions are straight-line arithmetic on float64 and
int64 (no calls, no branches), so LLVM inlines them and emits vector code across the arms of a
batch (:mod:`softarm.twin.lanes`). The single-arm kernel keeps libm: its results, and the
pick-and-place figures built on them, stay those of the scalar twin (one ulp in a sine moved a
marginal seal of the default 50-trial run).

* :func:`sincos` — FreeBSD msun's medium-range reduction x = n π/2 + y (π/2 in three parts,
  the second Cody–Waite iteration always on, valid for |x| < 2²⁰ π/2 ≈ 1.6·10⁶ rad) and its
  kernels ``__kernel_sin`` / ``__kernel_cos`` (degree-13 and -14 minimax polynomials on
  [−π/4, π/4] with the tail y₁ of the reduction), selected by n mod 4.
* :func:`log` — FreeBSD msun's ``__ieee754_log``: x = 2^k (1 + f) with 1 + f in
  [√2/2, √2), s = f/(2 + f), log(1 + f) = 2s + s R(s²) (a degree-14 minimax polynomial in s),
  both of its accuracy branches evaluated and selected. For positive, normal, finite x only
  (the Box–Muller uniforms are in [2⁻⁵⁴, 1)).

Both are within one unit in the last place of the correctly rounded result (msun's bound:
below 1 ulp); ``tests/test_twin_vmath.py`` measures the largest deviation from libm over 10⁶
arguments of the twin's ranges.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

if TYPE_CHECKING:
    from collections.abc import Callable


def _bitcast(src: types.Type, dst: types.Type, lty: ir.Type) -> object:
    """An intrinsic reinterpreting the 64 bits of a ``src`` as a ``dst`` (free in vector
    code)."""

    def define(typingctx, x):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.bitcast(args[0], lty)

        return dst(src), codegen

    return intrinsic(define)


_f2i = cast("Callable[[float], int]", _bitcast(types.float64, types.int64, ir.IntType(64)))
_i2f = cast("Callable[[int], float]", _bitcast(types.int64, types.float64, ir.DoubleType()))
#: The bits of a float64 as a uint64 and back (the batch keeps its generators' states in its
#: float64 work array).
f2u = cast("Callable[[float], np.uint64]", _bitcast(types.float64, types.uint64, ir.IntType(64)))
u2f = cast("Callable[[np.uint64], float]", _bitcast(types.uint64, types.float64, ir.DoubleType()))


_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_2T = 2.02226624879595063154e-21
_TOINT = 6755399441055744.0  # 1.5 * 2**52: x + _TOINT - _TOINT rounds x to an integer
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


@nb.njit(cache=True, error_model="numpy", inline="always")
def sincos(x: float) -> tuple[float, float]:
    """(sin x, cos x) for |x| < 1.6·10⁶ rad, within 1 ulp (no branches, vectorisable)."""
    fn = (x * _INVPIO2 + _TOINT) - _TOINT
    n = int(fn) & 3
    r = x - fn * _PIO2_1
    w = fn * _PIO2_2
    y0 = r - w
    w = fn * _PIO2_2T - ((r - y0) - w)
    t = y0
    y0 = t - w
    y1 = (t - y0) - w
    z = y0 * y0
    v = z * y0
    rs = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    ks = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * _S1)
    ww = z * z
    rc = z * (_C1 + z * (_C2 + z * _C3)) + ww * ww * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    one_m = 1.0 - hz
    kc = one_m + (((1.0 - one_m) - hz) + (z * rc - y0 * y1))
    odd = (n & 1) != 0
    s = kc if odd else ks
    c = ks if odd else kc
    s = -s if (n & 2) != 0 else s
    c = -c if ((n + 1) & 2) != 0 else c
    return s, c


@nb.njit(cache=True, error_model="numpy", inline="always")
def sin(x: float) -> float:
    """sin x [-], see :func:`sincos`."""
    return sincos(x)[0]


@nb.njit(cache=True, error_model="numpy", inline="always")
def cos(x: float) -> float:
    """cos x [-], see :func:`sincos`."""
    return sincos(x)[1]


_LN2_HI, _LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10
_LG1, _LG2, _LG3 = 6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01
_LG4, _LG5 = 2.222219843214978396e-01, 1.818357216161805012e-01
_LG6, _LG7 = 1.531383769920937332e-01, 1.479819860511658591e-01


@nb.njit(cache=True, error_model="numpy", inline="always")
def log(x: float) -> float:
    """Natural logarithm of a positive normal finite x, within 1 ulp (vectorisable)."""
    bits = _f2i(x)
    hx = bits >> 32
    k = (hx >> 20) - 1023
    hx &= 0x000FFFFF
    i = (hx + 0x95F64) & 0x100000
    m = ((hx | (i ^ 0x3FF00000)) << 32) | (bits & 0xFFFFFFFF)
    k += i >> 20
    f = _i2f(m) - 1.0
    s = f / (2.0 + f)
    dk = float(k)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    big = ((hx - 0x6147A) | (0x6B851 - hx)) > 0
    rr = t2 + t1
    hfsq = 0.5 * f * f
    a = dk * _LN2_HI - ((hfsq - (s * (hfsq + rr) + dk * _LN2_LO)) - f)
    b = dk * _LN2_HI - ((s * (f - rr) - dk * _LN2_LO) - f)
    return a if big else b
