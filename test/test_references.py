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

"""The reference trajectories: eqs 15 and 16 in closed form, their speed and turn rate."""

import math

from diffdrive_pid.core.references import reference, REFERENCES, TrajectoryParams
import numpy as np
import pytest

FINE_DT = 1e-4


def fine_samples(params: TrajectoryParams):
    """Return the reference on a fine grid over ``[0, t_end]``."""
    return reference(params, np.arange(int(round(params.t_end / FINE_DT)) + 1) * FINE_DT)


def path_speed_and_heading(samples):
    """Return ``|d(x, y)/dt|``, the path heading and ``d theta_d / dt`` by finite differences."""
    dx = np.gradient(samples.x, FINE_DT, edge_order=2)
    dy = np.gradient(samples.y, FINE_DT, edge_order=2)
    dtheta = np.gradient(np.unwrap(samples.theta), FINE_DT, edge_order=2)
    return np.hypot(dx, dy), np.arctan2(dy, dx), dtheta


def test_registry_has_the_two_paper_shapes():
    assert {'circle', 'sine'} <= set(REFERENCES)


@pytest.mark.parametrize('params', [TrajectoryParams(),
                                    TrajectoryParams(t_end=8.0, v=0.5, scale=2.0)])
def test_circle_is_eq15(params):
    t = np.linspace(0.0, params.t_end, 101)
    samples = reference(params, t)
    rate = 2 * math.pi * params.scale / params.t_end
    assert np.allclose(samples.theta, rate * t, rtol=0, atol=1e-13)
    assert np.allclose(samples.x, params.v / rate * np.sin(rate * t), rtol=0, atol=1e-13)
    assert np.allclose(samples.y, params.v / rate * (1 - np.cos(rate * t)), rtol=0, atol=1e-13)
    assert np.array_equal(samples.t, t)


def test_circle_radius_and_start():
    samples = reference(TrajectoryParams(), np.linspace(0.0, 5.0, 501))
    radius = np.hypot(samples.x, samples.y - 5.0 / (2 * math.pi))
    assert np.allclose(radius, 0.796, atol=5e-4)
    assert np.allclose(radius, 5.0 / (2 * math.pi), rtol=0, atol=1e-12)
    assert (samples.x[0], samples.y[0], samples.theta[0]) == (0.0, 0.0, 0.0)
    # one full turn in t_end: back at the start
    assert abs(samples.x[-1]) < 1e-12 and abs(samples.y[-1]) < 1e-12


@pytest.mark.parametrize('t_end', [5.0, 10.0])
def test_sine_is_eq16(t_end):
    params = TrajectoryParams(shape='sine', t_end=t_end)
    t = np.linspace(0.0, t_end, 101)
    samples = reference(params, t)
    phi = 2 * math.pi * t / t_end
    assert np.array_equal(samples.x, t)
    assert np.allclose(samples.y, np.sin(phi), rtol=0, atol=1e-14)
    assert np.allclose(samples.theta, np.arctan(2 * math.pi * np.cos(phi) / t_end), rtol=0,
                       atol=1e-14)


def test_sine_speed_is_not_one():
    params = TrajectoryParams(shape='sine')
    samples = reference(params, np.linspace(0.0, 5.0, 5001))
    assert samples.v.min() == pytest.approx(1.0, abs=1e-6)
    assert samples.v.max() == pytest.approx(1.61, abs=5e-3)
    assert samples.v.max() == pytest.approx(math.sqrt(1 + (2 * math.pi / 5) ** 2), rel=1e-12)


@pytest.mark.parametrize('params', [
    TrajectoryParams(), TrajectoryParams(t_end=8.0, v=0.5, scale=2.0),
    TrajectoryParams(shape='sine'), TrajectoryParams(shape='sine', t_end=10.0)])
def test_speed_turn_rate_and_heading_match_finite_differences(params):
    samples = fine_samples(params)
    speed, heading, turn_rate = path_speed_and_heading(samples)
    assert np.max(np.abs(speed - samples.v)) < 1e-6
    assert np.max(np.abs(turn_rate - samples.omega)) < 1e-5
    # theta_d is the direction of travel along the path
    heading_error = np.angle(np.exp(1j * (heading - samples.theta)))
    assert np.max(np.abs(heading_error)) < 1e-6


def test_scalar_time_gives_arrays_of_one():
    samples = reference(TrajectoryParams(shape='sine'), 1.25)
    assert samples.x.shape == (1,) and samples.v.shape == (1,)
    assert samples.y[0] == pytest.approx(1.0, abs=1e-15)
    assert samples.omega[0] == pytest.approx(-(2 * math.pi / 5) ** 2, rel=1e-12)
