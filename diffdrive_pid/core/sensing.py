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
``[x, y, theta]``. The delay line is a ring of ``D + 1`` rows; ``delay_line_advance`` says
which row step ``j`` is written to and which one the controller reads: the one rule of the batch
kernel (``core.episode``), its SIMD specialisation (``core.fast_episode``), the loop over any
plant (``core.plant``, through ``PoseSensor``) and the simulator node (``PoseSensor``).
"""

from __future__ import annotations

from diffdrive_pid.core.numba_cache import njit
from diffdrive_pid.core.scenario import Scenario


@njit(cache=True, error_model='numpy')
def delay_line_advance(slot: int, step: int, delay: int) -> tuple[int, int]:
    """
    Step ``step``'s true state was just written to row ``slot`` of the ring; say what is next.

    The ring has ``delay + 1`` rows and steps come in order from 0 (row ``step % (delay +
    1)``). Returns ``(next_slot, source)``: the row step ``step + 1`` is written to, and the
    row the controller reads at step ``step``, which holds the state of step ``max(step -
    delay, 0)`` (row 0 until the ring is full).
    """
    next_slot = slot + 1 if slot < delay else 0  # the oldest row, step - delay, is next
    return next_slot, (next_slot if step >= delay else 0)


@njit(cache=True, error_model='numpy')
def compared_step(step: int, delay: int, compensate: bool) -> int:
    """
    Return the step whose reference the pose seen at ``step`` is compared with.

    Under ``controller.delay_compensation: reference_time`` (``compensate``) the step whose
    true state the controller sees, ``max(step - delay, 0)`` (MODEL.md, "Converging to the
    path"); else ``step`` itself. The one rule of both kernels, the loop over any plant and
    the controller node.
    """
    return max(step - delay, 0) if compensate else step


class PoseSensor:
    """The delay line of true states (``delay_line_advance``) plus the fixed noise sequence."""

    def __init__(self, scenario: Scenario) -> None:
        self.noise = scenario.sensing_noise()
        self.delay = scenario.delay_steps
        self.reset()

    def reset(self) -> None:
        """Forget the past states (a new episode)."""
        self.history: list[tuple] = [()] * (self.delay + 1)
        self.slot = 0

    def measure(self, step: int, state: tuple) -> tuple:
        """
        Take the true ``state`` of control step ``step``; return what the controller sees.

        ``state`` is ``(x, y, theta, *rest)``; the returned tuple has the same length, the
        noise added to the first three.
        """
        self.history[self.slot] = tuple(state)
        self.slot, source = _advance(self.slot, step, self.delay)
        seen = self.history[source]
        noise = self.noise[step]
        return (seen[0] + noise[0], seen[1] + noise[1], seen[2] + noise[2]) + tuple(seen[3:])


_advance = delay_line_advance.py_func  # from Python: the same rule, no dispatch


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
