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
The controller's side towards a real robot: ros2_control efforts, a watchdog, diagnostics.

Parameters (read at start; ``ros2 param describe`` gives each):

- ``input.odom_topic``: the ``nav_msgs/Odometry`` the controller follows (default ``odom``: the
  simulator's, or a robot's own odometry or a localisation output);
- ``input.reference``: ``topic`` (``/reference``, stamped like the odometry: lockstep with our
  simulator) or ``internal`` (the controller samples the scenario's trajectory itself at the
  odometry's time since the episode began: a robot whose clock is not the trajectory node's);
- ``output.topic``: where the efforts also go as ros2_control's effort controllers take them
  (``std_msgs/Float64MultiArray``, one value per joint, e.g. ``/effort_controller/commands``);
  empty: nowhere;
- ``output.joint_order``: the joints of that array, in order (the two of ``WHEEL_JOINTS``);
- ``watchdog.odom_timeout`` (s, 0 = off) and ``watchdog.max_position_error`` (m, 0 = off).

The watchdog guards ``output.topic``: once the odometry is older than the timeout (wall
clock) or the position error passes its bound, the robot gets zero effort until
``/controller/reset`` and ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``, level ERROR)
says why; otherwise ``/diagnostics`` reports OK once a second. In robot mode (an
``output.topic``) gains change only while the robot stands still.
"""

from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.records.names import joint_order_indices
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.node_support import declare, describe, NON_NEGATIVE

REFERENCE_SOURCES = ('topic', 'internal')
DEFAULT_JOINT_ORDER = ['left_wheel_joint', 'right_wheel_joint']  # diff_drive's usual order
DIAGNOSTICS_TOPIC = '/diagnostics'
WATCH_PERIOD = 0.05    # s between the watchdog's looks at the odometry's age
REPORT_PERIOD = 1.0    # s between OK reports on /diagnostics
STANDING = 1e-3        # m/s and rad/s below which the robot stands still


class RobotOutput:
    """The efforts on ``output.topic`` in joint order, guarded by the watchdog (module doc)."""

    def __init__(self, node) -> None:
        self.node = node
        self.odom_topic = declare(node, 'input.odom_topic', messages.ODOM_TOPIC, describe(
            'input.odom_topic', messages.ODOM_TOPIC, 'the nav_msgs/Odometry to follow',
            read_only=True)).value
        self.reference_source = declare(node, 'input.reference', 'topic', describe(
            'input.reference', 'topic', 'topic: /reference stamped like the odometry; '
            'internal: the scenario trajectory sampled at the odometry time',
            choices=REFERENCE_SOURCES, read_only=True)).value
        if self.reference_source not in REFERENCE_SOURCES:
            raise UsageError(f'{node.get_name()}: input.reference must be one of '
                             f'{", ".join(REFERENCE_SOURCES)}, got {self.reference_source!r}')
        self.topic = declare(node, 'output.topic', '', describe(
            'output.topic', '', 'std_msgs/Float64MultiArray of efforts in output.joint_order '
            '(ros2_control effort controllers); empty: none', read_only=True)).value
        self.joint_order = list(declare(node, 'output.joint_order', DEFAULT_JOINT_ORDER,
                                        describe('output.joint_order', DEFAULT_JOINT_ORDER,
                                                 f'the joints of output.topic, in order '
                                                 f'(of {", ".join(messages.WHEEL_JOINTS)})',
                                                 read_only=True)).value)
        self.odom_timeout = declare(node, 'watchdog.odom_timeout', 0.5, describe(
            'watchdog.odom_timeout', 0.5, 'odometry older than this (s, wall clock) zeroes '
            'the efforts of output.topic; 0 = off', NON_NEGATIVE)).value
        self.max_position_error = declare(node, 'watchdog.max_position_error', 0.5, describe(
            'watchdog.max_position_error', 0.5, 'a position error beyond this (m) zeroes the '
            'efforts of output.topic; 0 = off', NON_NEGATIVE)).value
        self.order = joint_order_indices(self.joint_order,
                                         f'{node.get_name()}: output.joint_order')
        self.fault = ''            # why the efforts are held at zero, until a reset
        self.last_odom = None      # wall time of the last odometry
        self.speeds = (0.0, 0.0)   # its (v, theta_dot)
        self.publisher = self.diagnostics = None
        if self.topic:
            self.publisher = node.create_publisher(messages.Float64MultiArray, self.topic,
                                                   messages.CONTROL_QOS)
            self.diagnostics = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
            self._reported = 0.0
            node.create_timer(WATCH_PERIOD, self._watch, clock=node.wall_clock)

    @property
    def drives_a_robot(self) -> bool:
        """Return True when efforts go to ``output.topic``."""
        return self.publisher is not None

    def reset(self) -> None:
        """Clear a fault; the watchdog waits for the next odometry."""
        self.fault, self.last_odom = '', None
        if self.drives_a_robot:
            self._report()

    def odometry(self, msg) -> None:
        """Note when the odometry came and how fast the robot moves."""
        self.last_odom = time.monotonic()
        twist = msg.twist.twist
        self.speeds = (twist.linear.x, twist.angular.z)

    def standing(self) -> bool:
        """Return True if the robot stands still (or its odometry is too old to say)."""
        if self.last_odom is None or self.fault:
            return True
        if self.odom_timeout and time.monotonic() - self.last_odom > self.odom_timeout:
            return True
        return all(abs(speed) < STANDING for speed in self.speeds)

    def command(self, torques: tuple[float, float], errors: tuple) -> None:
        """Send ``torques`` (right, left) in joint order, unless the watchdog stops them."""
        if not self.drives_a_robot:
            return
        position_error = math.hypot(errors[0], errors[1])
        if not self.fault and self.max_position_error and \
                not position_error <= self.max_position_error:
            self.stop(f'position error {position_error:.3f} m beyond '
                      f'watchdog.max_position_error {self.max_position_error:g} m')
        if self.fault:
            return
        self.publisher.publish(messages.Float64MultiArray(
            data=[float(torques[i]) for i in self.order]))

    def stop(self, reason: str) -> None:
        """Zero the efforts until a reset and say why (log and ``/diagnostics``)."""
        self.fault = reason
        self.publisher.publish(messages.Float64MultiArray(data=[0.0] * len(self.order)))
        self.node.get_logger().error(f'{reason}: commanding zero effort until '
                                     '/controller/reset')
        self._report()

    def _watch(self) -> None:
        now = time.monotonic()
        if not self.fault and self.odom_timeout and self.last_odom is not None and \
                now - self.last_odom > self.odom_timeout:
            self.stop(f'odometry {self.node.resolve_topic_name(self.odom_topic)} is '
                      f'{now - self.last_odom:.2f} s old '
                      f'(watchdog.odom_timeout {self.odom_timeout:g} s)')
        if now - self._reported >= REPORT_PERIOD:
            self._report()

    def _report(self) -> None:
        self._reported = time.monotonic()
        status = DiagnosticStatus(
            level=DiagnosticStatus.ERROR if self.fault else DiagnosticStatus.OK,
            name=f'{self.node.get_fully_qualified_name()}: effort output',
            hardware_id=self.topic,
            message=self.fault or ('driving' if self.last_odom is not None
                                   else 'waiting for odometry'),
            values=[KeyValue(key='output.topic', value=self.topic),
                    KeyValue(key='joint_order', value=','.join(self.joint_order))])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self.diagnostics.publish(array)
