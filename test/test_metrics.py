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

"""Eq 12's cost, the reported metrics and the divergence rule."""

import json
import math

from diffdrive_pid.core.metrics import (DIVERGED_COST, DIVERGENCE_DISTANCE, finalize, METRIC_KEYS,
                                        metrics_from_traces, metrics_record, SUM_SIZE)
from diffdrive_pid.core.parameters import CostParams
import numpy as np
import pytest

DT = 0.01
T_END = 5.0
SAMPLES = 501


def random_traces(seed: int = 0, scale: float = 0.1):
    """Return errors and headings of a plausible, finite episode."""
    rng = np.random.default_rng(seed)
    return (scale * rng.normal(size=SAMPLES), scale * rng.normal(size=SAMPLES),
            scale * rng.normal(size=SAMPLES), rng.uniform(-math.pi, math.pi, SAMPLES))


def test_metric_keys():
    assert METRIC_KEYS == ('mse_x', 'mse_y', 'mse_theta', 'mse', 'mse_along', 'mse_lateral',
                           'cross_track_rms', 'cross_track_max')


def test_metrics_from_traces_are_the_means_of_model_md():
    error_x, error_y, error_theta, theta = random_traces()
    record = metrics_from_traces(error_x, error_y, error_theta, theta, DT, T_END)
    assert record['diverged'] is False and record['t_diverged'] is None
    assert record['mse_x'] == pytest.approx(np.mean(error_x ** 2), rel=1e-12)
    assert record['mse_y'] == pytest.approx(np.mean(error_y ** 2), rel=1e-12)
    assert record['mse_theta'] == pytest.approx(np.mean(error_theta ** 2), rel=1e-12)
    # eq 12: mean of e_d^2 + e_theta^2 with the unsigned e_d, = mse_x + mse_y + mse_theta
    eq12 = np.mean(np.hypot(error_x, error_y) ** 2 + error_theta ** 2)
    assert record['mse'] == pytest.approx(eq12, rel=1e-12)
    assert record['mse'] == pytest.approx(record['mse_x'] + record['mse_y']
                                          + record['mse_theta'], rel=1e-14)
    along = error_x * np.cos(theta) + error_y * np.sin(theta)
    lateral = -error_x * np.sin(theta) + error_y * np.cos(theta)
    assert record['mse_along'] == pytest.approx(np.mean(along ** 2), rel=1e-12)
    assert record['mse_lateral'] == pytest.approx(np.mean(lateral ** 2), rel=1e-12)
    # MODEL.md: n = -e_x sin theta_d + e_y cos theta_d, theta_d = theta + e_theta (mod 2 pi)
    cross = -error_x * np.sin(theta + error_theta) + error_y * np.cos(theta + error_theta)
    assert record['cross_track_rms'] == pytest.approx(np.sqrt(np.mean(cross ** 2)), rel=1e-12)
    assert record['cross_track_max'] == pytest.approx(np.abs(cross).max(), rel=1e-12)
    settled = np.hypot(error_x, error_y)[100:]  # t >= settle_time 1 s
    assert record['outcome'] == ('lost' if settled.max() > 0.2 else 'tracked')
    json.dumps(record, allow_nan=False)


@pytest.mark.parametrize('bad_sample', [0, 137, SAMPLES - 1])
def test_large_position_error_diverges(bad_sample):
    error_x, error_y, error_theta, theta = random_traces()
    error_x[bad_sample] = 8.0
    error_y[bad_sample] = 6.1  # |e| just above 10 m
    record = metrics_from_traces(error_x, error_y, error_theta, theta, DT, T_END)
    assert record['diverged'] is True
    assert record['t_diverged'] == pytest.approx(bad_sample * DT)
    assert all(record[key] is None for key in METRIC_KEYS)
    json.dumps(record, allow_nan=False)


def test_ten_metres_exactly_is_not_diverged():
    error_x, error_y, error_theta, theta = random_traces()
    error_x[10], error_y[10] = DIVERGENCE_DISTANCE, 0.0
    record = metrics_from_traces(error_x, error_y, error_theta, theta, DT, T_END)
    assert record['diverged'] is False


@pytest.mark.parametrize('column', [0, 1, 2])
@pytest.mark.parametrize('value', [math.nan, math.inf])
def test_non_finite_errors_diverge(column, value):
    traces = list(random_traces())
    traces[column][42] = value
    record = metrics_from_traces(*traces, DT, T_END)
    assert record['diverged'] is True and record['t_diverged'] == pytest.approx(0.42)


def test_a_diverged_trace_may_end_at_the_divergence_but_a_finite_one_may_not():
    error_x, error_y, error_theta, theta = random_traces()
    error_x[99] = 11.0
    short = [a[:100] for a in (error_x, error_y, error_theta, theta)]
    assert metrics_from_traces(*short, DT, T_END)['t_diverged'] == pytest.approx(0.99)
    with pytest.raises(ValueError, match='expected 501 samples'):
        metrics_from_traces(*[a[:99] for a in (error_x, error_y, error_theta, theta)], DT,
                            T_END)


def test_diverged_cost_ranks_below_every_finite_cost_and_earlier_is_worse():
    worst_finite = DIVERGENCE_DISTANCE ** 2 + math.pi ** 2  # the largest finite MSE possible
    sums = np.zeros((5, SUM_SIZE))
    sums[0, 0] = worst_finite * SAMPLES
    sums[1, :3] = 1e-3, 2e-3, 3e-3
    index = np.array([-1, -1, 500, 250, 1])
    metrics = finalize(sums, index, SAMPLES, DT, T_END)
    cost = metrics['cost']
    assert cost[0] == pytest.approx(worst_finite) and cost[1] == pytest.approx(6e-3 / SAMPLES)
    assert np.all(cost[2:] > cost[0]) and cost[2] < cost[3] < cost[4]
    assert np.all(cost[2:] >= DIVERGED_COST)
    assert list(metrics['diverged']) == [False, False, True, True, True]
    assert np.allclose(metrics['t_diverged'][2:], [5.0, 2.5, 0.01])
    assert np.isnan(metrics['t_diverged'][:2]).all()
    for key in METRIC_KEYS:
        assert np.isnan(metrics[key][2:]).all()
    record = metrics_record(metrics, 3)
    assert record['diverged'] is True and record['t_diverged'] == pytest.approx(2.5)
    assert record['mse'] is None
    assert metrics_record(metrics, 1)['mse'] == pytest.approx(6e-3 / SAMPLES)


def outcome_of(error_x, torques=None, limit: float = 0.0, **cost) -> str:
    """Return the outcome of an episode with ``error_x`` along x, no other error."""
    zeros = np.zeros(SAMPLES)
    return metrics_from_traces(error_x, zeros, zeros, zeros, DT, T_END, zeros, torques, limit,
                               cost=CostParams(**cost))['outcome']


def test_an_episode_far_from_the_path_after_settling_is_lost():
    error_x = np.full(SAMPLES, 0.05)
    assert outcome_of(error_x) == 'tracked'
    error_x[300] = 0.21  # t = 3 s > settle_time, beyond lost_distance 0.2 m
    assert outcome_of(error_x) == 'lost'
    assert outcome_of(error_x, lost_distance=0.3) == 'tracked'
    early = np.full(SAMPLES, 0.05)
    early[:100] = 0.5  # t < 1 s: the robot may still be getting onto the path
    assert outcome_of(early) == 'tracked'
    assert outcome_of(early, settle_time=0.5) == 'lost'
    early[100] = 0.5  # t = settle_time itself is judged
    assert outcome_of(early) == 'lost'


def test_an_episode_riding_the_torque_limit_after_settling_is_a_limit_cycle():
    error_x = np.full(SAMPLES, 0.01)
    torques = np.full((SAMPLES - 1, 2), 0.1)
    torques[100:351, 0] = 0.25  # 251 of the 400 settled steps at the limit (> 0.5)
    assert outcome_of(error_x, torques, 0.25) == 'limit_cycle'
    assert outcome_of(error_x, torques, 0.25, max_saturated_fraction=0.7) == 'tracked'
    assert outcome_of(error_x, torques, 0.0) == 'tracked'  # no limit: nothing saturates
    torques[:] = 0.1
    torques[:100] = -0.25  # before settling: not counted
    assert outcome_of(error_x, torques, 0.25) == 'tracked'
    error_x[250] = 0.3  # lost wins over a limit cycle
    torques[100:351, 1] = -0.25
    assert outcome_of(error_x, torques, 0.25) == 'lost'


def test_a_diverged_episode_has_no_cross_track_metrics():
    error_x = np.full(SAMPLES, 0.01)
    error_x[200] = DIVERGENCE_DISTANCE + 1
    zeros = np.zeros(SAMPLES)
    record = metrics_from_traces(error_x, zeros, zeros, zeros, DT, T_END)
    assert record['outcome'] == 'diverged'
    assert record['cross_track_rms'] is None and record['cross_track_max'] is None
