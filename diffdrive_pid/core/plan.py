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
A ``nav_msgs/Path`` as a path to track: the ``path`` shape, and the trajectory node's input.

A plan is its poses' positions in a frame and their stamps. :func:`plan_points` accepts one in
the ``odom`` frame (REP-105: the frame the controller tracks in; a plan in ``map`` must be
transformed first) and returns what ``core.paths.spline`` takes: the points, and the poses'
times from the first when their stamps differ (strictly increasing), else ``None`` (a Nav2 plan
stamps every pose with the time it was made). :func:`read_plan` takes the last
``nav_msgs/msg/Path`` on a topic of an MCAP recording, decoded by ``core.cdr``. Every refusal is
one ``UsageError`` line that names the reason.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from typing import Any

from diffdrive_pid.core.cdr import decode_cdr, DecodeError
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.paths import MAX_FILE_BYTES, MAX_POINTS
import numpy as np

PATH_TYPE = 'nav_msgs/msg/Path'
PLAN_FRAME = 'odom'


@dataclass(frozen=True)
class Plan:
    """The poses of a ``nav_msgs/Path``: its frame, positions (N, 2) and stamps [ns]."""

    frame_id: str
    points: np.ndarray
    stamps_ns: np.ndarray
    pose_frames: tuple = ()  # the poses' own header frames that are not empty


def plan_of(message: Any) -> Plan:
    """Return the ``Plan`` of a ``nav_msgs/Path`` (an rclpy or a ``rosbags`` message)."""
    poses = message.poses
    if len(poses) > MAX_POINTS:
        raise UsageError(f'a path of {len(poses):,} poses is more than {MAX_POINTS:,}')
    points = np.array([(pose.pose.position.x, pose.pose.position.y) for pose in poses],
                      dtype=float).reshape(-1, 2)
    stamps = np.array([int(pose.header.stamp.sec) * 1_000_000_000 + int(pose.header.stamp.nanosec)
                       for pose in poses], dtype=np.int64)
    frames = tuple(sorted({pose.header.frame_id for pose in poses} - {''}))
    return Plan(message.header.frame_id, points, stamps, frames)


def plan_points(plan: Plan, frame: str = PLAN_FRAME) -> tuple[np.ndarray, np.ndarray | None]:
    """
    Return ``(points, times or None)`` of a plan in ``frame``, or raise ``UsageError``.

    Refused: another frame (the path's or a pose's), fewer than 2 or more than ``MAX_POINTS``
    poses, stamps that differ but do not increase. ``core.paths.spline`` checks the points.
    """
    if plan.frame_id != frame or any(name != frame for name in plan.pose_frames):
        other = plan.frame_id if plan.frame_id != frame else plan.pose_frames[0]
        raise UsageError(f'the path is in frame {other!r}, not {frame!r} (the frame the '
                         f'controller tracks in; transform it first)')
    count = len(plan.points)
    if count < 2:
        raise UsageError(f'a path needs at least 2 poses, got {count}')
    if count > MAX_POINTS:
        raise UsageError(f'a path of {count:,} poses is more than {MAX_POINTS:,}')
    stamps = plan.stamps_ns
    if (stamps == stamps[0]).all():
        return plan.points, None
    steps = np.diff(stamps)
    if (steps <= 0).any():
        index = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise UsageError(f"the path's pose stamps do not increase: pose {index} is stamped "
                         f'{(stamps[index] - stamps[0]) * 1e-9:.9g} s after the first, pose '
                         f'{index - 1} {(stamps[index - 1] - stamps[0]) * 1e-9:.9g} s')
    return plan.points, (stamps - stamps[0]) * 1e-9


def read_plan(file: str, topic: str) -> Plan:
    """Return the last ``nav_msgs/msg/Path`` on ``topic`` in the MCAP recording ``file``."""
    from mcap.reader import make_reader  # here: only the path shape reads recordings

    where = f'trajectory.file {file!r}'
    last, types = None, set()
    try:
        if not os.path.isfile(file):
            raise UsageError(f'{where}: not a file')
        with open(file, 'rb') as stream:
            if stream.read(8) != b'\x89MCAP0\r\n':
                raise UsageError(f'{where} is not an MCAP recording (the path shape reads '
                                 f'a nav_msgs/Path from one)')
            stream.seek(0)
            for schema, _channel, message in make_reader(stream).iter_messages(topics=[topic]):
                types.add(schema.name if schema is not None else '')
                last = message
    except OSError as error:
        raise UsageError(f'{where}: {error.strerror or error}') from None
    except UsageError:
        raise
    except Exception as error:  # noqa: B902 (mcap raises plain exceptions on bad bytes)
        raise UsageError(f'{where} is not a readable MCAP recording: {error}') from None
    if last is None:
        raise UsageError(f'{where} has no messages on trajectory.topic {topic!r}')
    if types != {PATH_TYPE}:
        raise UsageError(f'{where}: {topic} holds {", ".join(sorted(types))}, not {PATH_TYPE}')
    if len(last.data) > MAX_FILE_BYTES:  # 10,000 poses are about 1 MB
        raise UsageError(f'{where}: the last {topic} message is larger than '
                         f'{MAX_FILE_BYTES // 1_000_000} MB (more than {MAX_POINTS:,} poses)')
    try:
        return plan_of(decode_cdr(last.data, PATH_TYPE))
    except DecodeError as error:
        raise UsageError(f'{where}: the last {topic} message does not decode: {error}') from None
