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

"""Stability margins of the linearised sampled PID loops, against closed forms and physics."""

from dataclasses import replace
import json
import math

import control
from diffdrive_pid.core.model import RobotParams, state_derivative
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.tuning.margins import (batch_min_margins, closed_loop_pole_modulus,
                                          loop_margins, loop_plants, margins_of, margins_record,
                                          min_margins, path_speed, PHASE_CROSSOVER_FLOOR,
                                          pid_loop, pid_loop_polynomials, pid_polynomials)
import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.signal import lfilter

PAPER_ABC = [100.0007, 0.0, 4.5167, 200.0, 0.0, 9.0333]
SMALL = [10.0, 0.0, 1.0, 5.0, 0.0, 0.5]
RTOL = 1e-6


def as_control(loop):
    """Return a ``DiscreteLoop`` as python-control's transfer function, to check against it."""
    return control.tf(loop.num, loop.den, loop.dt)


def zoh_plant(b, a, h, z):
    """ZOH of ``b / (s (s + a))`` at ``z``, from the textbook z-transform (no python-control)."""
    if a == 0.0:
        return b * h ** 2 * (z + 1.0) / (2.0 * (z - 1.0) ** 2)
    pole = math.exp(-a * h)
    return b * (h / (a * (z - 1.0)) - 1.0 / a ** 2 + (z - 1.0) / (a ** 2 * (z - pole)))


def zoh_integrated_plant(b, a, h, z):
    """
    ZOH of ``b / (s^2 (s + a))`` at ``z``: ``(1 - 1/z) Z{b / (s^3 (s + a))}`` by partial fractions.

    ``b/(s^3 (s+a)) = b (1/(a s^3) - 1/(a^2 s^2) + 1/(a^3 s) - 1/(a^3 (s+a)))``; with ``a = 0``
    the ZOH of ``b/s^3``, ``b h^3 (z^2 + 4 z + 1) / (6 (z - 1)^3)``.
    """
    if a == 0.0:
        return b * h ** 3 * (z * z + 4.0 * z + 1.0) / (6.0 * (z - 1.0) ** 3)
    pole = math.exp(-a * h)
    return b * (h ** 2 * (z + 1.0) / (2.0 * a * (z - 1.0) ** 2) - h / (a ** 2 * (z - 1.0))
                + 1.0 / a ** 3 - (z - 1.0) / (a ** 3 * (z - pole)))


def pid_response(kp, ki, kd, h, tf, z):
    """Evaluate the core's PID at ``z``: ``kp + ki h z/(z-1) + kd (z-1)/((tf+h) z - tf)``."""
    return kp + ki * h * z / (z - 1.0) + kd * (z - 1.0) / ((tf + h) * z - tf)


def loop_response(theta, b, a, kp, ki, kd, h, tf=0.0, delay=0, lateral=0.0):
    """``L(e^{j theta})`` in closed form, ``theta = w h``; ``lateral``: ``G (1 + lateral/s)``."""
    z = np.exp(1j * np.asarray(theta, dtype=float))
    plant = zoh_plant(b, a, h, z) + lateral * zoh_integrated_plant(b, a, h, z)
    return pid_response(kp, ki, kd, h, tf, z) * z ** (-delay) * plant


def crossings(function, low, high, points=20001):
    """Every root of ``function`` on ``[low, high]`` (sign changes on a log grid, brentq)."""
    grid = np.geomspace(low, high, points)
    values = function(grid)
    change = np.nonzero(np.sign(values[:-1]) != np.sign(values[1:]))[0]
    return np.array([brentq(function, grid[i], grid[i + 1], xtol=1e-15, rtol=1e-14)
                     for i in change])


def reference_margins(b, a, kp, ki, kd, h, tf=0.0, delay=0, lateral=0.0):
    """Gain and phase margins by brentq on the closed form, python-control's selection rules."""
    def response(theta):
        return loop_response(theta, b, a, kp, ki, kd, h, tf, delay, lateral)

    low, high = PHASE_CROSSOVER_FLOOR * math.pi, math.pi * (1.0 - 1e-9)
    gain_thetas = crossings(lambda t: np.abs(response(t)) - 1.0, 1e-7, high)
    phase_thetas = [t for t in crossings(lambda t: response(t).imag, low, high)
                    if response(t).real < 0.0]
    gms = np.array([1.0 / abs(response(t)) for t in phase_thetas])
    pms = np.array([math.degrees(np.angle(-response(t))) for t in gain_thetas])
    out = {'gain_margin': math.inf, 'phase_crossover_rad_s': math.nan,
           'phase_margin_deg': math.inf, 'crossover_rad_s': math.nan}
    if gms.size:
        i = int(np.argmin(np.abs(np.log(gms))))
        out['gain_margin'], out['phase_crossover_rad_s'] = gms[i], phase_thetas[i] / h
    if pms.size:
        i = int(np.argmin(np.abs(pms)))
        out['phase_margin_deg'], out['crossover_rad_s'] = pms[i], gain_thetas[i] / h
    out['gain_crossings'] = len(gain_thetas)
    return out


def test_sampled_pd_on_a_double_integrator_matches_the_closed_form():
    b, h, kp, kd = 1.0, 0.1, 1.0, 1.0
    derivative = kd / h
    # Phase crossover: the PD lead equals the ZOH's lag theta/2, i.e. cos(theta) = kp h/(2 kd).
    theta_pc = math.acos(kp * h / (2.0 * kd))
    pid_gain = math.sqrt(derivative * (2.0 * derivative + kp))  # |C| there, in closed form
    plant_gain = b * h ** 2 / 4.0 * math.cos(theta_pc / 2) / math.sin(theta_pc / 2) ** 2
    expected_gm = 1.0 / (pid_gain * plant_gain)

    def magnitude(theta):
        pid = kp + derivative * (1.0 - np.cos(theta)) + 1j * derivative * np.sin(theta)
        return abs(pid) * b * h ** 2 / 4.0 * np.cos(theta / 2) / np.sin(theta / 2) ** 2 - 1.0

    theta_c = brentq(magnitude, 1e-6, theta_pc, xtol=1e-15)
    lead = math.atan2(derivative * math.sin(theta_c), kp + derivative * (1 - math.cos(theta_c)))
    expected_pm = math.degrees(lead - theta_c / 2.0)

    result = margins_of(pid_loop(b, 0.0, kp, 0.0, kd, h))
    assert result['stable']
    assert result['gain_margin'] == pytest.approx(expected_gm, rel=RTOL)
    assert result['phase_crossover_rad_s'] == pytest.approx(theta_pc / h, rel=RTOL)
    assert result['phase_margin_deg'] == pytest.approx(expected_pm, rel=RTOL)
    assert result['crossover_rad_s'] == pytest.approx(theta_c / h, rel=RTOL)
    assert result['delay_margin_s'] == pytest.approx(math.radians(expected_pm) * h / theta_c,
                                                     rel=RTOL)
    # The closed form agrees with the generic reference below, and with the continuous PD
    # on 1/s^2 for a slow crossover: w_c ~ 1.27 rad/s, PM ~ 52 deg less the sampling lag.
    assert reference_margins(b, 0.0, kp, 0.0, kd, h)['phase_margin_deg'] == pytest.approx(
        expected_pm, rel=1e-9)
    assert 40.0 < expected_pm < 52.0


def test_the_gain_margin_is_the_stability_boundary():
    b, h, kp, kd = 1.0, 0.1, 1.0, 1.0
    result = margins_of(pid_loop(b, 0.0, kp, 0.0, kd, h))
    gm = result['gain_margin']
    num, den = pid_loop_polynomials(b, 0.0, gm * kp, 0.0, gm * kd, h)
    poles = np.roots(np.polyadd(den, num))
    on_circle = poles[np.argmax(np.abs(poles))]
    assert abs(on_circle) == pytest.approx(1.0, abs=1e-9)
    assert abs(np.angle(on_circle)) / h == pytest.approx(result['phase_crossover_rad_s'],
                                                         rel=RTOL)
    assert margins_of(pid_loop(b, 0.0, 0.99 * gm * kp, 0.0, 0.99 * gm * kd, h))['stable']
    assert not margins_of(pid_loop(b, 0.0, 1.01 * gm * kp, 0.0, 1.01 * gm * kd, h))['stable']


@pytest.mark.parametrize('b, a, kp, ki, kd, h, tf, delay', [
    (1.0, 0.0, 1.0, 0.0, 1.0, 0.1, 0.0, 0),
    (1.0, 0.0, 1.0, 0.1, 1.0, 0.1, 0.0, 0),
    (2.0, 3.0, 4.0, 0.5, 1.0, 0.05, 0.02, 0),
    (2.0, 3.0, 4.0, 0.5, 1.0, 0.05, 0.0, 2),
    (121.2, 5.45, 5.0, 1.0, 0.5, 0.01, 0.005, 1),
    (14.3, 0.0, 10.0, 0.0, 1.0, 0.01, 0.0, 0),
])
def test_margins_match_brentq_on_the_closed_form(b, a, kp, ki, kd, h, tf, delay):
    expected = reference_margins(b, a, kp, ki, kd, h, tf, delay)
    result = margins_of(pid_loop(b, a, kp, ki, kd, h, tf=tf, delay=delay))
    assert expected['gain_crossings'] == 1  # so the delay margin is PM / w_c
    for key in ('gain_margin', 'phase_crossover_rad_s', 'phase_margin_deg', 'crossover_rad_s'):
        assert result[key] == pytest.approx(expected[key], rel=RTOL), key
    assert result['stable']
    assert result['delay_margin_s'] == pytest.approx(
        math.radians(expected['phase_margin_deg']) / expected['crossover_rad_s'], rel=RTOL)


def test_pid_polynomials_are_the_core_difference_equation():
    h, kp, ki, kd, tf = 0.01, 3.0, 2.0, 0.4, 0.02
    error = np.random.default_rng(1).standard_normal(200)
    integral, filtered, previous = 0.0, 0.0, 0.0  # zero initial conditions (an LTI response)
    expected = []
    for e in error:
        integral += e * h  # the integral includes the current sample
        filtered = (tf * filtered + kd * (e - previous)) / (tf + h)
        expected.append(kp * e + ki * integral + filtered)
        previous = e
    num, den = pid_polynomials(kp, ki, kd, h, tf)
    np.testing.assert_allclose(lfilter(num, den, error), expected, rtol=1e-9, atol=1e-12)
    # Without the filter the derivative is (kd/h)(e_k - e_{k-1}).
    num, den = pid_polynomials(0.0, 0.0, kd, h)
    np.testing.assert_allclose(lfilter(num, den, error), kd * np.diff(error, prepend=0.0) / h,
                               rtol=1e-9, atol=1e-12)


def test_the_zoh_plant_is_the_textbook_one():
    b, a, h = 2.0, 3.0, 0.05
    z = np.exp(1j * np.array([0.1, 0.7, 2.0]))
    for pole in (0.0, a):
        num, den = pid_loop_polynomials(b, pole, 1.0, 0.0, 0.0, h)
        np.testing.assert_allclose(np.polyval(num, z) / np.polyval(den, z),
                                   zoh_plant(b, pole, h, z), rtol=1e-10)


def test_azimuth_plant_gain_is_the_robot_azimuth_gain():
    scenario = load_scenario('default')
    robot = scenario.robot
    plants = loop_plants(scenario)
    b_th, a_th = plants['azimuth']
    b_v, a_v = plants['velocity']
    assert b_th == pytest.approx(RobotParams().azimuth_gain, rel=1e-12)
    assert b_th == pytest.approx(robot.azimuth_gain, rel=1e-12)
    assert b_th == pytest.approx(121.2121212, rel=1e-8)  # MODEL.md: ~121 rad s^-2 per N m
    assert b_v == pytest.approx(2.0 / (0.05 * (2.0 + 2 * 0.001 / 0.05 ** 2)), rel=1e-12)
    assert a_v == 0.0  # c = 0
    assert a_th == pytest.approx(1.8 * 0.1 * 1.0 / (0.025 + 2 * 0.001 * 0.1 ** 2 / 0.05 ** 2))
    flat = replace(scenario, robot=replace(robot, centripetal=False))
    assert loop_plants(flat)['azimuth'] == (b_th, 0.0)


def test_plants_are_the_linearised_wheel_space_model():
    """Finite differences of the model's own eq 8 give b_v, b_th, a_v and a_th."""
    scenario = load_scenario('default')
    robot = replace(scenario.robot, c=0.003)
    scenario = replace(scenario, robot=robot)
    plants = loop_plants(scenario)
    packed = robot.packed()
    v0, rate0 = 1.0, 0.0  # the azimuth pole involves v0 only; the v-theta coupling is dropped

    def accelerations(v, theta_dot, u_v, u_theta):
        right, left = robot.wheel_speeds(v, theta_dot)
        _, _, _, d_right, d_left = state_derivative(0.0, right, left, u_v + u_theta,
                                                    u_v - u_theta, packed)
        return robot.body_speeds(d_right, d_left)

    step = 1e-6
    base = np.array(accelerations(v0, rate0, 0.0, 0.0))
    by_u_v = (np.array(accelerations(v0, rate0, step, 0.0)) - base) / step
    by_u_theta = (np.array(accelerations(v0, rate0, 0.0, step)) - base) / step
    by_v = (np.array(accelerations(v0 + step, rate0, 0.0, 0.0)) - base) / step
    by_rate = (np.array(accelerations(v0, rate0 + step, 0.0, 0.0)) - base) / step
    assert by_u_v[0] == pytest.approx(plants['velocity'][0], rel=1e-6)
    assert by_u_theta[1] == pytest.approx(plants['azimuth'][0], rel=1e-6)
    assert -by_v[0] == pytest.approx(plants['velocity'][1], rel=1e-5)
    assert -by_rate[1] == pytest.approx(plants['azimuth'][1], rel=1e-5)


def test_paper_gains_make_the_azimuth_loop_unstable():
    margins = loop_margins(load_scenario('default'), PAPER_ABC)
    assert not margins['azimuth']['stable']
    assert margins['azimuth']['max_pole_modulus'] > 1.0
    assert margins['azimuth']['phase_margin_deg'] < 0.0
    assert margins['azimuth']['gain_margin'] < 1.0
    assert margins['azimuth']['delay_margin_s'] == 0.0
    assert margins['velocity']['stable']  # kp1 ~ 100 on b_v ~ 14 is fine
    assert min_margins(margins) == (-math.inf, 0.0)


def test_model_md_bound_on_kp2_for_a_sampled_pd():
    """MODEL.md: on the double integrator b_th/s^2 a sampled PD is stable only for kp2 <~ 56."""
    scenario = load_scenario('default')
    b_th = loop_plants(scenario)['azimuth'][0]
    h = scenario.control_dt
    assert margins_of(pid_loop(b_th, 0.0, 56.0, 0.0, 0.68, h))['stable']
    for kd in np.linspace(0.0, 3.0, 61):
        assert not margins_of(pid_loop(b_th, 0.0, 57.0, 0.0, kd, h))['stable'], kd


def test_small_gains_are_stable_and_a_delay_costs_phase():
    scenario = load_scenario('default')
    h = scenario.control_dt
    margins = loop_margins(scenario, SMALL)
    delayed = loop_margins(scenario, SMALL, delay_samples=1)
    for loop in ('velocity', 'azimuth'):
        now, late = margins[loop], delayed[loop]
        assert now['stable'] and late['stable']
        assert now['gain_margin'] > 1.0 and now['phase_margin_deg'] > 30.0
        assert now['delay_margin_s'] > h
        # A pure delay keeps |L|: same crossover, phase lower by exactly w_c h.
        assert late['crossover_rad_s'] == pytest.approx(now['crossover_rad_s'], rel=RTOL)
        assert late['phase_margin_deg'] == pytest.approx(
            now['phase_margin_deg'] - math.degrees(now['crossover_rad_s'] * h), rel=RTOL)
        assert late['delay_margin_s'] == pytest.approx(now['delay_margin_s'] - h, rel=RTOL)
    phase, delay = min_margins(margins)
    assert phase == min(margins['velocity']['phase_margin_deg'],
                        margins['azimuth']['phase_margin_deg'])
    assert delay == margins['azimuth']['delay_margin_s'] > 0.0
    assert min_margins(delayed)[0] < phase


def test_the_delay_margin_predicts_the_delay_that_destabilises():
    scenario = load_scenario('default')
    margins = loop_margins(scenario, SMALL)
    h = scenario.sampling.dt
    for loop in ('velocity', 'azimuth'):
        steps = int(margins[loop]['delay_margin_s'] / h)
        assert loop_margins(scenario, SMALL, delay_samples=steps)[loop]['stable']
        assert not loop_margins(scenario, SMALL, delay_samples=steps + 1)[loop]['stable']


@pytest.mark.parametrize('gain, notch, zeta_zero, zeta_pole', [
    (100.0, 10.0, 0.01, 0.5), (30.0, 5.0, 0.05, 1.0)])
def test_the_delay_margin_is_the_least_over_all_gain_crossovers(
        gain, notch, zeta_zero, zeta_pole):
    """An integrator with a notch: three gain crossovers, the last one sets the delay margin."""
    h = 0.01
    continuous = control.tf(gain * np.array([1.0, 2 * zeta_zero * notch, notch ** 2]),
                            [1.0, 2 * zeta_pole * notch, notch ** 2, 0.0])
    loop = control.sample_system(continuous, h, method='zoh')
    result = margins_of(loop)
    assert result['stable']
    _, pms, _, _, w_gain, _ = control.stability_margins(loop, returnall=True, method='poly')
    assert len(pms) == 3
    # The delay margin is not PM / w_c at the crossover python-control picks for the PM ...
    at_picked = math.radians(result['phase_margin_deg']) / result['crossover_rad_s']
    assert result['delay_margin_s'] < 0.8 * at_picked
    # ... but it is the delay that destabilises: check with whole samples of delay.
    steps = int(result['delay_margin_s'] / h)
    assert steps * h < at_picked - h
    for extra, stable in ((steps, True), (steps + 1, False)):
        delayed = loop * control.tf([1.0], [1.0] + [0.0] * extra, h)
        assert margins_of(delayed)['stable'] == stable, extra


def test_no_phase_crossover_is_reported_at_the_integrators():
    """P or I alone on an integrating plant: the only -180 deg crossing is w = 0 (rounding)."""
    scenario = load_scenario('default')
    floor = PHASE_CROSSOVER_FLOOR * math.pi / scenario.control_dt
    for gains in ([1.0, 0.0, 0.0, 1.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0, 1.0, 0.0],
                  [10.0, 1.0, 1.0, 5.0, 1.0, 0.5]):
        for values in loop_margins(scenario, gains).values():
            crossover = values['phase_crossover_rad_s']
            assert math.isnan(crossover) or crossover >= floor
            assert values['gain_margin'] == math.inf or values['gain_margin'] > 1e-3
    p_only = loop_margins(scenario, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0])['velocity']
    assert not p_only['stable'] and p_only['gain_margin'] == math.inf


def test_filter_and_delay_options_reach_the_loop():
    scenario = load_scenario('default')
    b_th, a_th = loop_plants(scenario)['azimuth']
    by_keyword = loop_margins(scenario, SMALL, derivative_filter_time_constant=0.005,
                              delay_samples=1)
    expected = margins_of(pid_loop(b_th, a_th, 5.0, 0.0, 0.5, 0.01, tf=0.005, delay=1))
    for key in ('phase_margin_deg', 'gain_margin', 'delay_margin_s'):
        assert by_keyword['azimuth'][key] == pytest.approx(expected[key], rel=1e-12)
    deployed = scenario_from_dict(merge(scenario.to_dict(), {
        'controller': {'derivative_filter_time_constant': 0.005},
        'sensing': {'delay_samples': 1}}))
    assert loop_margins(deployed, SMALL) == by_keyword  # the scenario's own Tf and delay
    assert loop_margins(scenario, SMALL) != by_keyword
    # The delay is in samples of dt: with 2 substeps it is 2 control periods of dt/2.
    fine = replace(scenario, sampling=replace(scenario.sampling, substeps=2))
    result = loop_margins(fine, SMALL, delay_samples=1)['azimuth']
    expected = margins_of(pid_loop(b_th, a_th, 5.0, 0.0, 0.5, 0.005, delay=2))
    assert result['phase_margin_deg'] == pytest.approx(expected['phase_margin_deg'], rel=1e-12)
    with pytest.raises(ValueError):
        loop_margins(scenario, SMALL, delay_samples=-1)
    with pytest.raises(ValueError):
        loop_margins(scenario, SMALL, derivative_filter_time_constant=-0.1)
    with pytest.raises(ValueError):
        loop_margins(scenario, SMALL[:5])


def test_stability_agrees_with_python_control_feedback():
    scenario = load_scenario('default')
    b_th, a_th = loop_plants(scenario)['azimuth']
    for gains in ((5.0, 0.0, 0.5), (200.0, 0.0, 9.0333), (5.0, 1.0, 0.5)):
        loop = pid_loop(b_th, a_th, *gains, 0.01, tf=0.005, delay=1)
        poles = control.feedback(as_control(loop), 1).poles()
        assert margins_of(loop)['max_pole_modulus'] == pytest.approx(np.max(np.abs(poles)))


def test_loops_without_feedback_are_not_stable():
    scenario = load_scenario('default')
    margins = loop_margins(scenario, [0.0] * 6)  # the plants' integrators stay at z = 1
    for values in margins.values():
        assert not values['stable']
        assert values['phase_margin_deg'] == math.inf
        assert values['gain_margin'] == math.inf
    pure_d = loop_margins(scenario, [0.0, 0.0, 1.0, 0.0, 0.0, 0.1])  # leaves a pole at z = 1
    assert not pure_d['velocity']['stable'] and not pure_d['azimuth']['stable']
    assert min_margins(margins) == (-math.inf, 0.0)


def test_margins_record_is_json_ready():
    scenario = load_scenario('default')
    record = margins_record(loop_margins(scenario, [0.0] * 6))
    assert record['velocity']['phase_margin_deg'] is None  # inf
    assert record['velocity']['crossover_rad_s'] is None  # nan
    assert record['velocity']['stable'] is False
    json.dumps(record, allow_nan=False)
    raw = loop_margins(scenario, SMALL)
    record = margins_record(raw)
    text = json.dumps(record, allow_nan=False)
    assert json.loads(text) == record
    assert all(type(value) in (float, bool) for loop in record.values()
               for value in loop.values())
    assert record['azimuth']['phase_margin_deg'] == raw['azimuth']['phase_margin_deg']
    assert min_margins(record) == min_margins(raw)
    synthetic = {'velocity': {'stable': True, 'phase_margin_deg': None, 'delay_margin_s': None},
                 'azimuth': {'stable': True, 'phase_margin_deg': 40.0, 'delay_margin_s': 0.02}}
    assert min_margins(synthetic) == (40.0, 0.02)


def test_batch_min_margins_is_min_margins_per_row():
    scenario = load_scenario('default')
    gains = np.array([SMALL, PAPER_ABC, [20.0, 1.0, 2.0, 10.0, 1.0, 1.0]])
    phase, delay = batch_min_margins(scenario, gains, delay_samples=1)
    assert phase.shape == delay.shape == (3,)
    for row, expected in enumerate(gains):
        assert (phase[row], delay[row]) == min_margins(
            loop_margins(scenario, expected, delay_samples=1))
    assert phase[1] == -math.inf and delay[1] == 0.0
    assert phase[0] > 0.0 and delay[0] > 0.0


def test_crossover_margins_are_python_controls_stability_margins():
    """The tuner's shortcut (no stability margin) gives python-control's numbers exactly."""
    import warnings
    from diffdrive_pid.tuning.margins import crossover_margins
    rng = np.random.default_rng(5)
    scenario = load_scenario('realistic')
    checked = 0
    for _ in range(40):
        b, a = loop_plants(scenario)['azimuth' if rng.random() < 0.5 else 'velocity']
        kp, ki, kd = 10 ** rng.uniform(-2, 1.5, 3)
        loop = pid_loop(b, a, kp, ki, kd, 0.01, tf=float(rng.choice([0.0, 0.02])),
                        delay=int(rng.integers(0, 3)))
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', RuntimeWarning)
            gms, pms, _, w_phase, w_gain, _ = control.stability_margins(
                as_control(loop), returnall=True, method='poly')
            mine = crossover_margins(loop)
        for ours, theirs in zip(mine, (gms, pms, w_phase, w_gain)):
            np.testing.assert_array_equal(ours, np.asarray(theirs, dtype=float))
        checked += len(mine[1])
    assert checked > 20  # loops with gain crossovers were compared


# The lateral loop of line of sight (k_lat): the azimuth plant times (1 + k_lat v / s).

def scenario_with(preset='default', shape='circle', **sections):
    return scenario_from_dict(merge(load_scenario(preset, None, shape).to_dict(), sections))


def test_the_lateral_plant_is_the_textbook_zoh_of_the_whole_plant():
    """ZOH of b (s + c)/(s^2 (s + a)) = ZOH[b/(s (s + a))] + c ZOH[b/(s^2 (s + a))]."""
    h = 0.01
    z = np.exp(1j * np.array([0.01, 0.1, 0.7, 2.0, 3.0]))
    for b, a, lateral in ((121.2, 6.97, 3.0), (2.0, 0.0, 0.5), (14.3, 1.5, 20.0)):
        num, den = pid_loop_polynomials(b, a, 1.0, 0.0, 0.0, h, lateral=lateral)
        expected = zoh_plant(b, a, h, z) + lateral * zoh_integrated_plant(b, a, h, z)
        np.testing.assert_allclose(np.polyval(num, z) / np.polyval(den, z), expected,
                                   rtol=1e-7)
        assert len(den) == 4  # three plant poles: two at z = 1, nothing cancelled


@pytest.mark.parametrize('b, a, kp, ki, kd, h, tf, delay, lateral', [
    (121.2, 6.97, 7.919, 47.22, 0.3977, 0.01, 0.0, 0, 3.0),
    (121.2, 6.97, 7.919, 47.22, 0.3977, 0.01, 0.0, 0, 8.0),
    (121.2, 6.97, 1.052, 2.288, 0.1164, 0.01, 0.02, 1, 0.8),
    (2.0, 0.0, 4.0, 0.5, 1.0, 0.05, 0.0, 2, 0.3),
])
def test_lateral_margins_match_brentq_on_the_closed_form(b, a, kp, ki, kd, h, tf, delay,
                                                         lateral):
    expected = reference_margins(b, a, kp, ki, kd, h, tf, delay, lateral)
    result = margins_of(pid_loop(b, a, kp, ki, kd, h, tf=tf, delay=delay, lateral=lateral))
    assert expected['gain_crossings'] == 1
    for key in ('gain_margin', 'phase_crossover_rad_s', 'phase_margin_deg', 'crossover_rad_s'):
        assert result[key] == pytest.approx(expected[key], rel=1e-5), key
    assert result['delay_margin_s'] == pytest.approx(
        math.radians(expected['phase_margin_deg']) / expected['crossover_rad_s'], rel=1e-5)


@pytest.mark.parametrize('preset', ['default', 'realistic'])
@pytest.mark.parametrize('gains', [SMALL, PAPER_ABC, [3.127, 4.021, 0.8103, 1.052, 2.288, 0.1164]])
def test_k_lat_zero_gives_todays_margins_exactly(preset, gains):
    scenario = load_scenario(preset)
    today = loop_margins(scenario, gains)
    assert loop_margins(scenario, [*gains, 0.0]) == today
    assert today['azimuth']['lateral_crossover_rad_s'] == 0.0
    # six gains take the scenario's lateral_gain; a seventh overrides it
    steered = scenario_with(preset, controller={'lateral_gain': 2.0})
    assert loop_margins(steered, [*gains, 0.0]) == today
    assert loop_margins(steered, gains) == loop_margins(scenario, [*gains, 2.0])
    assert loop_margins(steered, gains) != today
    assert closed_loop_pole_modulus(steered, gains) == closed_loop_pole_modulus(
        scenario, [*gains, 2.0])


def test_the_path_speed_is_the_largest_reference_speed():
    circle = scenario_with(trajectory={'v': 0.7})
    assert path_speed(circle) == pytest.approx(0.7, rel=1e-12)
    sine = load_scenario(shape='sine')
    assert path_speed(sine) == pytest.approx(math.sqrt(1.0 + (2.0 * math.pi / 5.0) ** 2),
                                             rel=1e-12)  # at t = 0, x_d = t, y_d = sin(.)
    for scenario, speed in ((circle, 0.7), (sine, path_speed(sine))):
        b_th, a_th = loop_plants(scenario)['azimuth']
        azimuth = loop_margins(scenario, [*SMALL, 1.5])['azimuth']
        expected = margins_of(pid_loop(b_th, a_th, 5.0, 0.0, 0.5, scenario.control_dt,
                                       lateral=1.5 * speed))
        assert azimuth['phase_margin_deg'] == pytest.approx(expected['phase_margin_deg'],
                                                            rel=1e-12)
        assert azimuth['lateral_crossover_rad_s'] == pytest.approx(1.5 * speed, rel=1e-12)
        assert loop_margins(scenario, [*SMALL, 1.5])['velocity'] == loop_margins(
            scenario, SMALL)['velocity']  # the distance loop is unchanged


def test_the_lateral_loop_costs_phase_as_k_lat_grows():
    scenario = load_scenario('default')
    gains = [41.40, 193.74, 2.948, 7.919, 47.22, 0.3977]  # the rule's PID on the circle
    phases = [loop_margins(scenario, [*gains, k])['azimuth']['phase_margin_deg']
              for k in (0.0, 0.5, 2.0, 5.0, 10.0)]
    assert all(later < earlier for earlier, later in zip(phases, phases[1:]))
    crossover = loop_margins(scenario, gains)['azimuth']['crossover_rad_s']
    # at k_lat v well below the crossover the zero costs about atan(k_lat v / w_c) of phase
    lost = phases[0] - loop_margins(scenario, [*gains, 0.5])['azimuth']['phase_margin_deg']
    assert lost == pytest.approx(math.degrees(math.atan(0.5 / crossover)), rel=0.3)


@pytest.mark.parametrize('lateral_gain', [0.5, 1.0, 2.0, 3.0])
def test_the_linearised_lateral_mode_is_how_fast_the_episode_returns_to_the_path(lateral_gain):
    """
    The slowest pole of the closed azimuth loop with k_lat is the lateral mode, near -k_lat v.

    The model's episode (nonlinear, coupled, RK4) started 2 cm beside the circle returns to
    it at that rate: the loop the margins are computed on is the one the robot has.
    """
    from diffdrive_pid.core.episode import EpisodeRunner
    from diffdrive_pid.tuning.margins import loop_arguments
    gains = [41.40, 193.74, 2.948, 7.919, 47.22, 0.3977, lateral_gain]  # the rule's PID
    scenario = load_scenario('default', shape='circle')
    b, a, kp, ki, kd, h, tf, delay, lateral = dict(loop_arguments(scenario, gains))['azimuth']
    assert lateral == pytest.approx(lateral_gain * scenario.trajectory.v)
    num, den = pid_loop_polynomials(b, a, kp, ki, kd, h, tf, delay, lateral)
    rates = -np.log(np.abs(np.roots(np.polyadd(den, num)))) / h
    slowest = float(rates.min())
    assert slowest == pytest.approx(lateral, rel=0.02)
    assert np.sort(rates)[1] > 3.0 * slowest  # the azimuth modes are far faster
    offset = scenario_with(initial_offset={'y': 0.02})
    traces = EpisodeRunner(offset).run([gains], traces=True).traces
    cross = (-traces['e_x'][0] * np.sin(traces['theta_d'][0])
             + traces['e_y'][0] * np.cos(traces['theta_d'][0]))
    t = traces['t'][0]
    window = (t > 0.5) & (t < 2.0)
    decay = -np.polyfit(t[window], np.log(np.abs(cross[window])), 1)[0]
    assert decay == pytest.approx(slowest, rel=0.05)  # measured: within 0.5 %


def test_bad_lateral_gains_are_value_errors():
    scenario = load_scenario('default')
    for gains in (SMALL[:5], [*SMALL, 1.0, 1.0], [*SMALL, -1.0], [*SMALL, math.nan]):
        with pytest.raises(ValueError):
            loop_margins(scenario, gains)
    with pytest.raises(ValueError):
        pid_loop_polynomials(1.0, 0.0, 1.0, 0.0, 0.0, 0.01, lateral=-0.5)


@pytest.mark.parametrize('integrators', [1, 2])
def test_the_zoh_is_python_controls_sample_system(integrators):
    """The numpy hold (expm of the state space) is control.sample_system's, to 1e-12."""
    from diffdrive_pid.tuning.margins import _zoh_polynomials
    rng = np.random.default_rng(11)
    for _ in range(30):
        b, a = 10 ** rng.uniform(-1, 3), float(rng.choice([0.0, 10 ** rng.uniform(-3, 2)]))
        h = float(rng.choice([0.001, 0.005, 0.01, 0.02]))
        sampled = control.sample_system(control.tf([b], [1.0, a] + [0.0] * integrators), h,
                                        method='zoh')
        num, den = _zoh_polynomials(b, a, h, integrators)
        theirs_num, theirs_den = sampled.num[0][0], sampled.den[0][0]
        assert len(num) == len(theirs_num) and len(den) == len(theirs_den)
        np.testing.assert_allclose(den, theirs_den, rtol=0, atol=1e-12)
        np.testing.assert_allclose(num, theirs_num, rtol=1e-12,
                                   atol=1e-12 * np.max(np.abs(theirs_num)))


def test_loop_margins_are_those_of_python_controls_loop():
    """Margins of the numpy loop equal those of the loop python-control builds, to 1e-9."""
    from diffdrive_pid.tuning.margins import pid_polynomials
    rng = np.random.default_rng(12)
    scenario = load_scenario('realistic')
    compared = 0
    for _ in range(40):
        name = 'azimuth' if rng.random() < 0.5 else 'velocity'
        b, a = loop_plants(scenario)[name]
        kp, ki, kd = 10 ** rng.uniform(-2, 1.5, 3)
        h, tf, delay = 0.01, float(rng.choice([0.0, 0.02])), int(rng.integers(0, 3))
        lateral = float(rng.choice([0.0, 10 ** rng.uniform(-1, 0.5)])) if name == 'azimuth' \
            else 0.0
        ours = margins_of(pid_loop(b, a, kp, ki, kd, h, tf=tf, delay=delay, lateral=lateral))
        plant = control.sample_system(control.tf([b], [1.0, a, 0.0]), h, method='zoh')
        plant_num, plant_den = plant.num[0][0], plant.den[0][0]
        if lateral:  # ZOH[G] + k_lat v ZOH[G / s] over the latter's denominator, (z - 1) den
            integrated = control.sample_system(control.tf([b], [1.0, a, 0.0, 0.0]), h,
                                               method='zoh')
            plant_num = np.polyadd(np.polymul(plant_num, [1.0, -1.0]),
                                   lateral * integrated.num[0][0])
            plant_den = integrated.den[0][0]
        pid_num, pid_den = pid_polynomials(kp, ki, kd, h, tf)
        num = np.polymul(pid_num, plant_num)
        den = np.concatenate([np.polymul(pid_den, plant_den), np.zeros(delay)])
        theirs = margins_of(control.tf(num / den[0], den / den[0], h))  # python-control's hold
        assert ours['stable'] == theirs['stable']
        for key in ('gain_margin', 'phase_margin_deg', 'delay_margin_s', 'crossover_rad_s',
                    'phase_crossover_rad_s', 'max_pole_modulus'):
            if math.isfinite(theirs[key]):
                assert ours[key] == pytest.approx(theirs[key], rel=1e-9, abs=1e-12), key
            else:
                assert not math.isfinite(ours[key]), key
        compared += ours['stable']
    assert compared > 10
