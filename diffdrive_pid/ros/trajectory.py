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
``trajectory``: the core's reference (eq 15 or 16), answering each ``/clock`` tick.

    trajectory [--preset NAME] [--config FILE] [--trajectory SHAPE] [--ros-args ...]

On every ``/clock`` message it publishes ``/reference`` (the desired pose at that time, with the
clock's stamp); ``/reference_path`` (the whole path at the sample times) is published once,
transient-local, and again when the trajectory parameters change. Times on the control grid
``j dt / substeps`` are looked up in a table sampled exactly as the core samples them.
"""

from __future__ import annotations


from diffdrive_pid.core.references import reference
from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.node_support import ScenarioParameters, TRAJECTORY_SECTIONS

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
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
        self.frame_id = frame_id
        self.pose_writer = messages.PoseWriter(frame_id)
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

    def _on_clock(self, msg) -> None:
        stamp = messages.ns_from_time(msg.clock)
        self.reference_publisher.publish(self.pose_writer.message(stamp, *self.pose_at(stamp)))
