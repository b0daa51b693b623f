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
Tracking errors (eqs 10 and 11), the discrete PID pair and the torque mixing.

Errors: ``e_x = x_d - x``, ``e_y = y_d - y``, ``e_theta = wrap(theta_d - theta)`` into
(-pi, pi]; the distance error ``e_d`` by mode: ``signed`` ``sign(e_a) sqrt(e_x^2 + e_y^2)``,
``unsigned`` (eq 11 literally), ``along`` ``e_a``, with ``e_a = e_x cos theta + e_y sin theta``.

PID (per loop): integral ``sum e h`` including the current sample, derivative
``(e_k - e_{k-1}) / h`` with ``e_{-1} = e_0``. Loop 1 (``kp1, ki1, kd1``) acts on ``e_d`` and
gives ``u_v``; loop 2 (``kp2, ki2, kd2``) on ``e_theta`` and gives ``u_theta``. Mixing:
``tau_R = u_v + u_theta``, ``tau_L = u_v - u_theta``.
"""

from __future__ import annotations

import math

from numba import njit
import numpy as np

DISTANCE_ERROR_MODES = ('signed', 'unsigned', 'along')
MODE_SIGNED, MODE_UNSIGNED, MODE_ALONG = range(3)
GAIN_NAMES = ('kp1', 'ki1', 'kd1', 'kp2', 'ki2', 'kd2')
ERROR_LABELS = ('ex', 'ey', 'etheta', 'ed')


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
def pid_step(kp, ki, kd, error, previous_error, integral, h):
    """One discrete PID update; returns ``(u, new_integral)``."""
    integral = integral + error * h
    return kp * error + ki * integral + kd * (error - previous_error) / h, integral


@njit(cache=True, error_model='numpy')
def pid_pair_step(gains, distance_error, azimuth_error, memory, h):
    """
    Both loops and the mixing for one sample; ``memory`` is updated in place.

    ``gains`` is ``[kp1, ki1, kd1, kp2, ki2, kd2]``; ``memory`` is
    ``[integral_d, integral_theta, previous_d, previous_theta, started]``.
    Returns ``(tau_right, tau_left, u_v, u_theta)``.
    """
    if memory[4] == 0.0:
        memory[2] = distance_error
        memory[3] = azimuth_error
        memory[4] = 1.0
    u_v, memory[0] = pid_step(gains[0], gains[1], gains[2], distance_error, memory[2],
                              memory[0], h)
    u_theta, memory[1] = pid_step(gains[3], gains[4], gains[5], azimuth_error, memory[3],
                                  memory[1], h)
    memory[2] = distance_error
    memory[3] = azimuth_error
    return u_v + u_theta, u_v - u_theta, u_v, u_theta


class PidPair:
    """The velocity and azimuth PIDs of one robot, for nodes that step one sample at a time."""

    def __init__(self, gains, distance_error: str = 'signed', h: float = 0.01) -> None:
        self.gains = np.asarray(gains, dtype=float).copy()
        self.mode = distance_error_mode(distance_error)
        self.h = float(h)
        if not self.h > 0.0:  # the jitted PID divides by h without a check
            raise ValueError(f'h must be > 0, got {h}')
        self.memory = np.zeros(5)

    def reset(self) -> None:
        """Clear the integrators and the previous errors."""
        self.memory[:] = 0.0

    def errors(self, x, y, theta, x_d, y_d, theta_d) -> tuple[float, float, float, float]:
        """``(e_x, e_y, e_theta, e_d)`` with this pair's distance-error mode."""
        return tracking_errors(x, y, theta, x_d, y_d, theta_d, self.mode)

    def step(self, distance_error: float, azimuth_error: float) -> tuple[float, float]:
        """Advance both loops one sample; returns ``(tau_right, tau_left)``."""
        tau_right, tau_left, _, _ = pid_pair_step(self.gains, distance_error, azimuth_error,
                                                  self.memory, self.h)
        return tau_right, tau_left
