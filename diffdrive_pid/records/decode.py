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
ROS 2 messages without ROS: CDR decoded by ``rosbags``, and the fields the graph's readers take.

``core.cdr.decode_cdr`` turns the CDR bytes of a message into ``rosbags``' message object (the
ROS 2 Jazzy type store: attribute names as in the ``.msg`` files, arrays as numpy arrays). The
readers below take such an object or an rclpy message alike (they only read attributes).
"""

from __future__ import annotations

import math
from typing import Any

from diffdrive_pid.records.names import (OUTCOME_KEYS, OUTCOME_STATUS, STAMP_PREFIX,
                                         WHEEL_JOINTS)
from diffdrive_pid.records.stamps import quaternion_to_yaw


class MessageError(ValueError):
    """A message that does not follow the graph's conventions."""


def stamp_of(header: Any) -> int:
    """Return the ``header.stamp`` of a message in integer nanoseconds."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def read_pose(msg: Any) -> tuple[int, float, float, float]:
    """Return ``(stamp_ns, x, y, yaw)`` of an ``Odometry`` or a ``PoseStamped``."""
    pose = msg.pose.pose if hasattr(msg.pose, 'pose') else msg.pose
    q = pose.orientation
    return (stamp_of(msg.header), pose.position.x, pose.position.y,
            quaternion_to_yaw(q.x, q.y, q.z, q.w))


def read_wheel_efforts(msg: Any) -> tuple[int, float, float]:
    """Return ``(stamp_ns, tau_right, tau_left)`` of a wheel ``JointState``, or raise."""
    names = list(msg.name)
    try:
        right, left = names.index(WHEEL_JOINTS[0]), names.index(WHEEL_JOINTS[1])
        return stamp_of(msg.header), float(msg.effort[right]), float(msg.effort[left])
    except (ValueError, IndexError):
        raise MessageError(f'expected the efforts of {", ".join(WHEEL_JOINTS)}, got names '
                           f'{names[:4]!r} and {len(msg.effort)} efforts') from None


def layout_labels(msg: Any) -> tuple[list[str], int | None]:
    """
    Return the element labels and the ``t_ns:`` stamp of a labelled MultiArray.

    The elements are the first dimension that is not a stamp (its label split at commas); a
    stamp label that is not an integer gives ``None``.
    """
    labels, stamp = [], None
    for dim in getattr(getattr(msg, 'layout', None), 'dim', []):
        if dim.label.startswith(STAMP_PREFIX):
            try:
                stamp = int(dim.label[len(STAMP_PREFIX):])
            except ValueError:
                stamp = None
        elif not labels:
            labels = [label.strip() for label in dim.label.split(',')]
    return labels, stamp


def read_outcome(msg: Any) -> dict:
    """
    Return an ``/episode/outcome`` message as a dict, or raise ``MessageError``.

    ``stamp`` (ns, the episode's end), ``level`` (the status level as an int), ``outcome``,
    ``code`` and ``number`` (ints), and ``mse``, ``cross_track_rms``, ``cross_track_max``
    (floats, ``None`` for ``nan``): the keys of ``names.OUTCOME_KEYS``.
    """
    statuses = [status for status in msg.status if status.name == OUTCOME_STATUS]
    if len(statuses) != 1:
        raise MessageError(f'expected one status named {OUTCOME_STATUS!r}, got '
                           f'{[status.name for status in msg.status][:4]!r}')
    status = statuses[0]
    values = {pair.key: pair.value for pair in status.values}
    if tuple(values) != OUTCOME_KEYS or values['outcome'] != status.message:
        raise MessageError(f'expected the values {", ".join(OUTCOME_KEYS)} and the message '
                           f'as the outcome, got {list(values)[:8]!r}')
    level = status.level
    out = {'stamp': stamp_of(msg.header),
           'level': level[0] if isinstance(level, (bytes, bytearray)) else int(level),
           'outcome': status.message}
    try:
        out.update({key: int(values[key]) for key in ('code', 'number')})
        for key in OUTCOME_KEYS[3:]:
            value = float(values[key])
            out[key] = None if math.isnan(value) else value
    except ValueError as error:
        raise MessageError(f'an outcome value is not a number: {error}') from None
    return out
