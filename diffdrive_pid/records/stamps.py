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
Stamps and yaw as the node graph writes them: integer nanoseconds on a grid, quaternions.

Control step ``j`` of period ``h`` is stamped ``round(j h 1e9)`` ns (:func:`stamp_ns`); a
sample is found by its integer stamp (:func:`step_index`), never by a float time.
"""

from __future__ import annotations

import math


def stamp_ns(index: int, period: float) -> int:
    """Return the stamp of step ``index`` of ``period`` seconds: ``round(index period 1e9)``."""
    return int(round(index * period * 1e9))


def step_index(stamp: int, period: float, tolerance_ns: int = 0) -> int | None:
    """
    Return ``j`` if ``stamp`` is ``stamp_ns(j, period)``, else ``None`` (off the grid).

    ``tolerance_ns`` accepts a stamp that far from the grid (a file written by another tool).
    """
    index = int(round(stamp / (period * 1e9)))
    if index < 0:
        return None
    if tolerance_ns:
        return index if abs(stamp - stamp_ns(index, period)) <= tolerance_ns else None
    return index if stamp_ns(index, period) == stamp else None


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """Return the quaternion ``(x, y, z, w)`` of a rotation by ``yaw`` about z."""
    half = 0.5 * yaw
    if math.isinf(half):  # a diverged state: NaN, as math.sin(nan) gives, not a ValueError
        return 0.0, 0.0, math.nan, math.nan
    return 0.0, 0.0, math.sin(half), math.cos(half)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Return the yaw in (-pi, pi] of a quaternion (roll and pitch ignored)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
