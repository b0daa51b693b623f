# Copyright 2026 The diffdrive_pid Authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Branch-free scalar maths for the SIMD episode kernel (``core.fast_episode``).

Every function here compiles to straight-line code (selects, no branches, no libm calls), so
a loop over a block's lanes that calls them is vectorised by LLVM: ``fma`` (one rounding),
``divide`` and ``quotient`` (a multiplication corrected to the correctly rounded quotient),
``sincos`` (fdlibm's polynomials after a reduction by pi/2), ``turn`` (sin and cos of an angle
near one whose sin and cos are known), ``atan`` (fdlibm's, its interval reduction by selects:
the line of sight of ``control.controller_errors``), ``wrap`` (``control.wrap_angle``),
``clip`` (``model.limit_torque``) and ``distance_error`` (``tracking_errors``'s ``e_d``).
"""

from __future__ import annotations

import math

from diffdrive_pid.core.numba_cache import jit_all
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
import numpy as np

jit_all()  # numba now: the kernels below are made at import (intrinsics)

# sin and cos. Numba calls libm's sin and cos, which LLVM cannot vectorise: it splits a loop's
# vector call back into scalar calls (numba's SVML path is not active in this llvmlite build),
# so the kernel has its own branch-free pair. Cody-Waite reduction by pi/2 in three parts
# (pi/2 = PIO2_HI + PIO2_LO + PIO2_LO2, applied by fused multiply-adds: x - n PIO2_HI is exact
# for |n| < 2^20) to a double-double remainder, fdlibm's kernels __kernel_sin and
# __kernel_cos (FreeBSD msun k_sin.c, k_cos.c: their coefficients and formulas, the Horner
# steps fused) on it, the quadrant n mod 4 taken by selects. Within 1 ulp of math.sin and
# math.cos (test_fast_episode checks a dense grid) for |x| <= SINCOS_LIMIT; beyond it the
# reduction loses bits. A lane whose argument ever exceeds it (only runaway episodes get
# there) is rerun by the plain kernel; NaN stays NaN in both.
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_HI = 1.5707963267948966  # 0x1.921fb54442d18p+0
_PIO2_LO = 6.123233995736766e-17  # 0x1.1a62633145c07p-54
_PIO2_LO2 = -1.4973849048591698e-33  # -0x1.f1976b7ed8fbcp-110
_ROUNDER = 6755399441055744.0  # 1.5 * 2^52: t + R holds round(t) in its low mantissa bits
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
SINCOS_LIMIT = 1.0e6  # rad; 2^20 pi/2 is 1.65e6
NEAR = 2.0 ** -5  # rad: turn's range
# atan. libm's atan is a call too (see sincos), so fdlibm's s_atan.c (FreeBSD msun): its
# intervals of |x| (bounds _ATAN_BOUNDS: 7/16, 11/16, 19/16, 39/16), where atan(|x|) =
# atan(c) + atan(t) with c = 0, 1/2, 1, 3/2, inf; each reduction t is (p |x| - q) / (p + q |x|)
# with the interval's p, q (fdlibm's operations, each rounded as there), atan(c) as the
# double-double _ATAN_HI + _ATAN_LO, then its odd polynomial in t (the Horner steps fused).
_ATAN_BOUNDS = (0.4375, 0.6875, 1.1875, 2.4375)
_ATAN_HI = (4.63647609000806093515e-01, 7.85398163397448278999e-01,
            9.82793723247329054082e-01, 1.57079632679489655800e+00)
_ATAN_LO = (2.26987774529616870924e-17, 3.06161699786838301793e-17,
            1.39033110312309984516e-17, 6.12323399573676603587e-17)
_AT = (3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01,
       -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02,
       6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02,
       -3.65315727442169155270e-02, 1.62858201153657823623e-02)
_ATAN_HUGE = 2.0 ** 66  # fdlibm returns atan(inf) from here on (also for inf, where t is NaN)
_HALF_PI = _ATAN_HI[3] + _ATAN_LO[3]
_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI


@intrinsic
def fma(typingctx, a, b, c):
    """Return ``a b + c`` rounded once (LLVM's ``llvm.fma``, vectorised like any operation)."""
    if not all(isinstance(t, types.Float) for t in (a, b, c)):
        return None
    signature = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, sig, args):
        return builder.fma(*args)
    return signature, codegen


@intrinsic
def _bits(typingctx, x):
    """Return the bits of the float64 ``x`` as an int64."""
    if not isinstance(x, types.Float):
        return None
    signature = types.int64(types.float64)

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return signature, codegen


@njit(cache=True, error_model='numpy')
def divide(a, b, reciprocal):
    """
    Return ``a / b`` given ``reciprocal = 1 / b``, without a division instruction.

    Markstein's correction of ``q = a reciprocal``: the residual ``r = a - b q`` is exact in a
    fused multiply-add, and ``q + r reciprocal`` rounded once is the correctly rounded quotient
    (test_fast_episode compares millions). ``r`` 0 or NaN keeps ``q``: a zero's sign, an
    infinite ``a``.
    """
    q = a * reciprocal
    r = fma(-q, b, a)
    return fma(r, reciprocal, q) if abs(r) > 0.0 else q


@njit(cache=True, error_model='numpy')
def quotient(a, b, reciprocal):
    """Return ``divide`` where an infinite ``a`` may give NaN and a zero quotient +0."""
    q = a * reciprocal
    return fma(fma(-q, b, a), reciprocal, q)


@njit(cache=True, error_model='numpy')
def sincos(x):
    """Return ``(sin x, cos x)``: fdlibm's kernels after a reduction by pi/2, no branches."""
    shifted = fma(x, _INVPIO2, _ROUNDER)
    n = shifted - _ROUNDER
    quadrant = _bits(shifted)  # n mod 4 in the low bits, also for n < 0
    r = fma(-n, _PIO2_HI, x)  # exact
    y0 = fma(-n, _PIO2_LO, r)
    y1 = fma(-n, _PIO2_LO2, fma(-n, _PIO2_LO, r - y0))
    z = y0 * y0
    v = z * z
    # __kernel_sin(y0, y1, 1): y0 - ((z (y1/2 - u r) - y1) - u S1), u = z y0
    p = fma(z * v, fma(z, _S6, _S5), fma(z, fma(z, _S4, _S3), _S2))
    u = z * y0
    s = y0 - fma(-u, _S1, fma(z, fma(-u, p, 0.5 * y1), -y1))
    # __kernel_cos(y0, y1): w + (((1 - w) - z/2) + (z q - y0 y1)), w = 1 - z/2
    q = fma(v * v, fma(z, fma(z, _C6, _C5), _C4), z * fma(z, fma(z, _C3, _C2), _C1))
    half = 0.5 * z
    w = 1.0 - half
    c = w + (((1.0 - w) - half) + fma(z, q, -(y0 * y1)))
    # quadrant 0 (s, c), 1 (c, -s), 2 (-s, -c), 3 (-c, s)
    odd = (quadrant & 1) != 0
    upper = (quadrant & 2) != 0
    sine = c if odd else s
    cosine = s if odd else c
    return (-sine if upper else sine), (-cosine if upper != odd else cosine)


@njit(cache=True, error_model='numpy')
def turn(sin_theta, cos_theta, delta):
    """
    Return ``(sin, cos)`` of ``theta + delta`` from those of ``theta``, for ``|delta| <= NEAR``.

    ``sin(delta)`` and ``cos(delta) - 1`` by the first terms of fdlibm's kernels (the terms
    left out are below 2^-63 there), then the angle sums ``s + (s (cos delta - 1) + c sin
    delta)`` and ``c + (c (cos delta - 1) - s sin delta)``: within an ulp of 1, like ``sincos``.
    """
    z = delta * delta
    s = fma(delta * z, fma(z, fma(z, _S3, _S2), _S1), delta)
    m = z * fma(z, fma(z, fma(z, _C3, _C2), _C1), -0.5)
    return (sin_theta + fma(sin_theta, m, cos_theta * s),
            cos_theta + fma(cos_theta, m, -(sin_theta * s)))


@njit(cache=True, error_model='numpy')
def atan(x):
    """
    Return the arctangent within an ulp of libm's: fdlibm's, selects for its branches.

    The five intervals' reductions are one formula ``t = (p a - q) / (p + q a)`` of ``a =
    |x|`` with selected ``(p, q)``: ``(1, 0)`` gives ``a``, ``(2, 1)`` ``(2a - 1) / (2 + a)``,
    ``(1, 1)`` ``(a - 1) / (1 + a)``, ``(1, 1.5)`` ``(a - 1.5) / (1 + 1.5 a)``, ``(0, 1)`` ``-1 /
    a``, each rounded as fdlibm's; with ``atan(c)`` 0 the first interval's ``hi - ((t S - lo) -
    t)`` is fdlibm's ``t - t S`` exactly. The sign is ``x``'s (``-0`` stays ``-0``); NaN stays
    NaN.
    """
    a = abs(x)
    first = a < _ATAN_BOUNDS[0]
    second = a < _ATAN_BOUNDS[1]
    third = a < _ATAN_BOUNDS[2]
    fourth = a < _ATAN_BOUNDS[3]
    p = 1.0 if first else (2.0 if second else (1.0 if fourth else 0.0))
    q = 0.0 if first else (1.0 if third else (1.5 if fourth else 1.0))
    hi = 0.0 if first else (_ATAN_HI[0] if second else (
        _ATAN_HI[1] if third else (_ATAN_HI[2] if fourth else _ATAN_HI[3])))
    lo = 0.0 if first else (_ATAN_LO[0] if second else (
        _ATAN_LO[1] if third else (_ATAN_LO[2] if fourth else _ATAN_LO[3])))
    t = (p * a - q) / (p + q * a)
    z = t * t
    w = z * z
    odd = z * fma(w, fma(w, fma(w, fma(w, fma(w, _AT[10], _AT[8]), _AT[6]), _AT[4]), _AT[2]),
                  _AT[0])
    even = w * fma(w, fma(w, fma(w, fma(w, _AT[9], _AT[7]), _AT[5]), _AT[3]), _AT[1])
    result = hi - ((t * (odd + even) - lo) - t)
    result = _HALF_PI if a >= _ATAN_HUGE else result
    return -result if _bits(x) < 0 else result


@njit(cache=True, error_model='numpy')
def wrap(angle):
    """Return ``control.wrap_angle(angle)`` for ``|angle|`` < 1e15, without a branch."""
    wrapped = angle - _TWO_PI * np.ceil(quotient(angle - math.pi, _TWO_PI, _INV_TWO_PI))
    # wrap_angle's fmod leaves a value below 2 pi as it is; only its correction remains
    return (wrapped - _TWO_PI if wrapped > math.pi
            else (wrapped + _TWO_PI if wrapped <= -math.pi else wrapped))


@njit(cache=True, error_model='numpy')
def clip(value, limit):
    """Return ``model.limit_torque`` for a ``limit`` > 0, without a branch (NaN stays NaN)."""
    clipped = limit if value > limit else value
    return -limit if value < -limit else clipped


@njit(cache=True, error_model='numpy')
def distance_error(error_x, error_y, along, signed):
    """Return ``tracking_errors``'s signed or unsigned ``e_d`` (``along`` only gives the sign)."""
    distance = math.sqrt(error_x * error_x + error_y * error_y)
    return -distance if signed and along < 0.0 else distance
