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
The pose the controller sees, one control step at a time.

At control step ``j`` the controller sees the true state of step ``max(j - D, 0)``
(``D = sensing.delay_samples * substeps``) with ``Scenario.sensing_noise()[j]`` added to its
``[x, y, theta]``: the rule of the batch kernel (``core.episode``), the plant loop and the
simulator node, through one delay line (``delay_line_push``).
"""

from __future__ import annotations

from diffdrive_pid.core.scenario import Scenario
from numba import njit
import numpy as np


@njit(cache=True, error_model='numpy')
def delay_line_push(history, slot, step, x, y, theta, omega_right, omega_left):
    """
    Store the true state of control step ``step`` in the ring ``history``; return the row seen.

    ``history`` is ``(D + 1, 5)``: the true states of the last ``D + 1`` steps, written at
    ``slot``. Returns ``(source, next_slot)``: ``history[source]`` is the state of step
    ``max(step - D, 0)``, what the controller sees before the noise. Steps come in order from
    0; the one delay line of the batch kernel, the plant loop and the simulator node.
    """
    delay = history.shape[0] - 1
    history[slot, 0] = x
    history[slot, 1] = y
    history[slot, 2] = theta
    history[slot, 3] = omega_right
    history[slot, 4] = omega_left
    slot = slot + 1 if slot < delay else 0  # the oldest, step - D, is next
    source = slot if step >= delay else 0
    return source, slot


class PoseSensor:
    """The delay line of true states (``delay_line_push``) plus the fixed noise sequence."""

    def __init__(self, scenario: Scenario) -> None:
        self.noise = scenario.sensing_noise()
        self.delay = scenario.delay_steps
        self.history = np.zeros((self.delay + 1, 5))
        self.slot = 0

    def reset(self) -> None:
        """Forget the past states (a new episode)."""
        self.history[:] = 0.0
        self.slot = 0

    def measure(self, step: int, state: tuple) -> tuple:
        """
        Take the true ``state`` of control step ``step``; return what the controller sees.

        ``state`` is ``(x, y, theta, omega_R, omega_L)``; the returned tuple is the state of
        step ``max(step - D, 0)`` with the noise of step ``step`` added to the first three.
        """
        source, self.slot = delay_line_push(self.history, self.slot, step, *state)
        seen = self.history[source]
        noise = self.noise[step]
        return (float(seen[0] + noise[0]), float(seen[1] + noise[1]),
                float(seen[2] + noise[2]), float(seen[3]), float(seen[4]))


def pose_covariance(scenario: Scenario) -> list[float]:
    """
    Return the 6x6 row-major covariance of the sensed pose (x, y, z, roll, pitch, yaw).

    The noise of ``Scenario.sensing_noise``: variance ``pose_noise_stddev^2`` on x and y,
    ``yaw_noise_stddev^2`` on the yaw, independent; z, roll and pitch are exact (a planar
    robot). All zero without noise. The delay is not noise and does not appear here.
    """
    pose = scenario.sensing.pose_noise_stddev ** 2
    yaw = scenario.sensing.yaw_noise_stddev ** 2
    covariance = [0.0] * 36
    covariance[0] = covariance[7] = float(pose)
    covariance[35] = float(yaw)
    return covariance
