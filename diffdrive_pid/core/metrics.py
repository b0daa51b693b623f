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
"""

from __future__ import annotations

import math

from diffdrive_pid.core.control import robot_frame_errors
from numba import njit
import numpy as np

DIVERGENCE_DISTANCE = 10.0
DIVERGED_COST = 1.0e6
METRIC_KEYS = ('mse_x', 'mse_y', 'mse_theta', 'mse', 'mse_along', 'mse_lateral')
SUM_SIZE = 5  # sums of e_x^2, e_y^2, e_theta^2, e_along^2, e_lateral^2


@njit(cache=True, error_model='numpy')
def sample_diverged(error_x: float, error_y: float, error_theta: float) -> bool:
    """Return True if the position error is non-finite or above ``DIVERGENCE_DISTANCE``."""
    if not (math.isfinite(error_x) and math.isfinite(error_y) and math.isfinite(error_theta)):
        return True
    return error_x * error_x + error_y * error_y > DIVERGENCE_DISTANCE * DIVERGENCE_DISTANCE


@njit(cache=True, error_model='numpy')
def accumulate_sample(sums, error_x, error_y, error_theta, theta):
    """Add one sample's squared errors to ``sums`` (length ``SUM_SIZE``) in place."""
    along, lateral = robot_frame_errors(error_x, error_y, theta)
    sums[0] += error_x * error_x
    sums[1] += error_y * error_y
    sums[2] += error_theta * error_theta
    sums[3] += along * along
    sums[4] += lateral * lateral


@njit(cache=True, error_model='numpy')
def sums_from_traces(error_x, error_y, error_theta, theta):
    """Squared-error sums and the diverged sample index (-1 if none) of one recorded episode."""
    sums = np.zeros(SUM_SIZE)
    for k in range(error_x.shape[0]):
        if sample_diverged(error_x[k], error_y[k], error_theta[k]):
            return sums, k
        accumulate_sample(sums, error_x[k], error_y[k], error_theta[k], theta[k])
    return sums, -1


def ranking_cost(mse, diverged, t_diverged, t_end: float):
    """Return the optimizer's cost: the MSE, or ``DIVERGED_COST (2 - t_diverged / t_end)``."""
    return np.where(diverged, DIVERGED_COST * (2.0 - np.asarray(t_diverged, dtype=float) / t_end),
                    mse)


def record_cost(record: dict, t_end: float) -> float:
    """Return the optimizer's cost of one ``evaluate --json`` object."""
    diverged = record['diverged']
    return float(ranking_cost(np.nan if diverged else record['mse'], diverged,
                              record['t_diverged'] if diverged else np.nan, t_end))


def finalize(sums: np.ndarray, diverged_index: np.ndarray, n_samples: int, dt: float,
             t_end: float) -> dict[str, np.ndarray]:
    """Metric arrays for a batch from its sums (N, 5) and diverged indices (N,)."""
    sums = np.atleast_2d(sums)
    diverged = np.asarray(diverged_index) >= 0
    mean = sums / float(n_samples)
    out = {
        'mse_x': mean[:, 0], 'mse_y': mean[:, 1], 'mse_theta': mean[:, 2],
        'mse': (sums[:, 0] + sums[:, 1] + sums[:, 2]) / float(n_samples),
        'mse_along': mean[:, 3], 'mse_lateral': mean[:, 4],
    }
    for key in METRIC_KEYS:
        out[key] = np.where(diverged, np.nan, out[key])
    t_diverged = np.where(diverged, np.asarray(diverged_index) * dt, np.nan)
    out['diverged'] = diverged
    out['t_diverged'] = t_diverged
    out['cost'] = ranking_cost(out['mse'], diverged, t_diverged, t_end)
    return out


def metrics_record(metrics: dict[str, np.ndarray], index: int = 0) -> dict:
    """One candidate's metrics as the JSON-ready object of ``evaluate --json``."""
    diverged = bool(metrics['diverged'][index])
    record = {key: (None if diverged else float(metrics[key][index])) for key in METRIC_KEYS}
    record['diverged'] = diverged
    record['t_diverged'] = float(metrics['t_diverged'][index]) if diverged else None
    return record


def metrics_from_traces(error_x, error_y, error_theta, theta, dt: float, t_end: float) -> dict:
    """
    Return the ``evaluate --json`` object of one episode given as sampled traces.

    A trace that ends before ``t_end`` without a diverged sample is an error: the caller
    must hand over every sample.
    """
    arrays = [np.ascontiguousarray(a, dtype=float) for a in (error_x, error_y, error_theta, theta)]
    sums, index = sums_from_traces(*arrays)
    n_samples = int(round(t_end / dt)) + 1
    if index < 0 and arrays[0].shape[0] != n_samples:
        raise ValueError(f'expected {n_samples} samples, got {arrays[0].shape[0]}')
    return metrics_record(finalize(sums[None, :], np.array([index]), n_samples, dt, t_end))
