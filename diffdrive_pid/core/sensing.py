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
The pose the controller sees, one control step at a time (for the simulator node).

At control step ``j`` the controller sees the true state of step ``max(j - D, 0)``
(``D = sensing.delay_samples * substeps``) with ``Scenario.sensing_noise()[j]`` added to its
``[x, y, theta]``: the rule the batch kernel (``core.episode``) applies in its inner loop.
"""

from __future__ import annotations

from collections import deque

from diffdrive_pid.core.scenario import Scenario


class PoseSensor:
    """A delay line of true states plus the scenario's fixed noise sequence."""

    def __init__(self, scenario: Scenario) -> None:
        self.noise = scenario.sensing_noise()
        self.delay = scenario.delay_steps
        self.history: deque = deque(maxlen=self.delay + 1)

    def reset(self) -> None:
        """Forget the past states (a new episode)."""
        self.history.clear()

    def measure(self, step: int, state: tuple) -> tuple:
        """
        Take the true ``state`` of control step ``step``; return what the controller sees.

        ``state`` is ``(x, y, theta, *rest)``; the returned tuple has the same length, the
        noise added to the first three.
        """
        self.history.append(tuple(state))
        seen = self.history[0]
        noise = self.noise[step]
        return (seen[0] + noise[0], seen[1] + noise[1], seen[2] + noise[2]) + tuple(seen[3:])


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
