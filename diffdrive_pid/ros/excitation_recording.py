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
An excitation run written as a ROS 2 MCAP recording, the way a robot's topics record it.

``/joint_states`` (``sensor_msgs/JointState`` of the two wheels: angle, speed and the torque
applied from that stamp to the next), ``/odom`` (``nav_msgs/Odometry``, ``odom`` ->
``base_link``) and ``/clock``, all stamped on the run's sim time, and the
``diffdrive_pid.run`` metadata (the scenario, the excitation settings, the plant, why it
stopped). Written to a temporary file beside ``path`` and renamed into place at the end.
"""

from __future__ import annotations

from dataclasses import asdict
import os
from pathlib import Path

from diffdrive_pid.core.excitation import ExcitationRun, ExcitationSettings
from diffdrive_pid.core.model import wheel_turn
from diffdrive_pid.records.names import RECORDED, RUN_METADATA
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.mcap_ros2 import McapWriter, RecordError
from diffdrive_pid.ros.recorder import run_metadata
import numpy as np


EXCITATION_CHUNK_SIZE = 32 * 1024  # bytes: some 3 s of a run per chunk


def write_excitation(path: str | os.PathLike, run: ExcitationRun, scenario,
                     settings: ExcitationSettings, plant: str, overwrite: bool = False) -> None:
    """Write ``run`` to ``path`` (refused if it exists, unless ``overwrite``)."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise RecordError(f'{path} exists: give another name, or --overwrite to replace it')
    if path.is_dir():
        raise RecordError(f'{path} is a directory')
    temporary = path.with_name(f'.{path.name}.partial')
    robot = scenario.robot
    angles = np.vstack([np.zeros((1, 2)), np.cumsum(wheel_turn(
        np.diff(run.t)[:, None], run.state[:-1, 3:5], run.state[1:, 3:5]), axis=0)])
    odometry, joints = messages.OdometryWriter(), messages.JointStateWriter()
    try:
        # written after the run: chunks by size alone (a wall-clock flush would make the file's
        # layout depend on the machine's load), small enough that a cut file keeps most chunks
        with McapWriter(temporary, chunk_size=EXCITATION_CHUNK_SIZE, flush_period=None) as writer:
            writer.add_metadata(RUN_METADATA, run_metadata(
                scenario, kind='excitation', plant=plant, excitation=asdict(settings),
                amplitude=run.amplitude, stopped=run.stopped or ''))
            for k, t in enumerate(run.t):
                stamp = int(round(t * 1e9))
                x, y, theta, omega_right, omega_left = (float(s) for s in run.state[k])
                v, turn = robot.body_speeds(omega_right, omega_left)
                writer.write(RECORDED['clock'], messages.clock_message(stamp), stamp)
                writer.write(RECORDED['joint_states'], joints.message(
                    stamp, omega_right, omega_left, run.tau[k, 0], run.tau[k, 1],
                    position=angles[k]), stamp)
                writer.write(RECORDED['odom'], odometry.message(stamp, x, y, theta, v, turn),
                             stamp)
        os.replace(temporary, path)
    finally:
        if temporary.exists():
            temporary.unlink()
