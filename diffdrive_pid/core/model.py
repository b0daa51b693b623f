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
The dynamic model of the paper (eqs 4, 5 and 8), integrated by RK4.

Its parameters are ``core.parameters.RobotParams`` (imported here too; defined without numba).

State ``s = [x, y, theta, omega_right, omega_left]`` (pose in ``odom``, wheel speeds in rad/s).
The wheel-space model is eq 8, ``M w' + C(theta_dot) w = k tau``, with::

    m11 = Iw + R^2/(4 L^2) (m L^2 + I)      m12 = R^2/(4 L^2) (m L^2 - I)
    C = [[c, c0 theta_dot], [-c0 theta_dot, c]],   c0 = R^2 mc d / (2 L)
    I = Ic + mc d^2 + 2 mw L^2 + 2 Im

and the kinematics of eq 4/5: ``v = R (wR + wL)/2``, ``theta_dot = R (wR - wL)/(2 L)``.
The motors apply ``clip(tau, -tau_max, tau_max)`` of whatever they are sent (``limit_torque``).
"""

from __future__ import annotations

import math

from diffdrive_pid.core.numba_cache import njit
from diffdrive_pid.core.parameters import RobotParams  # noqa: F401  (defined without numba)
import numpy as np

# Indices into the packed parameter vector the jitted functions take.
P_R, P_L, P_M11, P_M12, P_C0, P_K, P_C = range(7)
STATE_SIZE = 5
# The jitted functions of the core use error_model='numpy': a division by zero gives inf or
# nan (an episode then diverges) rather than a ZeroDivisionError, so numba does not test
# every divisor at run time (that test took about a third of an episode's time). Every
# divisor (h, L, det M) is validated > 0 by the scenario; the results are bitwise the same.


@njit(cache=True, error_model='numpy')
def limit_torque(value: float, limit: float) -> float:
    """``clip(value, -limit, limit)``; ``limit`` 0 means no limit (NaN stays NaN)."""
    if limit > 0.0:
        if value > limit:
            return limit
        if value < -limit:
            return -limit
    return value


@njit(cache=True, error_model='numpy')
def body_velocity(omega_right: float, omega_left: float, p: np.ndarray) -> tuple[float, float]:
    """Eq 4: ``v = R (wR + wL)/2`` and ``theta_dot = R (wR - wL)/(2L)``."""
    v = p[P_R] * (omega_right + omega_left) / 2.0
    theta_dot = p[P_R] * (omega_right - omega_left) / (2.0 * p[P_L])
    return v, theta_dot


def wheel_turn(h, omega_before, omega_after):
    """
    Return how far a wheel turns over a step of ``h`` s (rad): the trapezoid rule.

    The state (eq 8) holds the wheel speeds, not their angles; ``/joint_states`` and
    recordings give the angles as the sum of these turns from 0 at ``t = 0``. Floats or arrays.
    """
    return h * (omega_before + omega_after) / 2.0


@njit(cache=True, error_model='numpy')
def state_derivative(theta, omega_right, omega_left, tau_right, tau_left, p):
    """Time derivative of the state: eq 5 for the pose, eq 8 solved for the wheel speeds."""
    v, theta_dot = body_velocity(omega_right, omega_left, p)
    k = p[P_K]
    c = p[P_C]
    c0 = p[P_C0]
    m11 = p[P_M11]
    m12 = p[P_M12]
    rhs_right = k * tau_right - (c * omega_right + c0 * theta_dot * omega_left)
    rhs_left = k * tau_left - (-c0 * theta_dot * omega_right + c * omega_left)
    det = m11 * m11 - m12 * m12
    domega_right = (m11 * rhs_right - m12 * rhs_left) / det
    domega_left = (m11 * rhs_left - m12 * rhs_right) / det
    return v * math.cos(theta), v * math.sin(theta), theta_dot, domega_right, domega_left


@njit(cache=True, error_model='numpy')
def rk4_step(x, y, theta, omega_right, omega_left, tau_right, tau_left, p, h):
    """One classic RK4 step of length ``h`` with the torques held constant."""
    k1 = state_derivative(theta, omega_right, omega_left, tau_right, tau_left, p)
    k2 = state_derivative(theta + 0.5 * h * k1[2], omega_right + 0.5 * h * k1[3],
                          omega_left + 0.5 * h * k1[4], tau_right, tau_left, p)
    k3 = state_derivative(theta + 0.5 * h * k2[2], omega_right + 0.5 * h * k2[3],
                          omega_left + 0.5 * h * k2[4], tau_right, tau_left, p)
    k4 = state_derivative(theta + h * k3[2], omega_right + h * k3[3],
                          omega_left + h * k3[4], tau_right, tau_left, p)
    w = h / 6.0
    return (x + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            y + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            theta + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            omega_right + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
            omega_left + w * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]))


@njit(cache=True, error_model='numpy')
def rk4_step_batch(states: np.ndarray, torques: np.ndarray, p: np.ndarray, h: float) -> np.ndarray:
    """RK4 step for a batch: ``states`` (N, 5), ``torques`` (N, 2) ``[tau_right, tau_left]``."""
    out = np.empty_like(states)
    for i in range(states.shape[0]):
        s = rk4_step(states[i, 0], states[i, 1], states[i, 2], states[i, 3], states[i, 4],
                     torques[i, 0], torques[i, 1], p, h)
        for j in range(STATE_SIZE):
            out[i, j] = s[j]
    return out


@njit(cache=True, error_model='numpy')
def derivative_batch(states: np.ndarray, torques: np.ndarray, p: np.ndarray) -> np.ndarray:
    """State derivatives for a batch (N, 5); the right-hand side RK4 integrates."""
    out = np.empty_like(states)
    for i in range(states.shape[0]):
        d = state_derivative(states[i, 2], states[i, 3], states[i, 4],
                             torques[i, 0], torques[i, 1], p)
        for j in range(STATE_SIZE):
            out[i, j] = d[j]
    return out
