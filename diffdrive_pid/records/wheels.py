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
A recording's wheels as ``core.identify.WheelRecording``: what identification reads.

``/joint_states`` gives the wheels' speeds and efforts (``right_wheel_joint``,
``left_wheel_joint``; an effort stamped ``t`` is taken as the torque applied from ``t`` to
the next stamp, as the simulator nodes and ``excite`` publish it), ``/odom`` the poses at
the same stamps (matched by stamp, interpolated where the stamps differ). Messages are put in
stamp order, never arrival order; a recording of several episodes (the stamps start over)
gives its longest one.
"""

from __future__ import annotations

import os
from typing import Any

from diffdrive_pid.core.identify import IdentificationError, WheelRecording
from diffdrive_pid.records.decode import read_pose, stamp_of
from diffdrive_pid.records.names import RECORDED, WHEEL_JOINTS
from diffdrive_pid.records.reader import RecordReader
import numpy as np

JOINTS_TOPIC = RECORDED['joint_states']
ODOM_TOPIC = RECORDED['odom']


def _wheels(msg: Any) -> tuple[int, float, float, float, float]:
    names = list(msg.name)
    missing = [joint for joint in WHEEL_JOINTS if joint not in names]
    if missing:
        raise IdentificationError(f'{JOINTS_TOPIC} has no {", ".join(missing)} (names '
                                  f'{names[:4]!r})')
    right, left = names.index(WHEEL_JOINTS[0]), names.index(WHEEL_JOINTS[1])
    for field in ('velocity', 'effort'):
        if len(getattr(msg, field)) <= max(right, left):
            raise IdentificationError(f'{JOINTS_TOPIC} messages have no {field} of the wheels: '
                                      'identification needs their speeds and efforts')
    return (stamp_of(msg.header), float(msg.velocity[right]), float(msg.velocity[left]),
            float(msg.effort[right]), float(msg.effort[left]))


def _longest_episode(stamps: np.ndarray) -> slice:
    """Return the longest run of increasing stamps (the stamps start over at a reset)."""
    breaks = np.flatnonzero(np.diff(stamps) <= 0) + 1
    edges = np.concatenate([[0], breaks, [len(stamps)]])
    longest = int(np.argmax(np.diff(edges)))
    return slice(int(edges[longest]), int(edges[longest + 1]))


def read_wheel_recording(path: str | os.PathLike) -> tuple[WheelRecording, list[str]]:
    """Return the recording's wheels and poses, and warnings (one line each), or raise."""
    reader = RecordReader(path)
    if not reader.known:
        reader.scan()
    warnings = [reader.warning] if reader.warning else []
    if not reader.message_counts.get(JOINTS_TOPIC):
        raise IdentificationError(f'{reader.path}: no messages on {JOINTS_TOPIC} '
                                  "(identification needs the wheels' speeds and efforts)")
    joints = np.array([_wheels(item.message) for item in reader.messages([JOINTS_TOPIC])],
                      dtype=float)
    joints = joints[np.argsort(joints[:, 0], kind='stable')]
    episode = _longest_episode(joints[:, 0])
    if episode != slice(0, len(joints)):
        used = episode.stop - episode.start
        warnings.append(f'the stamps start over: the longest episode ({used} of '
                        f'{len(joints)} samples) is used')
    joints = joints[episode]
    pose = None
    if reader.message_counts.get(ODOM_TOPIC):
        pose, joints = _poses_at(reader, joints)
    else:
        warnings.append(f'no {ODOM_TOPIC}: the poses are not compared')
    t = (joints[:, 0] - joints[0, 0]) / 1e9
    return WheelRecording(t, joints[:, 1:3], joints[:, 3:5], pose), warnings


def _poses_at(reader: RecordReader, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the poses at the joint stamps inside the odometry's span, and those joints."""
    poses = np.array([read_pose(item.message) for item in reader.messages([ODOM_TOPIC])],
                     dtype=float)
    poses = poses[np.argsort(poses[:, 0], kind='stable')]
    stamps, unique = np.unique(poses[:, 0], return_index=True)
    poses = poses[unique]
    inside = (joints[:, 0] >= stamps[0]) & (joints[:, 0] <= stamps[-1])
    joints = joints[inside]
    if len(joints) == 0:
        raise IdentificationError(f'{ODOM_TOPIC} and {JOINTS_TOPIC} share no stamps')
    yaw = np.unwrap(poses[:, 3])
    pose = np.column_stack([np.interp(joints[:, 0], stamps, poses[:, i])
                            for i in (1, 2)] + [np.interp(joints[:, 0], stamps, yaw)])
    return pose, joints
