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
The stages of one control step of the SIMD episode kernel (``core.fast_episode``).

A block of ``BLOCK`` lanes keeps each lane's state, PID memory, gains, robot constants,
reference, noise and metric sums as the rows of one ``(ROWS, BLOCK)`` array ``w`` (the row
names below), and each stage here is a loop of fixed trip count ``BLOCK`` over the lanes,
which LLVM turns into SIMD code: the noise fill, the true errors and the delay line, the errors
the controller sees, the divergence check, the sample sums (with the cross-track error and the
outcome's settled sums), the PID loops and the clamp per anti-windup strategy, the plant's
limit and the torque sums, the RK4 stages; the reference fills and the line of sight are in
``core.fast_converge``. The stages are inlined into ``fast_episode._block`` at numba's IR
level (``inline='always'``): no call, no reference counting, one loop nest for LLVM, as when
they were written in one body. ``BlockInputs`` is the kernel's inputs and outputs, one
structure passed whole.
"""

from __future__ import annotations

from collections import namedtuple
import math

from diffdrive_pid.core.control import (AW_BACK_CALCULATION, AW_CONDITIONAL, back_calculation_gain,
                                        C_FILTER, C_LIMIT, C_STRATEGY, C_TRACKING, MODE_ALONG,
                                        MODE_UNSIGNED)
from diffdrive_pid.core.fast_math import (clip, distance_error, divide, NEAR, quotient, sincos,
                                          SINCOS_LIMIT, turn, wrap)
from diffdrive_pid.core.metrics import (DIVERGENCE_DISTANCE, S_APPLIED, S_CROSS_MAX,
                                        S_CROSS_SQUARED, S_EFFORT, S_PEAK, S_PREVIOUS_DISTANCE,
                                        S_PREVIOUS_LEFT, S_PREVIOUS_RIGHT, S_SATURATED,
                                        S_SETTLED_DISTANCE, S_SETTLED_SATURATED, S_SETTLED_STEPS,
                                        S_SIGN_CHANGES, S_SMOOTH, S_VARIATION, SUM_SIZE)
from diffdrive_pid.core.model import P_C, P_C0, P_K, P_L, P_M11, P_M12, P_R
from diffdrive_pid.core.numba_cache import jit_all
from numba import carray, njit, types
from numba.extending import intrinsic

BLOCK = 64  # lanes per block: a compile-time trip count, so each stage loop is vectorised
# Rows of a block's work array: state, PID memory, gains, scratch of one step, sums, flags;
# the reference of now (``*_D``, with its heading's sin and cos) and the one the controller
# compares its pose with (``*_R``: step ``max(j - delay, 0)`` under ``reference_time``).
(X, Y, THETA, OMEGA_RIGHT, OMEGA_LEFT,
 INTEGRAL_V, INTEGRAL_THETA, PREVIOUS_D, PREVIOUS_THETA, DERIVATIVE_V, DERIVATIVE_THETA,
 KP1, KI1, KD1, KP2, KI2, KD2, BACK_V, BACK_THETA,
 COS, SIN, ERROR_X, ERROR_Y, ERROR_THETA, SEEN_D, SEEN_THETA, TAU_RIGHT, TAU_LEFT,
 LARGEST, ALIVE, LEAVING, THETA_STAGE, RIGHT_STAGE, LEFT_STAGE, SIN_STAGE, COS_STAGE,
 U_V, U_THETA, HELD_V, HELD_THETA, RIGHT_NEW, LEFT_NEW,
 X_D, Y_D, THETA_D, SIN_D, COS_D, X_R, Y_R, THETA_R, SIN_R, COS_R,
 NOISE_X, NOISE_Y, NOISE_THETA, K_LAT) = range(56)
ACC = 56  # rows ACC + 0..4: the RK4 sum of the stages' derivatives
MODEL = 61  # rows MODEL + 0..9: the lane's robot constants (derivative's model)
SUMS = 71  # rows SUMS + S_* hold metrics.SUM_SIZE's accumulators
ROWS = SUMS + SUM_SIZE
_GAIN_ROWS = (KP1, KI1, KD1, KP2, KI2, KD2)
_STATE_ROWS = (X, Y, THETA, OMEGA_RIGHT, OMEGA_LEFT)
_DIVERGENCE_SQUARED = DIVERGENCE_DISTANCE * DIVERGENCE_DISTANCE
# The kernel's arrays (and three scalars), one structure: per scenario s the reference ref[s]
# (5, steps: x, y, theta and theta's sin and cos), noise[s] (steps, 3), start state, robot and
# controller packing, distance-error mode, delay, sensing switch, plant limit, saturation
# threshold, reference_time compensation and settle indices (sample, control step); the gains
# (N, 6 or 7: columns 0-5 are read) and the k_lat of every pair lateral_gains[s, c]; the
# (scenario, candidate) pairs and the blocks' first pair and size; the outputs sums[s, c],
# diverged_index[s, c] and rerun[s, c].
BlockInputs = namedtuple('BlockInputs', (
    'gains', 'pair_scenario', 'pair_candidate', 'block_start', 'block_size', 'ref', 'noise',
    'initial', 'params', 'settings', 'modes', 'delays', 'sensing', 'tau_max', 'saturation_limit',
    'compensate', 'settle', 'lateral_gains', 'h', 'substeps', 'n_steps', 'sums',
    'diverged_index', 'rerun'))
jit_all()  # numba now: the kernels below are made at import (intrinsics)


@intrinsic
def _data_pointer(typingctx, array):
    """Return the pointer to a C-contiguous array's first element."""
    if not isinstance(array, types.Array) or array.layout != 'C':
        return None
    signature = types.CPointer(array.dtype)(array)

    def codegen(context, builder, sig, args):
        return context.make_array(sig.args[0])(context, builder, args[0]).data
    return signature, codegen


@njit(error_model='numpy', inline='always')
def borrowed(array):
    """
    Return a view of the C-contiguous ``array`` that holds no reference to it.

    Numba counts references to an array passed to an inlined function, an atomic operation
    per stage and control step that LLVM cannot remove; a view made by ``carray`` has no
    memory owner, so its counts compile to nothing. The caller keeps ``array`` alive (uses it
    after the last use of the view).
    """
    return carray(_data_pointer(array), array.shape)


@njit(error_model='numpy')
def keep_alive(*arrays):
    """Do nothing: a use of ``arrays`` that keeps them alive to here (see ``borrowed``)."""


@njit(cache=True, error_model='numpy')
def derivative(sin_theta, cos_theta, omega_right, omega_left, tau_right, tau_left, model):
    """Return ``model.state_derivative`` given ``sin(theta)``, ``cos(theta)``: its operations."""
    radius, two_l, inverse_two_l, k, c, c0, m11, m12, det, inverse_det = model
    v = radius * (omega_right + omega_left) / 2.0
    theta_dot = quotient(radius * (omega_right - omega_left), two_l, inverse_two_l)
    rhs_right = k * tau_right - (c * omega_right + c0 * theta_dot * omega_left)
    rhs_left = k * tau_left - (-c0 * theta_dot * omega_right + c * omega_left)
    return (v * cos_theta, v * sin_theta, theta_dot,
            quotient(m11 * rhs_right - m12 * rhs_left, det, inverse_det),
            quotient(m11 * rhs_left - m12 * rhs_right, det, inverse_det))


@njit(cache=True, error_model='numpy')
def derivative_ideal(sin_theta, cos_theta, omega_right, omega_left, tau_right, tau_left,
                     model):
    """Return ``derivative`` for ``k = 1``, ``c = 0`` without those terms (finite: the same)."""
    radius, two_l, inverse_two_l, _, _, c0, m11, m12, det, inverse_det = model
    v = radius * (omega_right + omega_left) / 2.0
    theta_dot = quotient(radius * (omega_right - omega_left), two_l, inverse_two_l)
    rhs_right = tau_right - c0 * theta_dot * omega_left
    rhs_left = tau_left - -c0 * theta_dot * omega_right
    return (v * cos_theta, v * sin_theta, theta_dot,
            quotient(m11 * rhs_right - m12 * rhs_left, det, inverse_det),
            quotient(m11 * rhs_left - m12 * rhs_right, det, inverse_det))


@njit(cache=True, error_model='numpy')
def write_lane(w, i, out_sums, k, substeps, settle_step):
    """Copy lane ``i``'s sums into ``out_sums`` as ``_episode`` leaves them at sample ``k``."""
    for f in range(SUM_SIZE):
        out_sums[f] = w[SUMS + f, i]
    out_sums[S_APPLIED] = float(k * substeps)
    out_sums[S_SETTLED_STEPS] = float(max(0, k * substeps - settle_step))  # from settle_step
    out_sums[S_PREVIOUS_RIGHT] = w[TAU_RIGHT, i]
    out_sums[S_PREVIOUS_LEFT] = w[TAU_LEFT, i]


@njit(cache=True, error_model='numpy')
def retire(w, i, history, start_pose):
    """Let lane ``i`` coast from the start pose with zero gains: finite values, no more work."""
    w[ALIVE, i] = 0.0
    for f in range(6):
        w[_GAIN_ROWS[f], i] = 0.0
    w[K_LAT, i] = 0.0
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
def lane_model(w, i):
    """Return lane ``i``'s robot constants, the tuple ``derivative`` takes."""
    return (w[MODEL, i], w[MODEL + 1, i], w[MODEL + 2, i], w[MODEL + 3, i], w[MODEL + 4, i],
            w[MODEL + 5, i], w[MODEL + 6, i], w[MODEL + 7, i], w[MODEL + 8, i], w[MODEL + 9, i])


@njit(cache=True, error_model='numpy')
def first_stage(w, i, k1, weight):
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
def next_stage(w, i, kn, factor, weight):
    """Add ``factor kn`` to lane ``i``'s RK4 sum, set its next stage; return 1 beyond ``NEAR``."""
    for f in range(5):
        w[ACC + f, i] = w[ACC + f, i] + factor * kn[f]
    theta = w[THETA, i]
    theta_stage = theta + weight * kn[2]
    w[THETA_STAGE, i] = theta_stage
    w[RIGHT_STAGE, i] = w[OMEGA_RIGHT, i] + weight * kn[3]
    w[LEFT_STAGE, i] = w[OMEGA_LEFT, i] + weight * kn[4]
    return 0 if abs(theta_stage - theta) <= NEAR else 1


@njit(error_model='numpy', inline='always')
def block_switches(inputs, scenario):
    """
    Return what the block's lanes share, from its first ``scenario`` (``FastRunner`` groups).

    ``(along_mode, signed, delay, sensed, plant_limit, saturated_at, limit, conditional, back,
    filter_time_constant, filtered, plain_pid, clip_plant, denominator, inverse_denominator,
    ideal, compensate, settle_sample, settle_step)``.
    """
    mode = inputs.modes[scenario]
    plant_limit = inputs.tau_max[scenario]
    saturated_at = inputs.saturation_limit[scenario]
    limit = inputs.settings[scenario, C_LIMIT]
    strategy = inputs.settings[scenario, C_STRATEGY]
    filter_time_constant = inputs.settings[scenario, C_FILTER]
    filtered = filter_time_constant > 0.0
    plain_pid = not (limit > 0.0 or plant_limit > 0.0 or saturated_at > 0.0 or filtered)
    # a plant limit at or above the controller's clamp changes nothing: skip it
    clip_plant = plant_limit > 0.0 and not 0.0 < limit <= plant_limit
    denominator = filter_time_constant + inputs.h if filtered else inputs.h
    ideal = (inputs.params[scenario, P_K] == 1.0
             and inputs.params[scenario, P_C] == 0.0)  # k = 1, c = 0
    return (mode == MODE_ALONG, mode != MODE_UNSIGNED, inputs.delays[scenario],
            inputs.sensing[scenario], plant_limit, saturated_at, limit,
            limit > 0.0 and strategy == AW_CONDITIONAL,
            limit > 0.0 and strategy == AW_BACK_CALCULATION, filter_time_constant, filtered,
            plain_pid, clip_plant, denominator, 1.0 / denominator, ideal,
            inputs.compensate[scenario], inputs.settle[scenario, 0], inputs.settle[scenario, 1])


@njit(error_model='numpy', inline='always')
def start_lanes(w, inputs, lanes, start, real):
    """
    Put each lane's gains, back-calculation gains, start state and robot constants in ``w``.

    Returns whether any lane has a line of sight (``k_lat > 0``).
    """
    h = inputs.h
    lateral = False
    for i in range(BLOCK):
        s = lanes[i]
        c = inputs.pair_candidate[start + min(i, real - 1)]
        g = inputs.gains[c]
        for f in range(6):
            w[_GAIN_ROWS[f], i] = g[f]
        k_lat = inputs.lateral_gains[s, c]
        w[K_LAT, i] = k_lat
        lateral = lateral or k_lat > 0.0
        tracking = inputs.settings[s, C_TRACKING]
        w[BACK_V, i] = back_calculation_gain(g[0], g[1], g[2], tracking, h)
        w[BACK_THETA, i] = back_calculation_gain(g[3], g[4], g[5], tracking, h)
        for f in range(5):
            w[_STATE_ROWS[f], i] = inputs.initial[s, f]
        p = inputs.params[s]
        m11, m12 = p[P_M11], p[P_M12]
        det = m11 * m11 - m12 * m12
        model = (p[P_R], 2.0 * p[P_L], 1.0 / (2.0 * p[P_L]), p[P_K], p[P_C], p[P_C0], m11, m12,
                 det, 1.0 / det)
        for f in range(10):
            w[MODEL + f, i] = model[f]
        w[ALIVE, i] = 1.0
    return lateral


@njit(error_model='numpy', inline='always')
def fill_noise(w, noise, lanes, scenario, uniform, j):
    """Put each lane's sensing noise of step ``j`` in ``w``."""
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


@njit(error_model='numpy', inline='always')
def true_errors(w):
    """``tracking_errors``' ``e_x, e_y, e_theta`` of the true pose, and its sin and cos."""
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


@njit(error_model='numpy', inline='always')
def true_errors_into_delay_line(w, history, slot):
    """``true_errors``, the pose (and its sin and cos) entering row ``slot`` of the delay line."""
    true_errors(w)
    for i in range(BLOCK):
        history[slot, 0, i] = w[X, i]
        history[slot, 1, i] = w[Y, i]
        history[slot, 2, i] = w[THETA, i]
        history[slot, 3, i] = w[SIN, i]
        history[slot, 4, i] = w[COS, i]


@njit(error_model='numpy', inline='always')
def exact_seen_errors(w, along_mode, signed):
    """Without sensing the controller sees the true pose: its ``e_theta`` and ``e_d``."""
    if along_mode:
        for i in range(BLOCK):
            w[SEEN_THETA, i] = w[ERROR_THETA, i]
            w[SEEN_D, i] = w[ERROR_X, i] * w[COS, i] + w[ERROR_Y, i] * w[SIN, i]
    else:
        for i in range(BLOCK):
            error_x = w[ERROR_X, i]
            error_y = w[ERROR_Y, i]
            w[SEEN_THETA, i] = w[ERROR_THETA, i]
            w[SEEN_D, i] = distance_error(error_x, error_y,
                                          error_x * w[COS, i] + error_y * w[SIN, i], signed)


@njit(error_model='numpy', inline='always')
def sensed_errors(w, seen, along_mode, signed):
    """
    Put ``e_theta`` and ``e_d`` of the pose the controller sees in ``w``.

    That pose is the delay line's row ``seen`` (the true pose ``delay`` steps ago, with its
    sin and cos) plus this step's noise, against the controller's reference (the ``*_R``
    rows, ``fast_converge.fill_reference``). The sin and cos of the seen angle are the row's
    turned by the yaw noise; a lane with a noise beyond ``NEAR / 2`` calls ``sincos``, lane by
    lane.
    """
    if not signed:
        for i in range(BLOCK):
            theta = seen[2, i] + w[NOISE_THETA, i]
            size = abs(theta)  # no sincos, but wrap needs |theta| < 1e15
            w[LARGEST, i] = size if size > w[LARGEST, i] else w[LARGEST, i]
            error_x = w[X_R, i] - (seen[0, i] + w[NOISE_X, i])
            error_y = w[Y_R, i] - (seen[1, i] + w[NOISE_Y, i])
            w[SEEN_THETA, i] = wrap(w[THETA_R, i] - theta)
            w[SEEN_D, i] = math.sqrt(error_x * error_x + error_y * error_y)
    else:
        far = 0
        for i in range(BLOCK):
            noise_theta = w[NOISE_THETA, i]
            theta = seen[2, i] + noise_theta
            sin_theta, cos_theta = turn(seen[3, i], seen[4, i], theta - seen[2, i])
            error_x = w[X_R, i] - (seen[0, i] + w[NOISE_X, i])
            error_y = w[Y_R, i] - (seen[1, i] + w[NOISE_Y, i])
            w[SEEN_THETA, i] = wrap(w[THETA_R, i] - theta)
            w[SEEN_D, i] = error_x * cos_theta + error_y * sin_theta
            far += 0 if abs(noise_theta) <= NEAR / 2.0 else 1
        if far > 0:
            for i in range(BLOCK):
                theta = seen[2, i] + w[NOISE_THETA, i]
                sin_theta, cos_theta = sincos(theta)
                error_x = w[X_R, i] - (seen[0, i] + w[NOISE_X, i])
                error_y = w[Y_R, i] - (seen[1, i] + w[NOISE_Y, i])
                near = abs(w[NOISE_THETA, i]) <= NEAR / 2.0
                along = error_x * cos_theta + error_y * sin_theta
                w[SEEN_D, i] = w[SEEN_D, i] if near else along
                size = 0.0 if near else abs(theta)
                w[LARGEST, i] = size if size > w[LARGEST, i] else w[LARGEST, i]
        if not along_mode:
            for i in range(BLOCK):
                error_x = w[X_R, i] - (seen[0, i] + w[NOISE_X, i])
                error_y = w[Y_R, i] - (seen[1, i] + w[NOISE_Y, i])
                w[SEEN_D, i] = distance_error(error_x, error_y, w[SEEN_D, i], True)


@njit(error_model='numpy', inline='always')
def leaving_lanes(w):
    """``sample_diverged``, and the sincos range: mark the live lanes that leave now; count."""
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
    return leaving


@njit(error_model='numpy', inline='always')
def retire_leaving(w, history, inputs, lanes, start, real, k, settle_step):
    """Copy the leaving lanes' results out (at sample ``k``; a rerun past the sincos range)."""
    for i in range(BLOCK):
        if w[LEAVING, i] != 0.0:
            if i < real:
                pair = start + i
                s, c = inputs.pair_scenario[pair], inputs.pair_candidate[pair]
                if w[LARGEST, i] > SINCOS_LIMIT:
                    inputs.rerun[s, c] = True
                inputs.diverged_index[s, c] = k
                write_lane(w, i, inputs.sums[s, c], k, inputs.substeps, settle_step)
            retire(w, i, history, inputs.initial[lanes[i]])


@njit(error_model='numpy', inline='always')
def write_survivors(w, inputs, start, real, settle_step):
    """Copy the results of the lanes alive at the end (``real`` of them are pairs)."""
    for i in range(real):
        if w[ALIVE, i] != 0.0:
            s, c = inputs.pair_scenario[start + i], inputs.pair_candidate[start + i]
            inputs.diverged_index[s, c] = -1
            write_lane(w, i, inputs.sums[s, c], inputs.n_steps, inputs.substeps, settle_step)


@njit(error_model='numpy', inline='always')
def add_sample(w, settled):
    """``accumulate_sample`` (``settled``: ``k >= settle_sample``) and its distance error."""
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
        cross = -error_x * w[SIN_D, i] + error_y * w[COS_D, i]  # control.cross_track_error
        w[SUMS + S_CROSS_SQUARED, i] += cross * cross
        size = abs(cross)
        largest = w[SUMS + S_CROSS_MAX, i]
        w[SUMS + S_CROSS_MAX, i] = size if size > largest else largest
    if settled:
        for i in range(BLOCK):
            error_x = w[ERROR_X, i]
            error_y = w[ERROR_Y, i]
            distance = error_x * error_x + error_y * error_y
            largest = w[SUMS + S_SETTLED_DISTANCE, i]
            w[SUMS + S_SETTLED_DISTANCE, i] = distance if distance > largest else largest


@njit(error_model='numpy', inline='always')
def start_pid(w):
    """``pid_pair_step``'s first sample: ``e_{-1} = e_0`` (``D_{-1} = 0`` already)."""
    for i in range(BLOCK):
        w[PREVIOUS_D, i] = w[SEEN_D, i]
        w[PREVIOUS_THETA, i] = w[SEEN_THETA, i]


@njit(error_model='numpy', inline='always')
def pid_plain(w, h, inverse_h, later):
    """
    ``pid_pair_step`` without a clamp or filter, and ``accumulate_torques`` without a limit.

    ``later``: not the first step (the smoothness and variation sums start at the second).
    """
    for i in range(BLOCK):
        distance = w[SEEN_D, i]
        azimuth = w[SEEN_THETA, i]
        derivative_v = divide(w[KD1, i] * (distance - w[PREVIOUS_D, i]), h, inverse_h)
        derivative_theta = divide(w[KD2, i] * (azimuth - w[PREVIOUS_THETA, i]), h, inverse_h)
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
        if later:  # accumulate_torques; S_APPLIED is written by write_lane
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


@njit(error_model='numpy', inline='always')
def pid_outputs(w, h, filter_time_constant, filtered, denominator, inverse_denominator):
    """Put the PID loops' unsaturated ``u_v``, ``u_theta`` and the integrals before in ``w``."""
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


@njit(error_model='numpy', inline='always')
def mix_and_clamp(w, limit, conditional, back):
    """
    Mix, clamp at the controller's ``limit`` (0: none) with its anti-windup, a loop each.

    ``conditional``: conditional integration (an integral held when its loop is saturated and
    ``e u > 0``, then ``u`` again); ``back``: back-calculation. The torques go to ``*_NEW``.
    """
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
            delta_right = clip(tau_right, limit) - tau_right
            delta_left = clip(tau_left, limit) - tau_left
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
            w[RIGHT_NEW, i] = clip(u_v + u_theta, limit)
            w[LEFT_NEW, i] = clip(u_v - u_theta, limit)
    elif back:
        for i in range(BLOCK):
            tau_right = w[U_V, i] + w[U_THETA, i]
            tau_left = w[U_V, i] - w[U_THETA, i]
            right = clip(tau_right, limit)
            left = clip(tau_left, limit)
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
            w[RIGHT_NEW, i] = clip(w[U_V, i] + w[U_THETA, i], limit)
            w[LEFT_NEW, i] = clip(w[U_V, i] - w[U_THETA, i], limit)


@njit(error_model='numpy', inline='always')
def apply_torques(w, clip_plant, plant_limit, later, saturated_at, settled):
    """Apply the plant's limit (if ``clip_plant``) to ``*_NEW``; ``accumulate_torques``."""
    for i in range(BLOCK):
        tau_right = w[RIGHT_NEW, i]
        tau_left = w[LEFT_NEW, i]
        if clip_plant:
            tau_right = clip(tau_right, plant_limit)
            tau_left = clip(tau_left, plant_limit)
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
            if settled:
                w[SUMS + S_SETTLED_SATURATED, i] += 1.0
        w[TAU_RIGHT, i] = tau_right
        w[TAU_LEFT, i] = tau_left


@njit(error_model='numpy', inline='always')
def stage_angles(w, far):
    """
    Put the sin and cos of every lane's stage angle in ``w``: theta's turned (within ``NEAR``).

    ``far`` > 0: some lanes are beyond ``NEAR``; those call ``sincos`` (lane by lane, so a
    lane's result never depends on its neighbours).
    """
    for i in range(BLOCK):
        w[SIN_STAGE, i], w[COS_STAGE, i] = turn(w[SIN, i], w[COS, i],
                                                w[THETA_STAGE, i] - w[THETA, i])
    if far > 0:
        for i in range(BLOCK):
            theta = w[THETA_STAGE, i]
            sin_far, cos_far = sincos(theta)
            near = abs(theta - w[THETA, i]) <= NEAR
            w[SIN_STAGE, i] = w[SIN_STAGE, i] if near else sin_far
            w[COS_STAGE, i] = w[COS_STAGE, i] if near else cos_far
            size = 0.0 if near else abs(theta)
            w[LARGEST, i] = size if size > w[LARGEST, i] else w[LARGEST, i]


@njit(error_model='numpy', inline='always')
def rk4_lanes(w, ideal, h, half_h, sixth_h):
    """
    ``rk4_step`` of every lane with its held torques, a stage per loop.

    Short loops of independent lanes keep the pipelines full; ``ACC`` sums ``k1 + 2 k2 + 2 k3
    + k4`` in ``rk4_step``'s order. ``ideal``: ``k = 1``, ``c = 0`` (``derivative_ideal``).
    """
    far = 0
    if ideal:
        for i in range(BLOCK):
            k1 = derivative_ideal(w[SIN, i], w[COS, i], w[OMEGA_RIGHT, i], w[OMEGA_LEFT, i],
                                  w[TAU_RIGHT, i], w[TAU_LEFT, i], lane_model(w, i))
            far += first_stage(w, i, k1, half_h)
    else:
        for i in range(BLOCK):
            k1 = derivative(w[SIN, i], w[COS, i], w[OMEGA_RIGHT, i], w[OMEGA_LEFT, i],
                            w[TAU_RIGHT, i], w[TAU_LEFT, i], lane_model(w, i))
            far += first_stage(w, i, k1, half_h)
    for stage in range(3):
        weight = half_h if stage == 0 else h
        factor = 1.0 if stage == 2 else 2.0
        stage_angles(w, far)
        far = 0
        if ideal:
            for i in range(BLOCK):
                kn = derivative_ideal(w[SIN_STAGE, i], w[COS_STAGE, i], w[RIGHT_STAGE, i],
                                      w[LEFT_STAGE, i], w[TAU_RIGHT, i], w[TAU_LEFT, i],
                                      lane_model(w, i))
                far += next_stage(w, i, kn, factor, weight)
        else:
            for i in range(BLOCK):
                kn = derivative(w[SIN_STAGE, i], w[COS_STAGE, i], w[RIGHT_STAGE, i],
                                w[LEFT_STAGE, i], w[TAU_RIGHT, i], w[TAU_LEFT, i],
                                lane_model(w, i))
                far += next_stage(w, i, kn, factor, weight)
    for i in range(BLOCK):
        for f in range(5):
            w[_STATE_ROWS[f], i] += sixth_h * w[ACC + f, i]
