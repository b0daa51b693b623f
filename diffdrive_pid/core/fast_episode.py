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
The batch episode kernel of ``core.episode``, vectorised across candidates and scenarios.

``FastRunner(scenarios).run(gains)`` runs every row of ``gains`` (N, 6) on every scenario in
one threaded call and returns every metric array of ``finalize``, shaped (N, S). The scenarios
may differ in anything but ``sampling.dt``, ``sampling.substeps`` and ``trajectory.t_end``
(``ValueError``).

Layout. A lane is one (scenario, candidate) pair. Scenarios that share the distance-error
mode, the sensing switch and delay, the controller's clamp, anti-windup and filter and the
plant's limit form a group; a group's pairs, scenario-major, are cut into blocks of ``BLOCK``
lanes (the last one padded with copies of its last pair, dropped at the end) and a ``prange``
runs the blocks. A block keeps its lanes' state, PID memory, gains, robot constants, reference,
noise and metric sums as the rows of one local ``(ROWS, BLOCK)`` array and runs each stage of
a control step as a loop of fixed trip count ``BLOCK`` over the lanes, which LLVM turns into
SIMD code; what a group shares is a scalar of the block, and each of its variants has its own
loop.

Arithmetic. That of ``_episode`` (``tracking_errors``, ``pid_pair_step``, ``limit_torque``,
``state_derivative`` and ``rk4_step``, the ``accumulate_*`` functions), written again over the
lanes operation for operation in the same order, except: sin and cos, which libm gives one at
a time (see ``sincos``), come from fdlibm's polynomials, or for an angle within ``NEAR`` of one
whose sin and cos are known (the RK4 stages', the sensed one) from turning those (``turn``);
a division is a multiplication corrected by fused multiply-adds (``divide``: the same correctly
rounded quotient); ``wrap`` is ``wrap_angle`` without branches. So a lane differs from
``_episode`` by an ulp of a sin or cos here and there: a well-conditioned episode agrees to
~1e-11 relative (test_fast_episode holds it to 1e-9), a diverging one diverges at the same
sample, and a chaotic one (gains riding a torque limit) ends anywhere, as it does when its
start pose moves by 1e-12 m.

Divergence. A lane that diverges (``sample_diverged`` at a sample) has its sums and sample
index copied out at once, then coasts from the start with zero gains; a block stops when all
of its lanes have. A lane whose angle ever leaves ``SINCOS_LIMIT`` (only runaway episodes get
there), and every lane of a scenario whose reference angle passes 1e12 rad, is run again by
``EpisodeRunner``, so its metrics are exactly the plain kernel's. A lane's result never depends
on the other lanes of its block: it is bitwise the same in any batch, serial or threaded.
"""

from __future__ import annotations

import math

from diffdrive_pid.core.control import (AW_BACK_CALCULATION, AW_CONDITIONAL, back_calculation_gain,
                                        C_FILTER, C_LIMIT, C_STRATEGY, C_TRACKING, GAIN_NAMES,
                                        MODE_ALONG, MODE_UNSIGNED)
from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.metrics import (DIVERGENCE_DISTANCE, finalize, S_APPLIED, S_EFFORT, S_PEAK,
                                        S_PREVIOUS_DISTANCE, S_PREVIOUS_LEFT, S_PREVIOUS_RIGHT,
                                        S_SATURATED, S_SIGN_CHANGES, S_SMOOTH, S_VARIATION,
                                        SUM_SIZE)
from diffdrive_pid.core.model import P_C, P_C0, P_K, P_L, P_M11, P_M12, P_R
from diffdrive_pid.core.scenario import Scenario
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic
import numpy as np

BLOCK = 64  # lanes per block: a compile-time trip count, so each stage loop is vectorised
# Rows of a block's work array: state, PID memory, gains, scratch of one step, sums, flags.
(X, Y, THETA, OMEGA_RIGHT, OMEGA_LEFT,
 INTEGRAL_V, INTEGRAL_THETA, PREVIOUS_D, PREVIOUS_THETA, DERIVATIVE_V, DERIVATIVE_THETA,
 KP1, KI1, KD1, KP2, KI2, KD2, BACK_V, BACK_THETA,
 COS, SIN, ERROR_X, ERROR_Y, ERROR_THETA, SEEN_D, SEEN_THETA, TAU_RIGHT, TAU_LEFT,
 LARGEST, ALIVE, LEAVING, THETA_STAGE, RIGHT_STAGE, LEFT_STAGE, SIN_STAGE, COS_STAGE,
 U_V, U_THETA, HELD_V, HELD_THETA, RIGHT_NEW, LEFT_NEW,
 X_D, Y_D, THETA_D, NOISE_X, NOISE_Y, NOISE_THETA) = range(48)
ACC = 48  # rows ACC + 0..4: the RK4 sum of the stages' derivatives
MODEL = 53  # rows MODEL + 0..9: the lane's robot constants (_derivative's model)
SUMS = 63  # rows SUMS + S_* hold metrics.SUM_SIZE's accumulators
ROWS = SUMS + SUM_SIZE
_GAIN_ROWS = (KP1, KI1, KD1, KP2, KI2, KD2)
_STATE_ROWS = (X, Y, THETA, OMEGA_RIGHT, OMEGA_LEFT)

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
_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI
_DIVERGENCE_SQUARED = DIVERGENCE_DISTANCE * DIVERGENCE_DISTANCE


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
def _quotient(a, b, reciprocal):
    """``divide`` where an infinite ``a`` may give NaN and a zero quotient +0."""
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
def wrap(angle):
    """Return ``control.wrap_angle(angle)`` for ``|angle|`` < 1e15, without a branch."""
    wrapped = angle - _TWO_PI * np.ceil(_quotient(angle - math.pi, _TWO_PI, _INV_TWO_PI))
    # wrap_angle's fmod leaves a value below 2 pi as it is; only its correction remains
    return (wrapped - _TWO_PI if wrapped > math.pi
            else (wrapped + _TWO_PI if wrapped <= -math.pi else wrapped))


@njit(cache=True, error_model='numpy')
def _clip(value, limit):
    """``model.limit_torque`` for a ``limit`` > 0, without a branch (NaN stays NaN)."""
    clipped = limit if value > limit else value
    return -limit if value < -limit else clipped


@njit(cache=True, error_model='numpy')
def _distance(error_x, error_y, along, signed):
    """``tracking_errors``'s signed or unsigned ``e_d`` (``along`` only gives the sign)."""
    distance = math.sqrt(error_x * error_x + error_y * error_y)
    return -distance if signed and along < 0.0 else distance


@njit(cache=True, error_model='numpy')
def _derivative(sin_theta, cos_theta, omega_right, omega_left, tau_right, tau_left, model):
    """``model.state_derivative`` given ``sin(theta)``, ``cos(theta)``: the same operations."""
    radius, two_l, inverse_two_l, k, c, c0, m11, m12, det, inverse_det = model
    v = radius * (omega_right + omega_left) / 2.0
    theta_dot = _quotient(radius * (omega_right - omega_left), two_l, inverse_two_l)
    rhs_right = k * tau_right - (c * omega_right + c0 * theta_dot * omega_left)
    rhs_left = k * tau_left - (-c0 * theta_dot * omega_right + c * omega_left)
    return (v * cos_theta, v * sin_theta, theta_dot,
            _quotient(m11 * rhs_right - m12 * rhs_left, det, inverse_det),
            _quotient(m11 * rhs_left - m12 * rhs_right, det, inverse_det))


@njit(cache=True, error_model='numpy')
def _derivative_ideal(sin_theta, cos_theta, omega_right, omega_left, tau_right, tau_left,
                      model):
    """Return ``_derivative`` for ``k = 1``, ``c = 0`` without those terms (finite: the same)."""
    radius, two_l, inverse_two_l, _, _, c0, m11, m12, det, inverse_det = model
    v = radius * (omega_right + omega_left) / 2.0
    theta_dot = _quotient(radius * (omega_right - omega_left), two_l, inverse_two_l)
    rhs_right = tau_right - c0 * theta_dot * omega_left
    rhs_left = tau_left - -c0 * theta_dot * omega_right
    return (v * cos_theta, v * sin_theta, theta_dot,
            _quotient(m11 * rhs_right - m12 * rhs_left, det, inverse_det),
            _quotient(m11 * rhs_left - m12 * rhs_right, det, inverse_det))


@njit(cache=True, error_model='numpy')
def _write_lane(w, i, out_sums, k, substeps):
    """Copy lane ``i``'s sums into ``out_sums`` as ``_episode`` leaves them at sample ``k``."""
    for f in range(SUM_SIZE):
        out_sums[f] = w[SUMS + f, i]
    out_sums[S_APPLIED] = float(k * substeps)
    out_sums[S_PREVIOUS_RIGHT] = w[TAU_RIGHT, i]
    out_sums[S_PREVIOUS_LEFT] = w[TAU_LEFT, i]


@njit(cache=True, error_model='numpy')
def _retire(w, i, history, start_pose):
    """Let lane ``i`` coast from the start pose with zero gains: finite values, no more work."""
    w[ALIVE, i] = 0.0
    for f in range(6):
        w[_GAIN_ROWS[f], i] = 0.0
    for f in range(5):
        w[_STATE_ROWS[f], i] = start_pose[f]
    for f in range(INTEGRAL_V, DERIVATIVE_THETA + 1):
        w[f, i] = 0.0
    w[LARGEST, i] = 0.0
    for f in range(history.shape[0]):
        for g in range(3):
            history[f, g, i] = start_pose[g]
        history[f, 3, i] = math.sin(start_pose[2])
        history[f, 4, i] = math.cos(start_pose[2])


@njit(cache=True, error_model='numpy')
def _lane_model(w, i):
    """Return lane ``i``'s robot constants, the tuple ``_derivative`` takes."""
    return (w[MODEL, i], w[MODEL + 1, i], w[MODEL + 2, i], w[MODEL + 3, i], w[MODEL + 4, i],
            w[MODEL + 5, i], w[MODEL + 6, i], w[MODEL + 7, i], w[MODEL + 8, i], w[MODEL + 9, i])


@njit(cache=True, error_model='numpy')
def _first_stage(w, i, k1, weight):
    """Start lane ``i``'s RK4 sum with ``k1``, set its next stage; return 1 beyond ``NEAR``."""
    for f in range(5):
        w[ACC + f, i] = k1[f]
    theta = w[THETA, i]
    theta_stage = theta + weight * k1[2]
    w[THETA_STAGE, i] = theta_stage
    w[RIGHT_STAGE, i] = w[OMEGA_RIGHT, i] + weight * k1[3]
    w[LEFT_STAGE, i] = w[OMEGA_LEFT, i] + weight * k1[4]
    return 0 if abs(theta_stage - theta) <= NEAR else 1


@njit(cache=True, error_model='numpy')
def _next_stage(w, i, kn, factor, weight):
    """Add ``factor kn`` to lane ``i``'s RK4 sum, set its next stage; return 1 beyond ``NEAR``."""
    for f in range(5):
        w[ACC + f, i] = w[ACC + f, i] + factor * kn[f]
    theta = w[THETA, i]
    theta_stage = theta + weight * kn[2]
    w[THETA_STAGE, i] = theta_stage
    w[RIGHT_STAGE, i] = w[OMEGA_RIGHT, i] + weight * kn[3]
    w[LEFT_STAGE, i] = w[OMEGA_LEFT, i] + weight * kn[4]
    return 0 if abs(theta_stage - theta) <= NEAR else 1


@njit(cache=True, error_model='numpy')
def _block(block, gains, pair_scenario, pair_candidate, block_start, block_size, ref, noise,
           initial, params, settings, modes, delays, sensing, tau_max, saturation_limit, h,
           substeps, n_steps, sums, diverged_index, rerun):
    """Run block ``block`` of (scenario, candidate) pairs; write their results."""
    w = np.zeros((ROWS, BLOCK))
    start = block_start[block]
    real = block_size[block]  # lanes past it copy the last pair and are dropped
    live = BLOCK
    lanes = np.empty(BLOCK, dtype=np.int64)  # each lane's scenario
    for i in range(BLOCK):
        lanes[i] = pair_scenario[start + min(i, real - 1)]
    uniform = lanes[0] == lanes[BLOCK - 1]  # one scenario (the pairs are scenario-major)
    # the block's scenarios share these (FastRunner groups them so)
    scenario = lanes[0]
    mode = modes[scenario]
    along_mode = mode == MODE_ALONG
    signed = mode != MODE_UNSIGNED
    delay = delays[scenario]
    sensed = sensing[scenario]
    plant_limit = tau_max[scenario]
    saturated_at = saturation_limit[scenario]
    limit = settings[scenario, C_LIMIT]
    strategy = settings[scenario, C_STRATEGY]
    conditional = limit > 0.0 and strategy == AW_CONDITIONAL
    back = limit > 0.0 and strategy == AW_BACK_CALCULATION
    filter_time_constant = settings[scenario, C_FILTER]
    filtered = filter_time_constant > 0.0
    plain_pid = not (limit > 0.0 or plant_limit > 0.0 or saturated_at > 0.0 or filtered)
    # a plant limit at or above the controller's clamp changes nothing: skip it
    clip_plant = plant_limit > 0.0 and not 0.0 < limit <= plant_limit
    denominator = filter_time_constant + h if filtered else h
    inverse_denominator = 1.0 / denominator
    ideal = params[scenario, P_K] == 1.0 and params[scenario, P_C] == 0.0  # k = 1, c = 0
    for i in range(BLOCK):
        s = lanes[i]
        g = gains[pair_candidate[start + min(i, real - 1)]]
        for f in range(6):
            w[_GAIN_ROWS[f], i] = g[f]
        w[BACK_V, i] = back_calculation_gain(g[0], g[1], g[2], settings[s, C_TRACKING], h)
        w[BACK_THETA, i] = back_calculation_gain(g[3], g[4], g[5], settings[s, C_TRACKING], h)
        for f in range(5):
            w[_STATE_ROWS[f], i] = initial[s, f]
        p = params[s]
        m11, m12 = p[P_M11], p[P_M12]
        det = m11 * m11 - m12 * m12
        model = (p[P_R], 2.0 * p[P_L], 1.0 / (2.0 * p[P_L]), p[P_K], p[P_C], p[P_C0], m11, m12,
                 det, 1.0 / det)
        for f in range(10):
            w[MODEL + f, i] = model[f]
        w[ALIVE, i] = 1.0
    history = np.empty((delay + 1, 5, BLOCK))
    slot = 0
    half_h = 0.5 * h
    sixth_h = h / 6.0
    for k in range(n_steps + 1):
        for sub in range(substeps):
            j = k * substeps + sub
            # each lane's reference (and noise) at step j
            if uniform:
                x_d, y_d, theta_d = ref[scenario, 0, j], ref[scenario, 1, j], ref[scenario, 2, j]
                for i in range(BLOCK):
                    w[X_D, i] = x_d
                    w[Y_D, i] = y_d
                    w[THETA_D, i] = theta_d
            else:
                for i in range(BLOCK):
                    w[X_D, i] = ref[lanes[i], 0, j]
                    w[Y_D, i] = ref[lanes[i], 1, j]
                    w[THETA_D, i] = ref[lanes[i], 2, j]
            # tracking_errors of the true pose; without sensing, what the controller sees;
            # with sensing, the pose enters the delay line (slot = j % (delay + 1)), which
            # keeps sin and cos of its angles too
            if sensed:
                for i in range(BLOCK):
                    theta = w[THETA, i]
                    sin_theta, cos_theta = sincos(theta)
                    size = abs(theta)
                    w[LARGEST, i] = size if size > w[LARGEST, i] else w[LARGEST, i]
                    w[COS, i] = cos_theta
                    w[SIN, i] = sin_theta
                    w[ERROR_X, i] = w[X_D, i] - w[X, i]
                    w[ERROR_Y, i] = w[Y_D, i] - w[Y, i]
                    w[ERROR_THETA, i] = wrap(w[THETA_D, i] - theta)
                    history[slot, 0, i] = w[X, i]
                    history[slot, 1, i] = w[Y, i]
                    history[slot, 2, i] = theta
                    history[slot, 3, i] = sin_theta
                    history[slot, 4, i] = cos_theta
            else:
                for i in range(BLOCK):
                    theta = w[THETA, i]
                    sin_theta, cos_theta = sincos(theta)
                    size = abs(theta)
                    w[LARGEST, i] = size if size > w[LARGEST, i] else w[LARGEST, i]
                    w[COS, i] = cos_theta
                    w[SIN, i] = sin_theta
                    w[ERROR_X, i] = w[X_D, i] - w[X, i]
                    w[ERROR_Y, i] = w[Y_D, i] - w[Y, i]
                    w[ERROR_THETA, i] = wrap(w[THETA_D, i] - theta)
            if not sensed and along_mode:
                for i in range(BLOCK):
                    w[SEEN_THETA, i] = w[ERROR_THETA, i]
                    w[SEEN_D, i] = w[ERROR_X, i] * w[COS, i] + w[ERROR_Y, i] * w[SIN, i]
            elif not sensed:
                for i in range(BLOCK):
                    error_x = w[ERROR_X, i]
                    error_y = w[ERROR_Y, i]
                    w[SEEN_THETA, i] = w[ERROR_THETA, i]
                    w[SEEN_D, i] = _distance(error_x, error_y,
                                             error_x * w[COS, i] + error_y * w[SIN, i], signed)
            if sensed:
                # the true pose delay steps ago plus this step's noise
                slot = slot + 1 if slot < delay else 0
                seen = history[slot if j >= delay else 0]
                if uniform:
                    noise_x, noise_y = noise[scenario, j, 0], noise[scenario, j, 1]
                    noise_theta = noise[scenario, j, 2]
                    for i in range(BLOCK):
                        w[NOISE_X, i] = noise_x
                        w[NOISE_Y, i] = noise_y
                        w[NOISE_THETA, i] = noise_theta
                else:
                    for i in range(BLOCK):
                        w[NOISE_X, i] = noise[lanes[i], j, 0]
                        w[NOISE_Y, i] = noise[lanes[i], j, 1]
                        w[NOISE_THETA, i] = noise[lanes[i], j, 2]
                if not signed:
                    for i in range(BLOCK):
                        theta = seen[2, i] + w[NOISE_THETA, i]
                        size = abs(theta)  # no sincos, but wrap needs |theta| < 1e15
                        w[LARGEST, i] = size if size > w[LARGEST, i] else w[LARGEST, i]
                        error_x = w[X_D, i] - (seen[0, i] + w[NOISE_X, i])
                        error_y = w[Y_D, i] - (seen[1, i] + w[NOISE_Y, i])
                        w[SEEN_THETA, i] = wrap(w[THETA_D, i] - theta)
                        w[SEEN_D, i] = math.sqrt(error_x * error_x + error_y * error_y)
                else:
                    # sin and cos of the seen angle: the delay line's turned by a small yaw
                    # noise; a lane with a large one calls sincos, lane by lane
                    far = 0
                    for i in range(BLOCK):
                        noise_theta = w[NOISE_THETA, i]
                        theta = seen[2, i] + noise_theta
                        sin_theta, cos_theta = turn(seen[3, i], seen[4, i], theta - seen[2, i])
                        error_x = w[X_D, i] - (seen[0, i] + w[NOISE_X, i])
                        error_y = w[Y_D, i] - (seen[1, i] + w[NOISE_Y, i])
                        w[SEEN_THETA, i] = wrap(w[THETA_D, i] - theta)
                        w[SEEN_D, i] = error_x * cos_theta + error_y * sin_theta
                        far += 0 if abs(noise_theta) <= NEAR / 2.0 else 1
                    if far > 0:
                        for i in range(BLOCK):
                            theta = seen[2, i] + w[NOISE_THETA, i]
                            sin_theta, cos_theta = sincos(theta)
                            error_x = w[X_D, i] - (seen[0, i] + w[NOISE_X, i])
                            error_y = w[Y_D, i] - (seen[1, i] + w[NOISE_Y, i])
                            near = abs(w[NOISE_THETA, i]) <= NEAR / 2.0
                            along = error_x * cos_theta + error_y * sin_theta
                            w[SEEN_D, i] = w[SEEN_D, i] if near else along
                            size = 0.0 if near else abs(theta)
                            w[LARGEST, i] = size if size > w[LARGEST, i] else w[LARGEST, i]
                    if not along_mode:
                        for i in range(BLOCK):
                            error_x = w[X_D, i] - (seen[0, i] + w[NOISE_X, i])
                            error_y = w[Y_D, i] - (seen[1, i] + w[NOISE_Y, i])
                            w[SEEN_D, i] = _distance(error_x, error_y, w[SEEN_D, i], True)
            if sub == 0:
                # sample_diverged, and the sincos range: lanes that leave now
                leaving = 0
                for i in range(BLOCK):
                    error_x = w[ERROR_X, i]
                    error_y = w[ERROR_Y, i]
                    error_theta = w[ERROR_THETA, i]
                    finite = (math.isfinite(error_x) and math.isfinite(error_y)
                              and math.isfinite(error_theta))
                    out = (not finite or error_x * error_x + error_y * error_y
                           > _DIVERGENCE_SQUARED or w[LARGEST, i] > SINCOS_LIMIT)
                    leave = w[ALIVE, i] != 0.0 and out
                    w[LEAVING, i] = 1.0 if leave else 0.0
                    leaving += 1 if leave else 0
                if leaving > 0:
                    for i in range(BLOCK):
                        if w[LEAVING, i] != 0.0:
                            if i < real:
                                pair = start + i
                                s, c = pair_scenario[pair], pair_candidate[pair]
                                if w[LARGEST, i] > SINCOS_LIMIT:
                                    rerun[s, c] = True
                                diverged_index[s, c] = k
                                _write_lane(w, i, sums[s, c], k, substeps)
                            _retire(w, i, history, initial[lanes[i]])
                    live -= leaving
                    if live == 0:
                        return
                # accumulate_sample and accumulate_distance_error
                for i in range(BLOCK):
                    error_x = w[ERROR_X, i]
                    error_y = w[ERROR_Y, i]
                    error_theta = w[ERROR_THETA, i]
                    cos_theta = w[COS, i]
                    sin_theta = w[SIN, i]
                    along = error_x * cos_theta + error_y * sin_theta
                    lateral = -error_x * sin_theta + error_y * cos_theta
                    w[SUMS + 0, i] += error_x * error_x
                    w[SUMS + 1, i] += error_y * error_y
                    w[SUMS + 2, i] += error_theta * error_theta
                    w[SUMS + 3, i] += along * along
                    w[SUMS + 4, i] += lateral * lateral
                    distance = w[SEEN_D, i]
                    previous = w[SUMS + S_PREVIOUS_DISTANCE, i]
                    changes = w[SUMS + S_SIGN_CHANGES, i]
                    changed = distance != 0.0 and distance * previous < 0.0
                    w[SUMS + S_SIGN_CHANGES, i] = changes + 1.0 if changed else changes
                    w[SUMS + S_PREVIOUS_DISTANCE, i] = (distance if distance != 0.0
                                                        else previous)
                if k == n_steps:
                    break
            if j == 0:  # pid_pair_step's first sample: e_{-1} = e_0, D_{-1} = 0
                for i in range(BLOCK):
                    w[PREVIOUS_D, i] = w[SEEN_D, i]
                    w[PREVIOUS_THETA, i] = w[SEEN_THETA, i]
            later = j > 0
            # pid_pair_step, limit_torque and accumulate_torques
            if plain_pid:
                for i in range(BLOCK):
                    distance = w[SEEN_D, i]
                    azimuth = w[SEEN_THETA, i]
                    derivative_v = divide(w[KD1, i] * (distance - w[PREVIOUS_D, i]), h,
                                          inverse_denominator)
                    derivative_theta = divide(w[KD2, i] * (azimuth - w[PREVIOUS_THETA, i]), h,
                                              inverse_denominator)
                    integral_v = w[INTEGRAL_V, i] + distance * h
                    integral_theta = w[INTEGRAL_THETA, i] + azimuth * h
                    u_v = w[KP1, i] * distance + w[KI1, i] * integral_v + derivative_v
                    u_theta = w[KP2, i] * azimuth + w[KI2, i] * integral_theta + derivative_theta
                    tau_right = u_v + u_theta
                    tau_left = u_v - u_theta
                    w[INTEGRAL_V, i] = integral_v
                    w[INTEGRAL_THETA, i] = integral_theta
                    w[PREVIOUS_D, i] = distance
                    w[PREVIOUS_THETA, i] = azimuth
                    w[DERIVATIVE_V, i] = derivative_v
                    w[DERIVATIVE_THETA, i] = derivative_theta
                    if later:  # accumulate_torques; S_APPLIED is written by _write_lane
                        delta_right = tau_right - w[TAU_RIGHT, i]
                        delta_left = tau_left - w[TAU_LEFT, i]
                        w[SUMS + S_SMOOTH, i] += (delta_right * delta_right
                                                  + delta_left * delta_left)
                        w[SUMS + S_VARIATION, i] += abs(delta_right) + abs(delta_left)
                    w[SUMS + S_EFFORT, i] += tau_right * tau_right + tau_left * tau_left
                    peak = max(abs(tau_right), abs(tau_left))
                    largest = w[SUMS + S_PEAK, i]
                    w[SUMS + S_PEAK, i] = peak if peak > largest else largest
                    w[TAU_RIGHT, i] = tau_right
                    w[TAU_LEFT, i] = tau_left
            else:
                # the PID loops' u_v and u_theta; the controller's clamp and anti-windup (a loop
                # per strategy); the plant's limit and accumulate_torques
                for i in range(BLOCK):
                    distance = w[SEEN_D, i]
                    azimuth = w[SEEN_THETA, i]
                    numerator_v = w[KD1, i] * (distance - w[PREVIOUS_D, i])
                    numerator_theta = w[KD2, i] * (azimuth - w[PREVIOUS_THETA, i])
                    if filtered:
                        numerator_v = filter_time_constant * w[DERIVATIVE_V, i] + numerator_v
                        numerator_theta = (filter_time_constant * w[DERIVATIVE_THETA, i]
                                           + numerator_theta)
                    derivative_v = divide(numerator_v, denominator, inverse_denominator)
                    derivative_theta = divide(numerator_theta, denominator, inverse_denominator)
                    integral_v = w[INTEGRAL_V, i] + distance * h
                    integral_theta = w[INTEGRAL_THETA, i] + azimuth * h
                    w[U_V, i] = w[KP1, i] * distance + w[KI1, i] * integral_v + derivative_v
                    w[U_THETA, i] = (w[KP2, i] * azimuth + w[KI2, i] * integral_theta
                                     + derivative_theta)
                    w[HELD_V, i] = w[INTEGRAL_V, i]
                    w[HELD_THETA, i] = w[INTEGRAL_THETA, i]
                    w[INTEGRAL_V, i] = integral_v
                    w[INTEGRAL_THETA, i] = integral_theta
                    w[PREVIOUS_D, i] = distance
                    w[PREVIOUS_THETA, i] = azimuth
                    w[DERIVATIVE_V, i] = derivative_v
                    w[DERIVATIVE_THETA, i] = derivative_theta
                if not limit > 0.0:
                    for i in range(BLOCK):
                        w[RIGHT_NEW, i] = w[U_V, i] + w[U_THETA, i]
                        w[LEFT_NEW, i] = w[U_V, i] - w[U_THETA, i]
                elif conditional:
                    for i in range(BLOCK):
                        u_v = w[U_V, i]
                        u_theta = w[U_THETA, i]
                        distance = w[PREVIOUS_D, i]
                        azimuth = w[PREVIOUS_THETA, i]
                        tau_right = u_v + u_theta
                        tau_left = u_v - u_theta
                        delta_right = _clip(tau_right, limit) - tau_right
                        delta_left = _clip(tau_left, limit) - tau_left
                        hold_v = delta_right + delta_left != 0.0 and distance * u_v > 0.0
                        hold_theta = delta_right - delta_left != 0.0 and azimuth * u_theta > 0.0
                        integral_v = w[HELD_V, i] if hold_v else w[INTEGRAL_V, i]
                        integral_theta = w[HELD_THETA, i] if hold_theta else w[INTEGRAL_THETA, i]
                        # unchanged integrals give the unchanged u and clamp: no branch needed
                        u_v = w[KP1, i] * distance + w[KI1, i] * integral_v + w[DERIVATIVE_V, i]
                        u_theta = (w[KP2, i] * azimuth + w[KI2, i] * integral_theta
                                   + w[DERIVATIVE_THETA, i])
                        w[INTEGRAL_V, i] = integral_v
                        w[INTEGRAL_THETA, i] = integral_theta
                        w[RIGHT_NEW, i] = _clip(u_v + u_theta, limit)
                        w[LEFT_NEW, i] = _clip(u_v - u_theta, limit)
                elif back:
                    for i in range(BLOCK):
                        tau_right = w[U_V, i] + w[U_THETA, i]
                        tau_left = w[U_V, i] - w[U_THETA, i]
                        right = _clip(tau_right, limit)
                        left = _clip(tau_left, limit)
                        delta_right = right - tau_right
                        delta_left = left - tau_left
                        # I += h (u_sat - u) / (ki Tt), u_sat - u = (dR + dL) / 2 or (dR - dL) / 2
                        w[INTEGRAL_V, i] += w[BACK_V, i] * ((delta_right + delta_left) / 2.0)
                        w[INTEGRAL_THETA, i] += (w[BACK_THETA, i]
                                                 * ((delta_right - delta_left) / 2.0))
                        w[RIGHT_NEW, i] = right
                        w[LEFT_NEW, i] = left
                else:
                    for i in range(BLOCK):
                        w[RIGHT_NEW, i] = _clip(w[U_V, i] + w[U_THETA, i], limit)
                        w[LEFT_NEW, i] = _clip(w[U_V, i] - w[U_THETA, i], limit)
                for i in range(BLOCK):
                    tau_right = w[RIGHT_NEW, i]
                    tau_left = w[LEFT_NEW, i]
                    if clip_plant:
                        tau_right = _clip(tau_right, plant_limit)
                        tau_left = _clip(tau_left, plant_limit)
                    if later:
                        delta_right = tau_right - w[TAU_RIGHT, i]
                        delta_left = tau_left - w[TAU_LEFT, i]
                        w[SUMS + S_SMOOTH, i] += (delta_right * delta_right
                                                  + delta_left * delta_left)
                        w[SUMS + S_VARIATION, i] += abs(delta_right) + abs(delta_left)
                    w[SUMS + S_EFFORT, i] += tau_right * tau_right + tau_left * tau_left
                    peak = max(abs(tau_right), abs(tau_left))
                    largest = w[SUMS + S_PEAK, i]
                    w[SUMS + S_PEAK, i] = peak if peak > largest else largest
                    if saturated_at > 0.0 and peak >= saturated_at:
                        w[SUMS + S_SATURATED, i] += 1.0
                    w[TAU_RIGHT, i] = tau_right
                    w[TAU_LEFT, i] = tau_left
            # rk4_step with the held torques, a stage per loop (short loops of independent
            # lanes keep the pipelines full); ACC sums k1 + 2 k2 + 2 k3 + k4 in its order. The
            # sin and cos of a stage's angle, within NEAR of theta, are theta's turned.
            far = 0
            if ideal:
                for i in range(BLOCK):
                    k1 = _derivative_ideal(w[SIN, i], w[COS, i], w[OMEGA_RIGHT, i],
                                           w[OMEGA_LEFT, i], w[TAU_RIGHT, i], w[TAU_LEFT, i],
                                           _lane_model(w, i))
                    far += _first_stage(w, i, k1, half_h)
            else:
                for i in range(BLOCK):
                    k1 = _derivative(w[SIN, i], w[COS, i], w[OMEGA_RIGHT, i], w[OMEGA_LEFT, i],
                                     w[TAU_RIGHT, i], w[TAU_LEFT, i], _lane_model(w, i))
                    far += _first_stage(w, i, k1, half_h)
            for stage in range(3):
                weight = half_h if stage == 0 else h
                factor = 1.0 if stage == 2 else 2.0
                for i in range(BLOCK):
                    w[SIN_STAGE, i], w[COS_STAGE, i] = turn(w[SIN, i], w[COS, i],
                                                            w[THETA_STAGE, i] - w[THETA, i])
                if far > 0:  # rare: the lanes beyond NEAR call sincos (lane by lane, so a
                    for i in range(BLOCK):  # lane's result never depends on its neighbours)
                        theta = w[THETA_STAGE, i]
                        sin_far, cos_far = sincos(theta)
                        near = abs(theta - w[THETA, i]) <= NEAR
                        w[SIN_STAGE, i] = w[SIN_STAGE, i] if near else sin_far
                        w[COS_STAGE, i] = w[COS_STAGE, i] if near else cos_far
                        size = 0.0 if near else abs(theta)
                        w[LARGEST, i] = size if size > w[LARGEST, i] else w[LARGEST, i]
                far = 0
                if ideal:
                    for i in range(BLOCK):
                        kn = _derivative_ideal(w[SIN_STAGE, i], w[COS_STAGE, i],
                                               w[RIGHT_STAGE, i], w[LEFT_STAGE, i],
                                               w[TAU_RIGHT, i], w[TAU_LEFT, i],
                                               _lane_model(w, i))
                        far += _next_stage(w, i, kn, factor, weight)
                else:
                    for i in range(BLOCK):
                        kn = _derivative(w[SIN_STAGE, i], w[COS_STAGE, i], w[RIGHT_STAGE, i],
                                         w[LEFT_STAGE, i], w[TAU_RIGHT, i], w[TAU_LEFT, i],
                                         _lane_model(w, i))
                        far += _next_stage(w, i, kn, factor, weight)
            for i in range(BLOCK):
                for f in range(5):
                    w[_STATE_ROWS[f], i] += sixth_h * w[ACC + f, i]
    for i in range(real):
        if w[ALIVE, i] != 0.0:
            s, c = pair_scenario[start + i], pair_candidate[start + i]
            diverged_index[s, c] = -1
            _write_lane(w, i, sums[s, c], n_steps, substeps)


# Two functions, not one jitted twice: numba's cache keys an entry by name, line and
# signature, not by the parallel flag (see core.episode).
@njit(cache=True, error_model='numpy')
def _blocks_serial(gains, pair_scenario, pair_candidate, block_start, block_size, ref, noise,
                   initial, params, settings, modes, delays, sensing, tau_max, saturation_limit,
                   h, substeps, n_steps, sums, diverged_index, rerun):
    for block in range(block_start.shape[0]):
        _block(block, gains, pair_scenario, pair_candidate, block_start, block_size, ref, noise,
               initial, params, settings, modes, delays, sensing, tau_max, saturation_limit, h,
               substeps, n_steps, sums, diverged_index, rerun)


@njit(cache=True, error_model='numpy', parallel=True)
def _blocks_parallel(gains, pair_scenario, pair_candidate, block_start, block_size, ref,
                     noise, initial, params, settings, modes, delays, sensing, tau_max,
                     saturation_limit, h, substeps, n_steps, sums, diverged_index, rerun):
    for block in prange(block_start.shape[0]):
        _block(block, gains, pair_scenario, pair_candidate, block_start, block_size, ref, noise,
               initial, params, settings, modes, delays, sensing, tau_max, saturation_limit, h,
               substeps, n_steps, sums, diverged_index, rerun)


class FastRunner:
    """
    Precomputes the inputs of several scenarios; runs batches of gains on all of them at once.

    ``run(gains)`` returns every key of ``finalize`` (the MSEs, the effort metrics, ``cost``,
    ``diverged``, ``t_diverged``) as an (N, S) array whose column ``s`` is
    ``EpisodeRunner(scenarios[s]).run(gains).metrics`` within 1e-9 relative on
    well-conditioned episodes, with the same divergence everywhere (see the module docstring).
    """

    def __init__(self, scenarios: Scenario | list[Scenario]) -> None:
        """Take one scenario or a list sharing ``dt``, ``substeps`` and ``t_end``."""
        if isinstance(scenarios, Scenario):
            scenarios = [scenarios]
        self.scenarios = list(scenarios)
        if not self.scenarios:
            raise ValueError('FastRunner needs at least one scenario')
        first = self.scenarios[0]
        for other in self.scenarios[1:]:
            if (other.sampling.dt != first.sampling.dt
                    or other.sampling.substeps != first.sampling.substeps
                    or other.n_steps != first.n_steps):
                raise ValueError('the scenarios of one FastRunner must share sampling.dt, '
                                 'sampling.substeps and trajectory.t_end')
        # the plain kernel's inputs, and the plain kernel for the rare reruns
        self.runners = [EpisodeRunner(s) for s in self.scenarios]
        self.ref = np.ascontiguousarray(np.stack([np.stack([r.ref_x, r.ref_y, r.ref_theta])
                                                  for r in self.runners]))
        self.noise = np.ascontiguousarray(np.stack([r.noise for r in self.runners]))
        self.initial = np.ascontiguousarray(np.stack([r.initial for r in self.runners]))
        self.params = np.ascontiguousarray(np.stack([r.params for r in self.runners]))
        self.settings = np.ascontiguousarray(np.stack([r.settings for r in self.runners]))
        self.modes = np.array([r.mode for r in self.runners], dtype=np.int64)
        self.delays = np.array([s.delay_steps for s in self.scenarios], dtype=np.int64)
        self.sensing = np.array([s.sensing.active for s in self.scenarios], dtype=np.bool_)
        self.tau_max = np.array([s.robot.tau_max for s in self.scenarios])
        self.saturation_limit = np.array([s.saturation_limit for s in self.scenarios])
        # wrap's exactness needs |theta_d - theta| < 1e15: a reference beyond 1e12 rad is run
        # by the plain kernel alone
        self.plain_only = np.abs(self.ref[:, 2, :]).max(axis=1) >= 1e12
        # the scenarios a block may mix: same distance error, sensing, delay, controller
        # clamp, anti-windup, filter and plant limit, and whether k = 1 and c = 0 (the
        # block's loops take these as scalars)
        groups: dict[tuple, list[int]] = {}
        for s in range(len(self.scenarios)):
            key = (int(self.modes[s]), bool(self.sensing[s]), int(self.delays[s]),
                   float(self.settings[s, C_LIMIT]), float(self.settings[s, C_STRATEGY]),
                   float(self.settings[s, C_FILTER]), float(self.tau_max[s]),
                   float(self.saturation_limit[s]),
                   bool(self.params[s, P_K] == 1.0 and self.params[s, P_C] == 0.0))
            groups.setdefault(key, []).append(s)
        self.groups = list(groups.values())
        finalize_groups: dict[tuple, list[int]] = {}
        for s, scenario in enumerate(self.scenarios):
            finalize_groups.setdefault((scenario.sampling.dt, scenario.trajectory.t_end,
                                        scenario.cost.effort_weight,
                                        scenario.cost.smoothness_weight), []).append(s)
        self.finalize_groups = [(np.array(members), key)
                                for key, members in finalize_groups.items()]

    def _layout(self, n: int) -> tuple[np.ndarray, ...]:
        """Return the (scenario, candidate) pairs, scenario-major by group, and their blocks."""
        pair_scenario, starts, sizes = [], [], []
        for group in self.groups:
            first = len(pair_scenario) * n
            count = len(group) * n
            pair_scenario.extend(group)
            starts.extend(range(first, first + count, BLOCK))
            sizes.extend(min(BLOCK, first + count - start)
                         for start in range(first, first + count, BLOCK))
        return (np.repeat(np.array(pair_scenario, dtype=np.int64), n),
                np.tile(np.arange(n, dtype=np.int64), len(pair_scenario)),
                np.array(starts, dtype=np.int64), np.array(sizes, dtype=np.int64))

    def run(self, gains, parallel: bool = True) -> dict[str, np.ndarray]:
        """Run every row of ``gains`` (N, 6) on every scenario: ``finalize``'s keys, (N, S)."""
        gains = np.ascontiguousarray(np.atleast_2d(np.asarray(gains, dtype=float)))
        if gains.ndim != 2 or gains.shape[1] != len(GAIN_NAMES) or gains.shape[0] == 0:
            raise ValueError(f'gains must have shape (N, 6), N >= 1, got {gains.shape}')
        n = gains.shape[0]
        n_scenarios = len(self.scenarios)
        first = self.scenarios[0]
        sums = np.zeros((n_scenarios, n, SUM_SIZE))
        diverged_index = np.full((n_scenarios, n), -1, dtype=np.int64)
        rerun = np.zeros((n_scenarios, n), dtype=np.bool_)
        kernel = _blocks_parallel if parallel else _blocks_serial
        kernel(gains, *self._layout(n), self.ref, self.noise, self.initial, self.params,
               self.settings, self.modes, self.delays, self.sensing, self.tau_max,
               self.saturation_limit, first.control_dt, first.sampling.substeps, first.n_steps,
               sums, diverged_index, rerun)
        rerun[self.plain_only, :] = True
        out: dict[str, np.ndarray] = {}
        for members, (dt, t_end, effort, smoothness) in self.finalize_groups:
            # one finalize call per group of scenarios that share its arguments
            metrics = finalize(sums[members].reshape(-1, SUM_SIZE),
                               diverged_index[members].reshape(-1), first.n_steps + 1, dt,
                               t_end, effort, smoothness)
            for key, values in metrics.items():
                if key not in out:
                    out[key] = np.empty((n, n_scenarios), dtype=values.dtype)
                out[key][:, members] = values.reshape(len(members), n).T
        for s in np.flatnonzero(rerun.any(axis=1)):
            again = np.flatnonzero(rerun[s])
            plain = self.runners[s].run(gains[again]).metrics
            for key in out:
                out[key][again, s] = plain[key]
        return out


def run_batch(scenarios: Scenario | list[Scenario], gains,
              parallel: bool = True) -> dict[str, np.ndarray]:
    """Run ``FastRunner(scenarios).run(gains, parallel)``."""
    return FastRunner(scenarios).run(gains, parallel=parallel)
