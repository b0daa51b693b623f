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
One pass over a recording: the topics an analysis reads, reduced to arrays of what it uses.

:func:`read_samples` reads ``ANALYSIS_TOPICS`` in one pass of a ``RecordReader`` and keeps,
per message, its receive (log) time, its stamp and the few values the analysis uses: the
planar pose of ``/odom``, ``/simulator/ground_truth`` and ``/reference``; the wheel torques of
``/wheel_torques`` and the ``/joint_states`` efforts; the controller's ``e_d`` of
``/tracking_error``; the ``/tuner/progress`` rows and the last ``/reference_path``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import os
from pathlib import Path
from typing import Any, Callable

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.paths import FILE_SHAPES
from diffdrive_pid.core.scenario import Scenario, scenario_from_dict
from diffdrive_pid.records.decode import (layout_labels, MessageError, read_pose,
                                          read_wheel_efforts)
from diffdrive_pid.records.names import RECORDED, RUN_METADATA, TORQUE_LABELS
from diffdrive_pid.records.reader import RecordError, RecordReader
import numpy as np

POSE_TYPES = ('nav_msgs/msg/Odometry', 'geometry_msgs/msg/PoseStamped')
POSE_TOPICS = (RECORDED['odom'], RECORDED['ground_truth'], RECORDED['reference'])
PROGRESS_LABELS = ('iteration', 'evaluations', 'best_cost')
ANALYSIS_TOPICS = POSE_TOPICS + tuple(RECORDED[key] for key in (
    'joint_states', 'wheel_torques', 'tracking_error', 'progress', 'reference_path'))


@dataclass
class PoseSamples:
    """Stamped planar poses of one topic, in the order read."""

    log_time: np.ndarray  # int64 ns
    stamp: np.ndarray  # int64 ns
    pose: np.ndarray  # (n, 3): x, y, yaw


@dataclass
class StampedValues:
    """Messages of one topic: receive time, stamp (or None) and values (None: unusable)."""

    log_time: list[int] = field(default_factory=list)
    stamp: list[int | None] = field(default_factory=list)
    values: list[tuple[float, ...] | None] = field(default_factory=list)

    def add(self, log_time: int, stamp: int | None, values: tuple[float, ...] | None) -> None:
        """Append one message."""
        self.log_time.append(log_time)
        self.stamp.append(stamp)
        self.values.append(values)

    def __len__(self) -> int:
        """Count the messages."""
        return len(self.log_time)


def _wheel_torques(msg: Any) -> tuple[int | None, tuple[float, ...] | None]:
    """``/wheel_torques``: by the labels ``tau_right``, ``tau_left``, else ``data[0:2]``."""
    data = list(getattr(msg, 'data', []))
    labels, stamp = layout_labels(msg)
    if all(label in labels for label in TORQUE_LABELS) and len(data) >= len(labels):
        return stamp, tuple(float(data[labels.index(label)]) for label in TORQUE_LABELS)
    if len(data) >= 2:
        return stamp, (float(data[0]), float(data[1]))
    return stamp, None


def _distance_error(msg: Any) -> tuple[int | None, tuple[float, ...] | None]:
    """``/tracking_error``: its stamp and the element labelled ``ed``."""
    data = list(getattr(msg, 'data', []))
    labels, stamp = layout_labels(msg)
    if stamp is None or 'ed' not in labels or len(data) < len(labels):
        return stamp, None
    return stamp, (float(data[labels.index('ed')]),)


def _efforts(msg: Any) -> tuple[int | None, tuple[float, ...] | None]:
    """``/joint_states``: the two wheels' efforts (no stamp when the names are not theirs)."""
    try:
        stamp, right, left = read_wheel_efforts(msg)
    except MessageError:
        return None, None
    return stamp, (right, left)


def _progress_row(msg: Any) -> list[float] | None:
    """Return a ``/tuner/progress`` row by its labels, else its first three values, or None."""
    data = list(getattr(msg, 'data', []))
    labels, _ = layout_labels(msg)
    if all(name in labels for name in PROGRESS_LABELS) and len(data) >= len(labels):
        return [float(data[labels.index(name)]) for name in PROGRESS_LABELS]
    if len(data) >= len(PROGRESS_LABELS):
        return [float(value) for value in data[:len(PROGRESS_LABELS)]]
    return None


VALUE_READERS: dict[str, Callable[[Any], tuple[int | None, tuple[float, ...] | None]]] = {
    RECORDED['wheel_torques']: _wheel_torques,
    RECORDED['tracking_error']: _distance_error,
    RECORDED['joint_states']: _efforts,
}


@dataclass
class RecordedSamples:
    """What one pass over a recording kept (see the module docstring)."""

    path: Path
    message_counts: dict[str, int]
    channel_types: dict[str, set[str]]  # topic: the types of its channels
    metadata: dict[str, dict[str, str]]
    poses: dict[str, PoseSamples]
    values: dict[str, StampedValues]
    progress: np.ndarray  # (n, 3): iteration, evaluations, best cost
    path_points: np.ndarray | None  # (n, 2) of the last /reference_path

    def count(self, topic: str) -> int:
        """Count the messages the file has on ``topic``."""
        return self.message_counts.get(topic, 0)

    def require_topics(self, topics: list[str]) -> None:
        """Raise ``RecordError`` naming the ``topics`` that have no message in the file."""
        missing = [topic for topic in topics if not self.count(topic)]
        if missing:
            present = ', '.join(sorted(t for t, n in self.message_counts.items() if n)) or 'none'
            raise RecordError(f'{self.path}: no messages on {", ".join(missing)} '
                              f'(topics with messages: {present})')

    def pose_samples(self, topic: str) -> PoseSamples:
        """Return the poses of an Odometry or PoseStamped ``topic``."""
        wrong = sorted(self.channel_types.get(topic, set()) - set(POSE_TYPES))
        if wrong:
            raise RecordError(f'{self.path}: {topic} holds {wrong[0]}, not '
                              f'{" or ".join(POSE_TYPES)}')
        return self.poses[topic]


def read_samples(reader: RecordReader) -> RecordedSamples:
    """Read the ``ANALYSIS_TOPICS`` of ``reader``'s file in one pass (module docstring)."""
    poses: dict[str, list] = {topic: [] for topic in POSE_TOPICS}
    values = {topic: StampedValues() for topic in VALUE_READERS}
    progress, last_path = [], None
    for item in reader.messages(ANALYSIS_TOPICS, deserialize=False):
        if item.topic in poses:
            if item.type_name in POSE_TYPES:
                stamp, x, y, yaw = read_pose(reader.decode_message(item))
                poses[item.topic].append((item.log_time, stamp, x, y, yaw))
        elif item.topic in values:
            message = reader.decode_message(item)
            values[item.topic].add(item.log_time, *VALUE_READERS[item.topic](message))
        elif item.topic == RECORDED['progress']:
            row = _progress_row(reader.decode_message(item))
            if row is not None:
                progress.append(row)
        else:  # /reference_path: only the last one counts
            last_path = item
    path_points = None
    if last_path is not None:
        message = reader.decode_message(last_path)
        points = [(p.pose.position.x, p.pose.position.y) for p in getattr(message, 'poses', [])]
        path_points = np.array(points, dtype=float).reshape(-1, 2) if points else None
    channel_types: dict[str, set[str]] = {}
    for channel in reader.channels.values():
        channel_types.setdefault(channel.topic, set()).add(channel.type_name)
    return RecordedSamples(
        path=reader.path, message_counts=dict(reader.message_counts),
        channel_types=channel_types, metadata=dict(reader.metadata),
        poses={topic: _pose_arrays(rows) for topic, rows in poses.items()}, values=values,
        progress=np.array(progress, dtype=float).reshape(-1, len(PROGRESS_LABELS)),
        path_points=path_points)


def _pose_arrays(rows: list[tuple]) -> PoseSamples:
    table = np.array([row[2:] for row in rows], dtype=float).reshape(-1, 3)
    return PoseSamples(np.array([row[0] for row in rows], dtype=np.int64),
                       np.array([row[1] for row in rows], dtype=np.int64), table)


def run_scenario(reader: Any, warnings: list[str] | None = None) -> Scenario | None:
    """
    Return the scenario of a file's ``diffdrive_pid.run`` metadata, if it has one.

    A run on a path read from a file (``waypoints``, ``path``) replays without that file: the
    recorded ``/reference`` is what the metrics use, so the trajectory section is then set
    aside (a circle of the recorded ``t_end`` stands in) with a line in ``warnings``.
    """
    record = reader.metadata.get(RUN_METADATA)
    if not record or 'scenario' not in record:
        return None
    try:  # untrusted text: any JSON, nested as deep as it likes
        data = json.loads(record['scenario'])
        try:
            return scenario_from_dict(data)
        except UsageError:
            trajectory = data.get('trajectory') if isinstance(data, dict) else None
            if not isinstance(trajectory, dict) or trajectory.get('shape') not in FILE_SHAPES:
                raise
            file = trajectory.get('file')
            if isinstance(file, str) and os.path.isfile(file):
                raise
            stand_in = {'shape': 'circle', 't_end': trajectory.get('t_end'), 'scale': 1.0,
                        'profile': 'constant', 'file': '', 'v': 1.0}
            scenario = scenario_from_dict(dict(data, trajectory=dict(trajectory, **stand_in)))
            if warnings is not None:
                warnings.append(f'the run\'s {trajectory["shape"]} file {file!r} is not here: '
                                'the recorded /reference is replayed as it is')
            return scenario
    except RecursionError:
        raise RecordError(f'{reader.path}: invalid scenario in the {RUN_METADATA} metadata: '
                          'JSON nested too deeply') from None
    except (ValueError, UsageError, TypeError) as error:
        raise RecordError(f'{reader.path}: invalid scenario in the {RUN_METADATA} metadata: '
                          f'{str(error)[:200]}') from None
