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

"""The dynamic model of MODEL.md: constants, eq 4/8, the (v, theta_dot) form, energy, RK4."""

import math

from diffdrive_pid.core.model import (body_velocity, derivative_batch, P_C, P_C0, P_K, P_L, P_M11,
                                      P_M12, P_R, rk4_step, rk4_step_batch, RobotParams,
                                      state_derivative)
import numpy as np
import pytest


def kinetic_energy(params: RobotParams, omega_right: float, omega_left: float) -> float:
    """Return ``0.5 w^T M w`` for the wheel speeds ``w``."""
    w = np.array([omega_right, omega_left])
    return 0.5 * float(w @ params.mass_matrix @ w)


def integrate(params: RobotParams, state, torques, h: float, steps: int) -> np.ndarray:
    """Advance ``state`` by ``steps`` RK4 steps of ``h`` with constant torques."""
    packed = params.packed()
    for _ in range(steps):
        state = rk4_step(*state, torques[0], torques[1], packed, h)
    return np.array(state)


def test_table1_constants_of_model_md():
    params = RobotParams()
    assert params.inertia == pytest.approx(0.025, rel=1e-12)
    assert params.m11 == pytest.approx(0.0038125, rel=1e-12)
    assert params.m12 == pytest.approx(-0.0003125, rel=1e-12)
    assert params.c0 == pytest.approx(0.00225, rel=1e-12)
    assert params.azimuth_gain == pytest.approx(121.0, abs=0.5)
    # b_theta is also the theta_ddot per unit u_theta of the (v, theta_dot) form.
    b_theta = 2 * params.k * params.L / params.R / (
        params.inertia + 2 * params.Iw * params.L ** 2 / params.R ** 2)
    assert params.azimuth_gain == pytest.approx(b_theta, rel=1e-12)
    assert np.array_equal(params.mass_matrix, [[params.m11, params.m12],
                                               [params.m12, params.m11]])


def test_switches_change_the_constants():
    assert RobotParams(centripetal=False).c0 == 0.0
    assert RobotParams(Ic=0.01).inertia == pytest.approx(0.035, rel=1e-12)
    assert RobotParams(I=0.04, Ic=0.01).inertia == 0.04
    assert RobotParams(I=0.04).m11 == pytest.approx(0.001 + 0.0625 * (0.02 + 0.04), rel=1e-12)


def test_packed_layout_matches_the_index_constants():
    params = RobotParams(k=1.5, c=0.003)
    packed = params.packed()
    assert packed.dtype == np.float64
    expected = {P_R: params.R, P_L: params.L, P_M11: params.m11, P_M12: params.m12,
                P_C0: params.c0, P_K: params.k, P_C: params.c}
    for index, value in expected.items():
        assert packed[index] == value


def test_eq4_body_and_wheel_speeds_round_trip():
    params = RobotParams()
    omega_right, omega_left = params.wheel_speeds(0.7, -1.3)
    assert omega_right == pytest.approx((0.7 + 0.1 * -1.3) / 0.05)
    assert omega_left == pytest.approx((0.7 - 0.1 * -1.3) / 0.05)
    v, theta_dot = params.body_speeds(omega_right, omega_left)
    assert v == pytest.approx(0.7, rel=1e-12)
    assert theta_dot == pytest.approx(-1.3, rel=1e-12)
    # eq 4's sign: the right wheel faster turns left (theta_dot > 0).
    assert body_velocity(21.0, 19.0, params.packed())[1] > 0


def test_pose_derivative_is_eq5():
    params = RobotParams()
    dx, dy, dtheta, _, _ = state_derivative(0.6, 22.0, 18.0, 0.0, 0.0, params.packed())
    v, theta_dot = params.body_speeds(22.0, 18.0)
    assert dx == pytest.approx(v * math.cos(0.6), rel=1e-14)
    assert dy == pytest.approx(v * math.sin(0.6), rel=1e-14)
    assert dtheta == pytest.approx(theta_dot, rel=1e-14)


def test_wheel_derivative_solves_eq8():
    params = RobotParams(c=0.004, k=1.3, Ic=0.002)
    omega_right, omega_left, tau_right, tau_left = 23.0, 11.0, 0.04, -0.02
    *_, domega_right, domega_left = state_derivative(0.1, omega_right, omega_left, tau_right,
                                                     tau_left, params.packed())
    theta_dot = params.body_speeds(omega_right, omega_left)[1]
    coriolis = np.array([[params.c, params.c0 * theta_dot],
                         [-params.c0 * theta_dot, params.c]])
    w = np.array([omega_right, omega_left])
    residual = (params.mass_matrix @ [domega_right, domega_left] + coriolis @ w
                - params.k * np.array([tau_right, tau_left]))
    assert np.max(np.abs(residual)) < 1e-14


@pytest.mark.parametrize('c, centripetal, Ic, k', [
    (0.0, True, 0.0, 1.0), (0.003, True, 0.0, 1.0), (0.003, False, 0.0, 1.0),
    (0.0, True, 0.01, 1.0), (0.002, True, 0.015, 1.7), (0.005, False, 0.02, 0.8)])
def test_v_theta_dot_form_of_model_md(c, centripetal, Ic, k):
    params = RobotParams(c=c, centripetal=centripetal, Ic=Ic, k=k)
    rng = np.random.default_rng(7)
    n = 200
    states = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n),
                              rng.uniform(-4, 4, n), rng.uniform(-40, 40, n),
                              rng.uniform(-40, 40, n)])
    torques = rng.uniform(-0.5, 0.5, (n, 2))
    derivatives = derivative_batch(states, torques, params.packed())
    R, L, m, mc, d, Iw = params.R, params.L, params.m, params.mc, params.d, params.Iw
    v = R * (states[:, 3] + states[:, 4]) / 2
    theta_dot = R * (states[:, 3] - states[:, 4]) / (2 * L)
    v_dot = R * (derivatives[:, 3] + derivatives[:, 4]) / 2
    theta_ddot = R * (derivatives[:, 3] - derivatives[:, 4]) / (2 * L)
    u_v = (torques[:, 0] + torques[:, 1]) / 2
    u_theta = (torques[:, 0] - torques[:, 1]) / 2
    centre = mc * d if centripetal else 0.0
    lhs_v = (m + 2 * Iw / R ** 2) * v_dot
    rhs_v = 2 * k * u_v / R + centre * theta_dot ** 2 - 2 * c * v / R ** 2
    lhs_theta = (params.inertia + 2 * Iw * L ** 2 / R ** 2) * theta_ddot
    rhs_theta = (2 * k * L * u_theta / R - centre * theta_dot * v
                 - 2 * c * L ** 2 * theta_dot / R ** 2)
    scale_v = np.max(np.abs(rhs_v)) + 1.0
    scale_theta = np.max(np.abs(rhs_theta)) + 1.0
    assert np.max(np.abs(lhs_v - rhs_v)) < 1e-12 * scale_v
    assert np.max(np.abs(lhs_theta - rhs_theta)) < 1e-12 * scale_theta
    # the pose rows of the batch are eq 5
    assert np.allclose(derivatives[:, 0], v * np.cos(states[:, 2]), rtol=1e-14, atol=1e-14)
    assert np.allclose(derivatives[:, 2], theta_dot, rtol=1e-14, atol=1e-14)


def test_power_balance_is_exact_without_torque_and_friction():
    """``d/dt 0.5 w^T M w = w^T (k tau - C w)``; C is skew-symmetric when c = 0."""
    params = RobotParams()
    rng = np.random.default_rng(3)
    states = np.column_stack([np.zeros((50, 3)), rng.uniform(-40, 40, (50, 2))])
    derivatives = derivative_batch(states, np.zeros((50, 2)), params.packed())
    power = np.einsum('ni,ij,nj->n', states[:, 3:], params.mass_matrix, derivatives[:, 3:])
    energy = 0.5 * np.einsum('ni,ij,nj->n', states[:, 3:], params.mass_matrix, states[:, 3:])
    assert np.max(np.abs(power) / energy) < 1e-12
    # with friction the power is -c |w|^2, so the check above can fail
    damped = RobotParams(c=0.002)
    derivatives = derivative_batch(states, np.zeros((50, 2)), damped.packed())
    power = np.einsum('ni,ij,nj->n', states[:, 3:], damped.mass_matrix, derivatives[:, 3:])
    expected = -damped.c * np.sum(states[:, 3:] ** 2, axis=1)
    assert np.allclose(power, expected, rtol=1e-10)


def test_kinetic_energy_is_conserved_by_rk4_with_zero_torque_and_friction():
    params = RobotParams()  # c = 0, centripetal on
    assert params.c == 0.0 and params.c0 > 0
    start = (0.0, 0.0, 0.0, 20.0, 5.0)  # turning hard: the centripetal term is active
    energy_start = kinetic_energy(params, 20.0, 5.0)
    end = integrate(params, start, (0.0, 0.0), 1e-3, 1000)
    drift = abs(kinetic_energy(params, end[3], end[4]) - energy_start) / energy_start
    assert drift < 1e-9
    # the centripetal term did act: the wheel speeds were exchanged, not kept
    assert abs(end[3] - 20.0) > 1.0 and abs(end[4] - 5.0) > 1.0


@pytest.mark.parametrize('params, torques', [
    (RobotParams(c=0.001), (0.0, 0.0)),
    (RobotParams(), (0.01, 0.0)),
    (RobotParams(), (0.01, -0.01)),
])
def test_kinetic_energy_changes_with_friction_or_torque(params, torques):
    energy_start = kinetic_energy(params, 20.0, 5.0)
    end = integrate(params, (0.0, 0.0, 0.0, 20.0, 5.0), torques, 1e-3, 1000)
    drift = abs(kinetic_energy(params, end[3], end[4]) - energy_start) / energy_start
    assert drift > 1e-3


def test_rk4_converges_at_fourth_order():
    params = RobotParams(c=0.002)
    start = (0.0, 0.0, 0.3, 20.0, 15.0)
    torques = (0.02, -0.01)  # accelerating and turning: every state component moves

    def solve(h):
        return integrate(params, start, torques, h, int(round(1.0 / h)))

    reference = solve(0.04 / 512)
    steps = np.array([0.04, 0.02, 0.01, 0.005])
    errors = np.array([np.max(np.abs(solve(h) - reference)) for h in steps])
    order = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert 3.8 < order < 4.2, (order, errors)
    assert np.all(errors[:-1] / errors[1:] > 12.0)


def test_rk4_step_batch_equals_scalar_steps():
    params = RobotParams(c=0.001)
    packed = params.packed()
    rng = np.random.default_rng(11)
    states = np.column_stack([rng.normal(size=(20, 3)), rng.uniform(-30, 30, (20, 2))])
    torques = rng.uniform(-0.2, 0.2, (20, 2))
    batch = rk4_step_batch(states, torques, packed, 0.01)
    for i in range(20):
        single = rk4_step(*states[i], torques[i, 0], torques[i, 1], packed, 0.01)
        assert np.array_equal(batch[i], np.array(single))
