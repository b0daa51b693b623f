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
``trajectory``: the core's reference (any ``trajectory.shape``), answering each ``/clock`` tick.

    trajectory [--preset NAME] [--config FILE] [--trajectory SHAPE] [--ros-args ...]

On every ``/clock`` message it publishes ``/reference`` (the desired pose at that time, with the
clock's stamp); ``/reference_path`` (the whole path at the sample times) is published once,
transient-local, and again when the trajectory parameters change. Times on the control grid
``j dt / substeps`` are looked up in a table sampled exactly as the core samples them.

A ``nav_msgs/Path`` on ``plan`` (Nav2's topic) is checked when it arrives (``core.plan``: frame
``odom``, 2 to 10,000 finite poses, stamps that increase if they differ, a path the profile can
follow) and refused with the reason in the log, or kept and tracked from the next reset (the
clock going back) on: it is written as waypoints to a YAML file in a folder of the node's, and
the node's own parameters become ``trajectory.shape: waypoints``, ``trajectory.file`` that file
and ``trajectory.t_end: 0`` (the profile's time), so ``ros2 param get`` shows what is tracked.
"""

from __future__ import annotations

import os
import shutil
import tempfile

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.files import write_atomic
from diffdrive_pid.core.plan import plan_of, plan_points
from diffdrive_pid.core.references import reference
from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.node_support import (scenario_with_parameters, ScenarioParameters,
                                            TRAJECTORY_SECTIONS)

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock


class TrajectoryNode(Node):
    """The desired pose ``(x_d, y_d, theta_d)`` of ``core.references`` at each clock tick."""

    def __init__(self, scenario: Scenario | None = None, name: str = 'trajectory',
                 frame_id: str = messages.ODOM_FRAME, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.scenario_parameters = ScenarioParameters(self, scenario or Scenario(),
                                                      TRAJECTORY_SECTIONS)
        self.add_on_set_parameters_callback(
            lambda p: self.scenario_parameters.check(p) or SetParametersResult(successful=True))
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.reference_publisher = self.create_publisher(
            PoseStamped, messages.REFERENCE_TOPIC, messages.STREAM_QOS)
        self.path_publisher = self.create_publisher(Path, messages.PATH_TOPIC,
                                                    messages.LATCHED_QOS)
        self.create_subscription(Clock, messages.CLOCK_TOPIC, self._on_clock,
                                 messages.CONTROL_QOS)
        self.create_subscription(Path, messages.PLAN_TOPIC, self._on_plan, messages.PLAN_QOS)
        self.frame_id = frame_id
        self.pose_writer = messages.PoseWriter(frame_id)
        self.plan_folder: str | None = None
        self.plans = 0  # paths accepted on the plan topic
        self.pending_plan: dict | None = None  # its parameters, set at the next reset
        self.last_stamp: int | None = None
        self._load(self.scenario_parameters.scenario)

    def _load(self, scenario: Scenario) -> None:
        """Sample the reference on the control grid, as the core does; publish the path."""
        self.scenario = scenario
        self.control_dt = scenario.control_dt
        table = reference(scenario.trajectory, scenario.control_times())
        self.table = list(zip(table.x.tolist(), table.y.tolist(), table.theta.tolist()))
        every = scenario.sampling.substeps
        stamps = [messages.stamp_ns(k, scenario.sampling.dt) for k in range(scenario.n_steps + 1)]
        self.path_publisher.publish(messages.path_message(
            stamps, table.x[::every], table.y[::every], table.theta[::every], self.frame_id))

    def _on_parameters_set(self, parameters) -> None:
        if self.scenario_parameters.commit(parameters):
            self._load(self.scenario_parameters.scenario)

    def pose_at(self, stamp: int) -> tuple[float, float, float]:
        """Return the desired pose at ``stamp`` ns (from the table when on the grid)."""
        index = messages.step_index(stamp, self.control_dt)
        if index is not None and index < len(self.table):
            return self.table[index]
        sample = reference(self.scenario.trajectory, stamp * 1e-9)
        return float(sample.x[0]), float(sample.y[0]), float(sample.theta[0])

    def _on_plan(self, msg) -> None:
        """Check a ``nav_msgs/Path``; keep it for the next reset, or log why it is refused."""
        topic = self.resolve_topic_name(messages.PLAN_TOPIC)
        file = None
        try:
            points, times = plan_points(plan_of(msg), self.frame_id)
            if self.plan_folder is None:
                self.plan_folder = tempfile.mkdtemp(prefix=f'{self.get_name()}_plans_')
            file = f'{self.plan_folder}/plan_{self.plans + 1}.yaml'
            rows = points.tolist() if times is None else [
                [x, y, t] for (x, y), t in zip(points.tolist(), times.tolist())]
            write_atomic(file, ''.join(f'- {row!r}\n' for row in rows))
            changes = {'trajectory.shape': 'waypoints', 'trajectory.file': file,
                       'trajectory.t_end': 0.0}
            scenario_with_parameters(self.scenario, changes)  # the geometry and profile checks
        except UsageError as error:
            if file is not None and os.path.exists(file):
                os.remove(file)
            self.get_logger().warning(f'refused the path on {topic}: {error}')
            return
        self.plans += 1
        self.pending_plan = changes
        self.get_logger().info(f'accepted a path of {len(points)} poses on {topic} ({file}): '
                               'it is tracked from the next reset')

    def _take_plan(self) -> None:
        """Make the pending plan this node's trajectory (its parameters, as a user would)."""
        changes, self.pending_plan = self.pending_plan, None
        result = self.set_parameters_atomically([Parameter(name, value=value)
                                                 for name, value in changes.items()])
        if not result.successful:
            self.get_logger().warning(f'the path {changes["trajectory.file"]} was not taken: '
                                      f'{result.reason}')

    def _on_clock(self, msg) -> None:
        stamp = messages.ns_from_time(msg.clock)
        if self.pending_plan is not None and (self.last_stamp is None
                                              or stamp < self.last_stamp):
            self._take_plan()  # a reset (the clock went back), or the first tick
        self.last_stamp = stamp
        self.reference_publisher.publish(self.pose_writer.message(stamp, *self.pose_at(stamp)))

    def destroy_node(self) -> None:
        """Remove the folder of accepted paths with the node."""
        if self.plan_folder is not None:
            shutil.rmtree(self.plan_folder, ignore_errors=True)
        super().destroy_node()
