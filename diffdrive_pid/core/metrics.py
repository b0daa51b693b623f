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
The cost of eq 12, the reported metrics and the divergence rule.

``MSE = (1/Ns) sum_k (e_d^2 + e_theta^2)`` over the ``Ns = N + 1`` samples with the unsigned
``e_d``, which is ``mse_x + mse_y + mse_theta``. An episode whose position error exceeds
``DIVERGENCE_DISTANCE`` or turns non-finite is diverged: it has no MSE, and its optimizer cost
``DIVERGED_COST * (2 - t_diverged / t_end)`` ranks it below every finite episode (whose MSE is
below 10^2 + pi^2) and earlier divergence below later.

Effort (over the torques the plant applied, one pair per control step): ``peak_torque``
``max |tau|``, ``rms_torque`` ``sqrt(mean((tau_R^2 + tau_L^2)/2))``, ``torque_total_variation``
``sum |tau_k - tau_{k-1}|`` over both wheels, ``saturated_fraction`` (steps with a wheel at the
torque limit), and ``distance_error_sign_changes`` of the controller's ``e_d`` at the samples.
The cost of a finite episode is ``J = MSE + we mean(tau_R^2 + tau_L^2) + ws mean(dtau_R^2 +
dtau_L^2)`` (``cost.effort_weight``, ``cost.smoothness_weight``).

Converging to the path (MODEL.md), on the true pose against the reference of now:
``cross_track_rms`` ``sqrt(mean n^2)`` and ``cross_track_max`` ``max |n|`` over the samples
(``n`` is ``control.cross_track_error``), and the ``outcome``: ``diverged``; else ``lost`` when
``sqrt(e_x^2 + e_y^2) > cost.lost_distance`` at a sample with ``t >= cost.settle_time``; else
``limit_cycle`` when more than ``cost.max_saturated_fraction`` of the control steps with ``t >=
settle_time`` have a wheel at the torque limit; else ``tracked``. A clamp's output differs from
its input exactly when the output is at the limit, so "a wheel whose applied torque differs
from the controller's unclamped command" is counted from the applied torques alone, which is
what a recording holds too.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from diffdrive_pid.core.control import cross_track_error, robot_frame_errors
from diffdrive_pid.core.numba_cache import njit
from diffdrive_pid.core.parameters import CostParams, settle_indices
import numpy as np

if TYPE_CHECKING:
    from diffdrive_pid.core.scenario import Scenario

DIVERGENCE_DISTANCE = 10.0
DIVERGED_COST = 1.0e6
METRIC_KEYS = ('mse_x', 'mse_y', 'mse_theta', 'mse', 'mse_along', 'mse_lateral',
               'cross_track_rms', 'cross_track_max')
OUTCOMES = ('tracked', 'lost', 'limit_cycle', 'diverged')  # codes 0-3 of metrics['outcome']
OUTCOME_TRACKED, OUTCOME_LOST, OUTCOME_LIMIT_CYCLE, OUTCOME_DIVERGED = range(4)
EFFORT_KEYS = ('peak_torque', 'rms_torque', 'torque_total_variation', 'saturated_fraction',
               'distance_error_sign_changes')
# Accumulator layout: sums of e_x^2, e_y^2, e_theta^2, e_along^2, e_lateral^2, then the effort.
# Then the cross-track sums, and for t >= settle_time: the largest squared position error,
# the control steps with a wheel at the limit and all control steps.
(S_EFFORT, S_SMOOTH, S_VARIATION, S_PEAK, S_SATURATED, S_APPLIED, S_PREVIOUS_RIGHT,
 S_PREVIOUS_LEFT, S_SIGN_CHANGES, S_PREVIOUS_DISTANCE, S_CROSS_SQUARED, S_CROSS_MAX,
 S_SETTLED_DISTANCE, S_SETTLED_SATURATED, S_SETTLED_STEPS) = range(5, 20)
SUM_SIZE = 20
_COST = CostParams()  # the defaults of the outcome's thresholds


@njit(cache=True, error_model='numpy')
def sample_diverged(error_x: float, error_y: float, error_theta: float) -> bool:
    """Return True if the position error is non-finite or above ``DIVERGENCE_DISTANCE``."""
    if not (math.isfinite(error_x) and math.isfinite(error_y) and math.isfinite(error_theta)):
        return True
    return error_x * error_x + error_y * error_y > DIVERGENCE_DISTANCE * DIVERGENCE_DISTANCE


@njit(cache=True, error_model='numpy')
def accumulate_sample(sums, error_x, error_y, error_theta, theta, theta_d, settled):
    """
    Add one sample's squared errors to ``sums`` (length ``SUM_SIZE``) in place.

    ``theta_d`` is the reference heading (the cross-track error's path frame); ``settled``
    says the sample's ``t >= cost.settle_time``.
    """
    along, lateral = robot_frame_errors(error_x, error_y, theta)
    sums[0] += error_x * error_x
    sums[1] += error_y * error_y
    sums[2] += error_theta * error_theta
    sums[3] += along * along
    sums[4] += lateral * lateral
    cross = cross_track_error(error_x, error_y, theta_d)
    sums[S_CROSS_SQUARED] += cross * cross
    if abs(cross) > sums[S_CROSS_MAX]:
        sums[S_CROSS_MAX] = abs(cross)
    if settled:
        distance = error_x * error_x + error_y * error_y
        if distance > sums[S_SETTLED_DISTANCE]:
            sums[S_SETTLED_DISTANCE] = distance


@njit(cache=True, error_model='numpy')
def score_sample(sums, error_x, error_y, error_theta, theta, theta_d, distance_error, settled):
    """
    Score one sample: True if it diverged (``sums`` unchanged), else add it to ``sums``.

    The one per-sample rule of the batch kernel, the loop over any plant and recorded traces:
    the divergence check, ``accumulate_sample`` and ``accumulate_distance_error`` (of the
    controller's ``e_d``).
    """
    if sample_diverged(error_x, error_y, error_theta):
        return True
    accumulate_sample(sums, error_x, error_y, error_theta, theta, theta_d, settled)
    accumulate_distance_error(sums, distance_error)
    return False


@njit(cache=True, error_model='numpy')
def accumulate_torques(sums, tau_right, tau_left, saturation_limit, settled):
    """
    Add the torques applied over one control step to ``sums`` in place.

    ``settled`` says the step's ``t >= cost.settle_time`` (counted for the outcome).
    """
    if sums[S_APPLIED] > 0.0:
        delta_right = tau_right - sums[S_PREVIOUS_RIGHT]
        delta_left = tau_left - sums[S_PREVIOUS_LEFT]
        sums[S_SMOOTH] += delta_right * delta_right + delta_left * delta_left
        sums[S_VARIATION] += abs(delta_right) + abs(delta_left)
    sums[S_EFFORT] += tau_right * tau_right + tau_left * tau_left
    peak = max(abs(tau_right), abs(tau_left))
    if peak > sums[S_PEAK]:
        sums[S_PEAK] = peak
    saturated = saturation_limit > 0.0 and peak >= saturation_limit
    if saturated:
        sums[S_SATURATED] += 1.0
    sums[S_APPLIED] += 1.0
    if settled:
        sums[S_SETTLED_STEPS] += 1.0
        if saturated:
            sums[S_SETTLED_SATURATED] += 1.0
    sums[S_PREVIOUS_RIGHT] = tau_right
    sums[S_PREVIOUS_LEFT] = tau_left


@njit(cache=True, error_model='numpy')
def accumulate_distance_error(sums, distance_error):
    """Count a sign change of the controller's ``e_d`` (zeros are skipped over)."""
    if distance_error != 0.0:
        if distance_error * sums[S_PREVIOUS_DISTANCE] < 0.0:
            sums[S_SIGN_CHANGES] += 1.0
        sums[S_PREVIOUS_DISTANCE] = distance_error


@njit(cache=True, error_model='numpy')
def sums_from_traces(error_x, error_y, error_theta, theta, distance_error, torques,
                     saturation_limit, settle_sample, settle_step):
    """
    Return the sums and the diverged sample index (-1 if none) of one recorded episode.

    ``torques`` (M, 2) are the applied torques of the control steps before the first
    diverged sample (all of them for a complete episode); samples from ``settle_sample`` and
    control steps from ``settle_step`` on are settled (``Scenario.settle_indices``). The
    reference heading is ``theta + e_theta`` (``e_theta = wrap(theta_d - theta)``).
    """
    sums = np.zeros(SUM_SIZE)
    for j in range(torques.shape[0]):
        accumulate_torques(sums, torques[j, 0], torques[j, 1], saturation_limit,
                           j >= settle_step)
    for k in range(error_x.shape[0]):
        if score_sample(sums, error_x[k], error_y[k], error_theta[k], theta[k],
                        theta[k] + error_theta[k], distance_error[k], k >= settle_sample):
            return sums, k
    return sums, -1


def ranking_cost(mse, diverged, t_diverged, t_end: float):
    """Return the optimizer's cost: the MSE, or ``DIVERGED_COST (2 - t_diverged / t_end)``."""
    return np.where(diverged, DIVERGED_COST * (2.0 - np.asarray(t_diverged, dtype=float) / t_end),
                    mse)


def record_cost(record: dict, t_end: float) -> float:
    """Return the optimizer's cost of one ``evaluate --json`` object."""
    diverged = record['diverged']
    return float(ranking_cost(np.nan if diverged else record['mse'] + record['effort_cost'],
                              diverged, record['t_diverged'] if diverged else np.nan, t_end))


def finalize(sums: np.ndarray, diverged_index: np.ndarray, n_samples: int, dt: float,
             t_end: float, effort_weight: float = 0.0, smoothness_weight: float = 0.0,
             lost_distance: float = _COST.lost_distance,
             max_saturated_fraction: float = _COST.max_saturated_fraction
             ) -> dict[str, np.ndarray]:
    """Metric arrays for a batch from its sums (N, ``SUM_SIZE``) and diverged indices (N,)."""
    sums = np.atleast_2d(sums)
    diverged = np.asarray(diverged_index) >= 0
    mean = sums / float(n_samples)
    out = {
        'mse_x': mean[:, 0], 'mse_y': mean[:, 1], 'mse_theta': mean[:, 2],
        'mse': (sums[:, 0] + sums[:, 1] + sums[:, 2]) / float(n_samples),
        'mse_along': mean[:, 3], 'mse_lateral': mean[:, 4],
        'cross_track_rms': np.sqrt(mean[:, S_CROSS_SQUARED]),
        'cross_track_max': sums[:, S_CROSS_MAX].copy(),
    }
    for key in METRIC_KEYS:
        out[key] = np.where(diverged, np.nan, out[key])
    t_diverged = np.where(diverged, np.asarray(diverged_index) * dt, np.nan)
    applied = sums[:, S_APPLIED]
    with np.errstate(invalid='ignore', divide='ignore'):
        mean_effort = sums[:, S_EFFORT] / applied
        mean_smooth = np.where(applied > 1, sums[:, S_SMOOTH] / (applied - 1), 0.0)
        out['rms_torque'] = np.sqrt(mean_effort / 2.0)
        out['saturated_fraction'] = sums[:, S_SATURATED] / applied
    out['peak_torque'] = np.where(applied > 0, sums[:, S_PEAK], np.nan)
    out['torque_total_variation'] = sums[:, S_VARIATION].copy()
    out['distance_error_sign_changes'] = sums[:, S_SIGN_CHANGES].copy()
    effort = np.zeros(len(applied))
    if effort_weight:
        effort = effort + effort_weight * mean_effort
    if smoothness_weight:
        effort = effort + smoothness_weight * mean_smooth
    out['effort_cost'] = np.where(diverged, np.nan, effort)
    out['diverged'] = diverged
    out['t_diverged'] = t_diverged
    out['cost'] = ranking_cost(out['mse'] + effort, diverged, t_diverged, t_end)
    steps = sums[:, S_SETTLED_STEPS]
    with np.errstate(invalid='ignore', divide='ignore'):
        settled_saturated = np.where(steps > 0, sums[:, S_SETTLED_SATURATED] / steps, 0.0)
    lost = np.sqrt(sums[:, S_SETTLED_DISTANCE]) > lost_distance
    out['outcome'] = np.where(diverged, OUTCOME_DIVERGED, np.where(
        lost, OUTCOME_LOST, np.where(settled_saturated > max_saturated_fraction,
                                     OUTCOME_LIMIT_CYCLE, OUTCOME_TRACKED)))
    return out


def scenario_finalize(sums: np.ndarray, diverged_index: np.ndarray,
                      scenario: Scenario) -> dict[str, np.ndarray]:
    """``finalize`` with a scenario's samples, period, duration, weights and thresholds."""
    cost = scenario.cost
    return finalize(sums, diverged_index, scenario.n_steps + 1, scenario.sampling.dt,
                    scenario.trajectory.t_end, cost.effort_weight, cost.smoothness_weight,
                    cost.lost_distance, cost.max_saturated_fraction)


def metrics_record(metrics: dict[str, np.ndarray], index: int = 0) -> dict:
    """One candidate's metrics as the JSON-ready object of ``evaluate --json``."""
    diverged = bool(metrics['diverged'][index])
    record = {key: (None if diverged else float(metrics[key][index])) for key in METRIC_KEYS}
    record['effort_cost'] = None if diverged else float(metrics['effort_cost'][index])
    for key in EFFORT_KEYS:
        value = float(metrics[key][index])
        record[key] = value if math.isfinite(value) else None
    record['distance_error_sign_changes'] = int(metrics['distance_error_sign_changes'][index])
    record['diverged'] = diverged
    record['t_diverged'] = float(metrics['t_diverged'][index]) if diverged else None
    record['outcome'] = OUTCOMES[int(metrics['outcome'][index])]
    return record


def metrics_from_traces(error_x, error_y, error_theta, theta, dt: float, t_end: float,
                        distance_error=None, torques=None, saturation_limit: float = 0.0,
                        effort_weight: float = 0.0, smoothness_weight: float = 0.0,
                        cost: CostParams = _COST, control_dt: float | None = None) -> dict:
    """
    Return the ``evaluate --json`` object of one episode given as sampled traces.

    ``distance_error`` is the controller's ``e_d`` per sample, ``torques`` (M, 2) the applied
    torques of every control step before the first diverged sample (see
    ``sums_from_traces``); without them the effort metrics are those of no torque at all. A
    trace that ends before ``t_end`` without a diverged sample is an error: the caller must
    hand over every sample. ``cost`` gives the outcome's thresholds (its weights are the two
    arguments), ``control_dt`` the period of the torques' control steps (default ``dt``).
    """
    arrays = [np.ascontiguousarray(a, dtype=float) for a in (error_x, error_y, error_theta, theta)]
    n = arrays[0].shape[0]
    distance = (np.zeros(n) if distance_error is None
                else np.ascontiguousarray(distance_error, dtype=float))
    applied = (np.zeros((0, 2)) if torques is None
               else np.ascontiguousarray(np.reshape(torques, (-1, 2)), dtype=float))
    settle_sample, settle_step = settle_indices(cost.settle_time, dt, control_dt or dt)
    sums, index = sums_from_traces(*arrays, distance, applied, float(saturation_limit),
                                   settle_sample, settle_step)
    n_samples = int(round(t_end / dt)) + 1
    if index < 0 and n != n_samples:
        raise ValueError(f'expected {n_samples} samples, got {n}')
    return metrics_record(finalize(sums[None, :], np.array([index]), n_samples, dt, t_end,
                                   effort_weight, smoothness_weight, cost.lost_distance,
                                   cost.max_saturated_fraction))
