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
The SIMD kernel's stages of converging to the path (MODEL.md; ``core.fast_episode``).

Like ``core.fast_stages``' (loops of trip count ``BLOCK`` over a block's work array ``w``,
inlined into ``fast_episode._block``): ``fill_reference`` puts the reference of now (step
``j``) in the ``*_D`` rows and, with sensing, the one the controller compares its pose with in
the ``*_R`` rows (step ``max(j - delay, 0)`` under ``controller.delay_compensation:
reference_time``, else step ``j``), and the line of sight of
``control.controller_errors`` replaces the azimuth loop's error of every lane with ``k_lat >
0``: ``e_theta = wrap(theta_d,r + atan(k_lat n) - theta)`` with ``n = -e_x sin theta_d,r + e_y
cos theta_d,r``, of the true pose against the reference of now (``line_of_sight_true``) or of
the pose the controller sees against its reference (``line_of_sight_seen``). The atan is
``fast_math.atan`` (libm's would be a call per lane); the sin and cos of the reference heading
are libm's, computed once per scenario (``reference_rows``), as ``_episode`` computes them.
"""

from __future__ import annotations

import math

from diffdrive_pid.core.fast_math import atan, wrap
from diffdrive_pid.core.fast_stages import (BLOCK, COS_D, COS_R, ERROR_X, ERROR_Y, K_LAT,
                                            NOISE_THETA, NOISE_X, NOISE_Y, SEEN_THETA, SIN_D,
                                            SIN_R, THETA, THETA_D, THETA_R, X_D, X_R, Y_R)
from diffdrive_pid.core.numba_cache import njit
import numpy as np

NOW, SEEN = X_D, X_R  # the first of the five rows of either reference


@njit(cache=True, error_model='numpy')
def reference_rows(ref_x, ref_y, ref_theta):
    """Return the (5, steps) reference of a scenario: ``x_d, y_d, theta_d`` and libm's sin, cos."""
    rows = np.empty((5, ref_x.shape[0]))
    for j in range(ref_x.shape[0]):
        rows[0, j] = ref_x[j]
        rows[1, j] = ref_y[j]
        rows[2, j] = ref_theta[j]
        rows[3, j] = math.sin(ref_theta[j])
        rows[4, j] = math.cos(ref_theta[j])
    return rows


@njit(error_model='numpy', inline='always')
def fill_reference(w, ref, lanes, scenario, uniform, j, rows):
    """
    Put each lane's reference of step ``j`` (``reference_rows``' five) in rows ``rows + 0..4``.

    ``rows`` is ``NOW`` (the reference of now) or ``SEEN`` (the one the controller compares
    its pose with).
    """
    if uniform:
        for f in range(5):
            value = ref[scenario, f, j]
            for i in range(BLOCK):
                w[rows + f, i] = value
    else:
        for f in range(5):
            for i in range(BLOCK):
                w[rows + f, i] = ref[lanes[i], f, j]


@njit(error_model='numpy', inline='always')
def line_of_sight_true(w):
    """Without sensing: the line of sight of the true pose against the reference of now."""
    for i in range(BLOCK):
        k_lat = w[K_LAT, i]
        cross = -w[ERROR_X, i] * w[SIN_D, i] + w[ERROR_Y, i] * w[COS_D, i]
        sight = wrap(w[THETA_D, i] + atan(k_lat * cross) - w[THETA, i])
        w[SEEN_THETA, i] = sight if k_lat > 0.0 else w[SEEN_THETA, i]


@njit(error_model='numpy', inline='always')
def line_of_sight_seen(w, seen):
    """With sensing: the line of sight of the pose seen (``sensed_errors``') against ``*_R``."""
    for i in range(BLOCK):
        k_lat = w[K_LAT, i]
        error_x = w[X_R, i] - (seen[0, i] + w[NOISE_X, i])
        error_y = w[Y_R, i] - (seen[1, i] + w[NOISE_Y, i])
        theta = seen[2, i] + w[NOISE_THETA, i]
        cross = -error_x * w[SIN_R, i] + error_y * w[COS_R, i]
        sight = wrap(w[THETA_R, i] + atan(k_lat * cross) - theta)
        w[SEEN_THETA, i] = sight if k_lat > 0.0 else w[SEEN_THETA, i]
