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
Tracking errors (eqs 10 and 11), the discrete PID pair, the torque mixing and its limit.

Errors: ``e_x = x_d - x``, ``e_y = y_d - y``, ``e_theta = wrap(theta_d - theta)`` into
(-pi, pi]; the distance error ``e_d`` by mode: ``along`` ``e_a`` (default), ``signed``
``sign(e_a) sqrt(e_x^2 + e_y^2)``, ``unsigned`` (eq 11 literally), with
``e_a = e_x cos theta + e_y sin theta``.

PID (per loop): integral ``I_k = I_{k-1} + e_k h`` (the current sample included), derivative
``D_k = (Tf D_{k-1} + kd (e_k - e_{k-1})) / (Tf + h)`` (``Tf = 0``: ``kd (e_k - e_{k-1}) / h``)
with ``e_{-1} = e_0`` and ``D_0 = 0``; ``u = kp e + ki I + D``. Loop 1 (``kp1, ki1, kd1``)
acts on ``e_d`` and gives ``u_v``; loop 2 (``kp2, ki2, kd2``) on ``e_theta`` and gives
``u_theta``. Mixing: ``tau_R = u_v + u_theta``, ``tau_L = u_v - u_theta``, each clamped to
``torque_limit`` (0: none). Anti-windup (control_toolbox's names and rules, MODEL.md):
``conditional_integration`` keeps ``I_{k-1}`` when the loop is saturated and ``e u > 0``;
``back_calculation`` adds ``h (u_sat - u) / (ki Tt)`` to the integral for the next sample.
``pid_pair_detail`` is this step with each loop's state (``LOOP_STATE_LABELS``: error, the terms
``P = kp e``, ``I = ki I_k``, ``D = D_k``, ``u = P + I + D``, the applied share of the clamped
torques and a saturated flag), for the controller node's PID state topics; the kernels call
``pid_pair_update``, the same step without the terms.

Converging to the path (MODEL.md): the cross-track error ``n = -e_x sin theta_d + e_y cos
theta_d`` (positive when the path lies to the robot's left); with the lateral gain ``k_lat`` >
0 the azimuth loop's error is ``wrap(theta_d + atan(k_lat n) - theta)`` (line of sight, a
look-ahead of ``1/k_lat``), the distance loop unchanged. ``k_lat`` is the seventh gain.
"""

from __future__ import annotations

import math

from diffdrive_pid.core.model import limit_torque
from diffdrive_pid.core.numba_cache import use_source_keyed_numba_cache
from diffdrive_pid.core.parameters import ControllerParams, DISTANCE_ERROR_MODES
from numba import njit
import numpy as np

# The controller's settings, ``ControllerParams``, and its two switches' names are defined in
# core.parameters (without numba): the codes below are their indices.
MODE_SIGNED, MODE_UNSIGNED, MODE_ALONG = range(3)
AW_NONE, AW_CONDITIONAL, AW_BACK_CALCULATION = range(3)
# Indices into the packed controller settings and into a pair's memory.
C_LIMIT, C_STRATEGY, C_TRACKING, C_FILTER = range(4)
# integral_d, integral_theta, previous_d, previous_theta, started, D_d, D_theta, and the
# back-calculation gains h / (ki Tt) of both loops (set at the first sample)
MEMORY_SIZE = 9
MEMORY_START = (0.0,) * MEMORY_SIZE  # pid_pair_update's memory before the first sample
GAIN_NAMES = ('kp1', 'ki1', 'kd1', 'kp2', 'ki2', 'kd2')  # the PID pair's
LATERAL_GAIN_NAME = 'k_lat'  # the seventh gain: controller.lateral_gain
ALL_GAIN_NAMES = GAIN_NAMES + (LATERAL_GAIN_NAME,)
ERROR_LABELS = ('ex', 'ey', 'etheta', 'ed')
# One loop's state for one sample, in the order of ``pid_pair_detail``'s per-loop tuples.
LOOP_STATE_LABELS = ('error', 'p', 'i', 'd', 'unclamped', 'applied', 'saturated')
use_source_keyed_numba_cache()  # before the first cached kernel below is made


def distance_error_mode(name: str) -> int:
    """Return the integer code the kernels take for a ``distance_error`` mode name."""
    return DISTANCE_ERROR_MODES.index(name)


@njit(cache=True, error_model='numpy')
def wrap_angle(angle: float) -> float:
    """Wrap an angle into (-pi, pi]."""
    wrapped = angle - 2.0 * math.pi * np.ceil((angle - math.pi) / (2.0 * math.pi))
    if not -math.pi < wrapped <= math.pi:  # rounding: one ulp out, or |angle| >~ 1e15
        wrapped = np.fmod(wrapped, 2.0 * math.pi)  # exact, in (-2 pi, 2 pi)
        if wrapped > math.pi:
            wrapped -= 2.0 * math.pi
        elif wrapped <= -math.pi:
            wrapped += 2.0 * math.pi
    return wrapped


@njit(cache=True, error_model='numpy')
def robot_frame_errors(error_x: float, error_y: float, theta: float) -> tuple[float, float]:
    """Position error in the robot frame: ``(along, lateral)``."""
    cos_theta = math.cos(theta)
    sin_theta = math.sin(theta)
    return (error_x * cos_theta + error_y * sin_theta,
            -error_x * sin_theta + error_y * cos_theta)


@njit(cache=True, error_model='numpy')
def tracking_errors(x, y, theta, x_d, y_d, theta_d, mode):
    """Eqs 10 and 11: ``(e_x, e_y, e_theta, e_d)`` for one robot and one reference pose."""
    error_x = x_d - x
    error_y = y_d - y
    error_theta = wrap_angle(theta_d - theta)
    if mode == MODE_UNSIGNED:
        distance_error = math.sqrt(error_x * error_x + error_y * error_y)
    else:
        along, _ = robot_frame_errors(error_x, error_y, theta)
        if mode == MODE_ALONG:
            distance_error = along
        else:
            distance_error = math.sqrt(error_x * error_x + error_y * error_y)
            if along < 0.0:
                distance_error = -distance_error
    return error_x, error_y, error_theta, distance_error


@njit(cache=True, error_model='numpy')
def cross_track_error(error_x: float, error_y: float, theta_d: float) -> float:
    """``n = -e_x sin theta_d + e_y cos theta_d``: the path to the robot's left is positive."""
    return -error_x * math.sin(theta_d) + error_y * math.cos(theta_d)


@njit(cache=True, error_model='numpy')
def controller_errors(x, y, theta, x_d, y_d, theta_d, lateral_gain, mode):
    """
    ``(e_theta, e_d)`` the PID pair acts on: eqs 10, 11 with the line of sight of ``k_lat``.

    With ``lateral_gain`` 0 these are ``tracking_errors``'; else ``e_theta = wrap(theta_d +
    atan(k_lat n) - theta)`` with ``n = cross_track_error``.
    """
    error_x, error_y, error_theta, distance_error = tracking_errors(
        x, y, theta, x_d, y_d, theta_d, mode)
    if lateral_gain > 0.0:
        cross = cross_track_error(error_x, error_y, theta_d)
        error_theta = wrap_angle(theta_d + math.atan(lateral_gain * cross) - theta)
    return error_theta, distance_error


@njit(cache=True, error_model='numpy')
def derivative_term(kd, error, previous_error, previous_derivative, h, filter_time_constant):
    """``D_k``: ``kd (e_k - e_{k-1}) / h``, or backward Euler of ``kd s / (Tf s + 1)``."""
    if filter_time_constant > 0.0:
        return ((filter_time_constant * previous_derivative + kd * (error - previous_error))
                / (filter_time_constant + h))
    return kd * (error - previous_error) / h


@njit(cache=True, error_model='numpy')
def tracking_time_constant(kp, ki, kd, given):
    """Back-calculation's ``Tt``: ``given`` if > 0, else ``sqrt(kd/ki)`` or ``kp/ki``."""
    if given > 0.0:
        return given
    if kd > 0.0:
        return math.sqrt(kd / ki)
    return kp / ki


@njit(cache=True, error_model='numpy')
def back_calculation_gain(kp, ki, kd, given_time_constant, h):
    """Return ``h / (ki Tt)``: the integral's correction per unit of ``u_sat - u`` (0: none)."""
    if ki <= 0.0:
        return 0.0
    time_constant = tracking_time_constant(kp, ki, kd, given_time_constant)
    if not time_constant > 0.0:
        return 0.0
    return h / (ki * time_constant)


@njit(cache=True, error_model='numpy')
def loop_terms(kp, ki, kd, error, held, previous, previous_derivative, h,
               filter_time_constant):
    """
    Return one loop's unclamped terms ``(P, I_k, I, D, u)`` for this sample.

    ``P = kp e``, the integral ``I_k = I_{k-1} + e h`` (``held`` is ``I_{k-1}``), ``I = ki
    I_k``, ``D`` from ``derivative_term`` and ``u = P + I + D`` (module docstring; MODEL.md,
    "Sampling, controller and integration").
    """
    derivative = derivative_term(kd, error, previous, previous_derivative, h,
                                 filter_time_constant)
    integral = held + error * h
    proportional = kp * error
    integral_term = ki * integral
    return proportional, integral, integral_term, derivative, (proportional + integral_term
                                                               + derivative)


@njit(cache=True, error_model='numpy')
def pid_pair_detail(gains, distance_error, azimuth_error, memory, h, settings):
    """
    Both loops, the mixing and the controller's torque limit for one sample, with each term.

    Takes what ``pid_pair_update`` takes. Returns ``(tau_right, tau_left, velocity, azimuth,
    memory)``: the clamped torques, each loop's state ``LOOP_STATE_LABELS`` (its error, the
    terms ``P = kp e``, ``I = ki I_k``, ``D = D_k`` with ``P + I + D = u``, the unclamped output
    ``u``, the applied output and the saturated flag 1.0 or 0.0) and the memory after this
    sample. A loop is saturated when the clamp changed its share of the torques (``tau_R -
    (u_v + u_theta) + tau_L - (u_v - u_theta) != 0`` for loop 1, the difference for loop 2:
    what the anti-windup tests); its applied output is then that share, ``(tau_R + tau_L) / 2``
    or ``(tau_R - tau_L) / 2``, else ``u``.
    """
    kp1, ki1, kd1, kp2, ki2, kd2 = gains
    limit, strategy, tracking, filter_time_constant = settings
    (held_v, held_theta, previous_v, previous_theta, started, previous_derivative_v,
     previous_derivative_theta, back_v, back_theta) = memory
    if started == 0.0:
        previous_v, previous_theta, started = distance_error, azimuth_error, 1.0
        previous_derivative_v = previous_derivative_theta = 0.0
        back_v = back_calculation_gain(kp1, ki1, kd1, tracking, h)
        back_theta = back_calculation_gain(kp2, ki2, kd2, tracking, h)
    proportional_v, integral_v, integral_term_v, derivative_v, u_v = loop_terms(
        kp1, ki1, kd1, distance_error, held_v, previous_v, previous_derivative_v, h,
        filter_time_constant)
    (proportional_theta, integral_theta, integral_term_theta, derivative_theta,
     u_theta) = loop_terms(kp2, ki2, kd2, azimuth_error, held_theta, previous_theta,
                           previous_derivative_theta, h, filter_time_constant)
    tau_right = u_v + u_theta
    tau_left = u_v - u_theta
    applied_v = u_v
    applied_theta = u_theta
    saturated_v = 0.0
    saturated_theta = 0.0
    if limit > 0.0:
        right = limit_torque(tau_right, limit)
        left = limit_torque(tau_left, limit)
        delta_right = right - tau_right
        delta_left = left - tau_left
        if strategy == AW_CONDITIONAL:
            again = False
            if delta_right + delta_left != 0.0 and distance_error * u_v > 0.0:
                integral_v = held_v
                integral_term_v = ki1 * integral_v
                u_v = proportional_v + integral_term_v + derivative_v
                again = True
            if delta_right - delta_left != 0.0 and azimuth_error * u_theta > 0.0:
                integral_theta = held_theta
                integral_term_theta = ki2 * integral_theta
                u_theta = proportional_theta + integral_term_theta + derivative_theta
                again = True
            if again:
                right = limit_torque(u_v + u_theta, limit)
                left = limit_torque(u_v - u_theta, limit)
                applied_v = u_v
                applied_theta = u_theta
                delta_right = right - (u_v + u_theta)
                delta_left = left - (u_v - u_theta)
        elif strategy == AW_BACK_CALCULATION:
            # I += h (u_sat - u) / (ki Tt), with u_sat - u = (dR + dL) / 2 or (dR - dL) / 2
            integral_v += back_v * ((delta_right + delta_left) / 2.0)
            integral_theta += back_theta * ((delta_right - delta_left) / 2.0)
        if delta_right + delta_left != 0.0:
            saturated_v = 1.0
            applied_v = (right + left) / 2.0
        if delta_right - delta_left != 0.0:
            saturated_theta = 1.0
            applied_theta = (right - left) / 2.0
        tau_right = right
        tau_left = left
    return (tau_right, tau_left,
            (distance_error, proportional_v, integral_term_v, derivative_v, u_v, applied_v,
             saturated_v),
            (azimuth_error, proportional_theta, integral_term_theta, derivative_theta, u_theta,
             applied_theta, saturated_theta),
            (integral_v, integral_theta, distance_error, azimuth_error, started, derivative_v,
             derivative_theta, back_v, back_theta))


@njit(cache=True, error_model='numpy')
def pid_pair_update(gains, distance_error, azimuth_error, memory, h, settings):
    """
    Both loops, the mixing and the controller's torque limit for one sample, on scalars.

    ``gains`` is the tuple ``(kp1, ki1, kd1, kp2, ki2, kd2)``, ``settings`` the tuple of
    ``ControllerParams.packed()``, ``memory`` the pair's ``MEMORY_SIZE`` floats as a tuple
    (``MEMORY_START`` before the first sample). Returns ``(tau_right, tau_left, u_v, u_theta,
    memory)``: the clamped torques, the loops' unsaturated outputs and the memory after this
    sample (``pid_pair_detail`` without the terms). No arrays in or out, so a kernel that calls
    it pays no reference counting.
    """
    tau_right, tau_left, velocity, azimuth, after = pid_pair_detail(
        gains, distance_error, azimuth_error, memory, h, settings)
    return tau_right, tau_left, velocity[4], azimuth[4], after


@njit(cache=True, error_model='numpy')
def pid_pair_step_detail(gains, distance_error, azimuth_error, memory, h, settings):
    """
    ``pid_pair_detail`` on arrays: ``gains`` (6), ``settings`` (4), ``memory`` (9) in place.

    Returns ``(tau_right, tau_left, velocity, azimuth)``: the clamped torques and each loop's
    state (``LOOP_STATE_LABELS``).
    """
    tau_right, tau_left, velocity, azimuth, after = pid_pair_detail(
        (gains[0], gains[1], gains[2], gains[3], gains[4], gains[5]), distance_error,
        azimuth_error, (memory[0], memory[1], memory[2], memory[3], memory[4], memory[5],
                        memory[6], memory[7], memory[8]), h,
        (settings[0], settings[1], settings[2], settings[3]))
    for f in range(MEMORY_SIZE):
        memory[f] = after[f]
    return tau_right, tau_left, velocity, azimuth


@njit(cache=True, error_model='numpy')
def pid_pair_step(gains, distance_error, azimuth_error, memory, h, settings):
    """
    ``pid_pair_update`` on arrays: ``gains`` (6), ``settings`` (4), ``memory`` (9) in place.

    Returns ``(tau_right, tau_left, u_v, u_theta)``: the clamped torques and the loops'
    unsaturated outputs.
    """
    tau_right, tau_left, velocity, azimuth = pid_pair_step_detail(
        gains, distance_error, azimuth_error, memory, h, settings)
    return tau_right, tau_left, velocity[4], azimuth[4]


@njit(cache=True, error_model='numpy')
def controller_step(gains, memory, settings, tau_max, mode, h, x, y, theta, own_view, seen_x,
                    seen_y, seen_theta, x_d, y_d, theta_d, seen_x_d, seen_y_d, seen_theta_d):
    """
    One control step of the closed loop: what the controller and the plant's limit do.

    The true errors (eqs 10, 11) of the pose ``x, y, theta`` against the reference of now
    ``x_d, y_d, theta_d``; the controller's errors (``controller_errors``, with ``k_lat =
    gains[6]``) of the pose it sees ``seen_*`` against the reference it compares it with
    ``seen_*_d`` (the true pose and now's reference unless ``own_view``: sensing on, with
    ``core.sensing``'s delay line and noise, or ``reference_time`` compensation, with the
    reference of the pose's time); the PID pair with the mixing and the controller's
    clamp (``pid_pair_update``); the plant's torque limit ``tau_max`` (0: none). ``gains`` is
    the 7-tuple ``(kp1, ki1, kd1, kp2, ki2, kd2, k_lat)``, ``memory`` and ``settings`` the
    tuples ``pid_pair_update`` takes. Returns ``(e_x, e_y, e_theta, e_d seen, tau_right,
    tau_left, memory)``. The batch kernel (``core.episode``) and the loop over any plant
    (``core.plant``) both call this one function; it takes and returns scalars and tuples
    only (an array argument costs reference counting per call, 1.6x the kernel's time).
    """
    error_x, error_y, error_theta, distance_error = tracking_errors(
        x, y, theta, x_d, y_d, theta_d, mode)
    lateral_gain = gains[6]
    seen_theta_error, seen_distance_error = error_theta, distance_error
    if own_view or lateral_gain > 0.0:
        seen_theta_error, seen_distance_error = controller_errors(
            seen_x, seen_y, seen_theta, seen_x_d, seen_y_d, seen_theta_d, lateral_gain, mode)
    tau_right, tau_left, _, _, memory = pid_pair_update(
        (gains[0], gains[1], gains[2], gains[3], gains[4], gains[5]), seen_distance_error,
        seen_theta_error, memory, h, settings)
    return (error_x, error_y, error_theta, seen_distance_error,
            limit_torque(tau_right, tau_max), limit_torque(tau_left, tau_max), memory)


class PidPair:
    """The velocity and azimuth PIDs of one robot, for nodes that step one sample at a time."""

    def __init__(self, gains, distance_error: str = 'along', h: float = 0.01,
                 controller: ControllerParams | None = None) -> None:
        self.gains = np.asarray(gains, dtype=float).copy()
        self.h = float(h)
        if not self.h > 0.0:  # the jitted PID divides by h without a check
            raise ValueError(f'h must be > 0, got {h}')
        self.memory = np.zeros(MEMORY_SIZE)
        self.configure(controller or ControllerParams(distance_error=distance_error))

    def configure(self, controller: ControllerParams) -> None:
        """Take a controller section (mode, limit, anti-windup, filter); the memory is kept."""
        self.controller = controller
        self.mode = distance_error_mode(controller.distance_error)
        self.settings = controller.packed()

    def reset(self) -> None:
        """Clear the integrators, the previous errors and the filtered derivatives."""
        self.memory[:] = 0.0

    def errors(self, x, y, theta, x_d, y_d, theta_d) -> tuple[float, float, float, float]:
        """``(e_x, e_y, e_theta, e_d)`` with this pair's distance-error mode."""
        return tracking_errors(x, y, theta, x_d, y_d, theta_d, self.mode)

    def controller_errors(self, x, y, theta, x_d, y_d, theta_d) -> tuple[float, float]:
        """``(e_theta, e_d)`` the pair acts on: with this controller's ``lateral_gain``."""
        return controller_errors(x, y, theta, x_d, y_d, theta_d,
                                 self.controller.lateral_gain, self.mode)

    def step(self, distance_error: float, azimuth_error: float) -> tuple[float, float]:
        """Advance both loops one sample; returns the clamped ``(tau_right, tau_left)``."""
        tau_right, tau_left, _, _ = pid_pair_step(self.gains, distance_error, azimuth_error,
                                                  self.memory, self.h, self.settings)
        return tau_right, tau_left

    def step_detail(self, distance_error: float,
                    azimuth_error: float) -> tuple[float, float, tuple, tuple]:
        """
        Advance both loops one sample as ``step`` does, and say how each loop got its output.

        Returns ``(tau_right, tau_left, velocity, azimuth)``: the clamped torques and each
        loop's state ``LOOP_STATE_LABELS`` (``pid_pair_detail``).
        """
        return pid_pair_step_detail(self.gains, distance_error, azimuth_error, self.memory,
                                    self.h, self.settings)
