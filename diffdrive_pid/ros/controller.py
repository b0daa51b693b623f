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
``controller``: the core's PID pair between ``/odom`` + ``/reference`` and ``/wheel_torques``.

    controller [--preset NAME] [--config FILE] [--trajectory SHAPE] [--gains K x 6 or 7]
               [--ros-args --params-file gains.yaml ...]

Once it holds an ``/odom`` and a ``/reference`` with the same stamp ``j`` it compares the pose
with a reference (that of step ``j``; with ``delay_compensation: reference_time``, that of step
``max(j - D, 0)``, ``D = sensing.delay_samples * substeps``: the step of the pose ``/odom``
carries, taken from the references it kept by stamp), computes the errors the PIDs act on
(``core.control.controller_errors``: eqs 10, 11, the heading error by line of sight with
``lateral_gain``), steps both PIDs once and publishes ``/wheel_torques`` with that stamp, and,
at the sample times (every ``substeps``-th step), ``/tracking_error``: ``[ex, ey, etheta, ed]``
of eqs 10, 11 for that pose and reference (``ed`` is loop 1's input; ``etheta`` is
``wrap(theta_d - theta)``, not the line-of-sight error loop 2 acts on when ``lateral_gain`` >
0). A stamp it has already answered is answered again with the same message, without stepping
the PIDs. A step stamped 0 starts an episode: the integrators and previous errors are cleared,
as ``/controller/reset`` does. Non-finite input is logged and answered with zero torque (and
NaN errors). ``/controller/stop`` (``std_srvs/Trigger``) answers every step with zero torque
(and zeroes ``output.topic``) until the next ``/controller/reset``: how a safe tuner ends an
episode that leaves its bounds.

PID state: for every step it computes (not for a repeated stamp, nor for non-finite input), after
``/wheel_torques``, it publishes ``/controller/pid/velocity`` and ``/controller/pid/azimuth``:
``sensor_msgs/JointState`` stamped with the step, ``name`` = ``records.names.PID_STATE_NAMES``
(``error, p, i, d, unclamped, applied, saturated, limit``; the azimuth loop adds
``cross_track``) and ``position`` = their values, from ``core.control.pid_pair_detail``: the
loop's input error, its P, I and D terms (``P + I + D = unclamped``), its share of the clamped
wheel torques (``applied``) and 1.0 when the clamp changed it, the torque limit, and the
cross-track error ``n`` of the pose and reference compared. Why JointState: control_msgs'
PidState is not on PyPI, and JointState is the standard stamped message of named floats that
is: its header carries the step's stamp, which Foxglove and PlotJuggler can plot against (the
labelled ``Float64MultiArray`` of ``/tracking_error`` keeps its stamp in a layout label no
viewer reads), and its names make each value self-describing (PlotJuggler shows
``/controller/pid/velocity/p/position``). ``position`` holds the values, not joint angles;
``velocity`` and ``effort`` stay empty. After ``/controller/stop`` they still show what the PIDs
computed while the torques sent are zero. They are published only while something subscribes
(a recorder, a viewer): published always, they cost the lockstep graph in one process 12 to
15 % of its steps per second here (``bench/bench_graph.py``: 1,367 and 1,537 against 1,553 and
1,814), which a tuner that does not read them should not pay.

Parameters, all changeable at any time and validated: ``velocity.kp/ki/kd`` (loop 1, on
``e_d``), ``azimuth.kp/ki/kd`` (loop 2, on ``e_theta``) (finite, >= 0), ``distance_error``
(``along`` | ``signed`` | ``unsigned``), ``torque_limit`` (N m per wheel, 0 = none),
``antiwindup_strategy`` (``none`` | ``conditional_integration`` | ``back_calculation``),
``tracking_time_constant`` (s, 0 = control_toolbox's rule), ``derivative_filter_time_constant``
(s, 0 = none), ``lateral_gain`` (``k_lat``, 1/m, >= 0, the seventh gain), ``delay_compensation``
(``none`` | ``reference_time``), ``sampling.dt``, ``sampling.substeps``, ``sensing.*`` (only
``delay_samples`` is used; the simulator must have the same).

Towards a real robot (``ros.robot_output``, read at start): ``input.odom_topic``,
``input.reference`` (``topic`` | ``internal``: the trajectory sampled at the odometry's time
since the episode's first odometry), ``output.topic`` and ``output.joint_order`` (efforts as
ros2_control's effort controllers take them), ``watchdog.odom_timeout`` and
``watchdog.max_position_error`` (zero effort on ``output.topic`` until ``/controller/reset``,
the reason on ``/diagnostics``). With an ``output.topic`` the gains change only while the
robot stands still.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace
import math

from diffdrive_pid.core.control import C_LIMIT, cross_track_error, GAIN_NAMES, PidPair
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import check_gains, gain_error, gains_from_parameter_file
from diffdrive_pid.core.references import reference
from diffdrive_pid.core.scenario import config_dir, Scenario
from diffdrive_pid.core.sensing import compared_step
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.node_support import (CONTROLLER_SECTIONS, declare, describe, NON_NEGATIVE,
                                            ScenarioParameters)
from diffdrive_pid.ros.robot_output import RobotOutput
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy import clock as rclpy_clock
from rclpy.node import Node
from std_srvs.srv import Trigger

GAIN_PARAMETERS = ('velocity.kp', 'velocity.ki', 'velocity.kd',
                   'azimuth.kp', 'azimuth.ki', 'azimuth.kd')  # the order of GAIN_NAMES
LATERAL_GAIN_PARAMETER = 'lateral_gain'  # k_lat, the seventh gain: a controller-section key
DEFAULT_GAINS = tuple(gains_from_parameter_file(config_dir() / 'controller.yaml'))
NAN_ERRORS = (math.nan,) * 4
GAIN_TERMS = {'kp': 'proportional', 'ki': 'integral', 'kd': 'derivative'}
GAIN_LOOPS = {'velocity': 'loop 1, on the distance error e_d',
              'azimuth': 'loop 2, on the heading error e_theta'}


def gain_descriptor(parameter: str, value: float):
    """Return the descriptor of one gain (``velocity.kp`` ...): a double >= 0, its own."""
    loop, term = parameter.split('.')
    return describe(parameter, float(value), f'{GAIN_TERMS[term]} gain of the {loop} PID '
                    f'({GAIN_LOOPS[loop]}); finite', NON_NEGATIVE)


class ReferenceHistory:
    """The last ``size`` references received, ``(stamp, x_d, y_d, theta_d)``, by stamp."""

    def __init__(self, size: int = 1) -> None:
        self.entries: deque = deque(maxlen=max(1, size))

    def resize(self, size: int) -> None:
        """Keep at most ``size`` (>= 1) references from now on (the newest of those held)."""
        self.entries = deque(self.entries, maxlen=max(1, size))

    def clear(self) -> None:
        """Forget every reference (a new episode)."""
        self.entries.clear()

    def add(self, reference: tuple) -> None:
        """
        Keep ``reference``; it replaces those stamped at or after it.

        A repeated stamp is the trajectory node's retry; an earlier one a new episode.
        """
        while self.entries and self.entries[-1][0] >= reference[0]:
            self.entries.pop()
        self.entries.append(reference)

    def at(self, stamp: int) -> tuple | None:
        """Return the newest reference stamped at or before ``stamp`` (else the oldest held)."""
        for entry in reversed(self.entries):
            if entry[0] <= stamp:
                return entry
        return self.entries[0] if self.entries else None


class ControllerNode(Node):
    """
    The velocity and azimuth PIDs of ``core.control.PidPair`` as a node.

    ``gains`` has 6 entries, or 7: the seventh is the default of ``lateral_gain`` (``k_lat``)
    in place of the scenario's.
    """

    def __init__(self, scenario: Scenario | None = None, gains=DEFAULT_GAINS,
                 name: str = 'controller', **kwargs) -> None:
        super().__init__(name, **kwargs)
        gains = check_gains(list(gains))
        scenario = scenario or Scenario()
        if len(gains) > len(GAIN_NAMES):
            scenario = replace(scenario, controller=replace(scenario.controller,
                                                            lateral_gain=gains[-1]))
        self.scenario_parameters = ScenarioParameters(self, scenario, CONTROLLER_SECTIONS)
        for parameter, value in zip(GAIN_PARAMETERS, gains):
            declare(self, parameter, value, gain_descriptor(parameter, value))
        values = [self.get_parameter(p).value for p in GAIN_PARAMETERS]
        for parameter, value in zip(GAIN_PARAMETERS, values):
            problem = gain_error(parameter, value)
            if problem:
                raise UsageError(f'{name}: {problem}')
        scenario = self.scenario_parameters.scenario
        self.pair = PidPair(values, h=scenario.control_dt, controller=scenario.controller)
        self.references = ReferenceHistory()
        self._take_sampling(scenario)
        warm_up = PidPair(values)  # compile the jitted calls now, not at the first sample
        warm_up.errors(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        warm_up.controller_errors(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        warm_up.step(0.0, 0.0)
        warm_up.step_detail(0.0, 0.0)
        cross_track_error(0.0, 0.0, 0.0)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        self.wall_clock = rclpy_clock.Clock(clock_type=rclpy_clock.ClockType.STEADY_TIME)
        self.robot = RobotOutput(self)
        self.torque_publisher = self.create_publisher(
            messages.Float64MultiArray, messages.TORQUE_TOPIC, messages.CONTROL_QOS)
        self.error_publisher = self.create_publisher(
            messages.Float64MultiArray, messages.ERROR_TOPIC, messages.STREAM_QOS)
        self.pid_publishers = [self.create_publisher(messages.JointState, topic,
                                                     messages.STREAM_QOS)
                               for topic in (messages.PID_VELOCITY_TOPIC,
                                             messages.PID_AZIMUTH_TOPIC)]
        self.pid_writers = [messages.PidStateWriter(messages.PID_STATE_NAMES[key])
                            for key in ('pid_velocity', 'pid_azimuth')]
        self.create_subscription(messages.Odometry, self.robot.odom_topic, self._on_odom,
                                 messages.STREAM_QOS)
        self.create_subscription(PoseStamped, messages.REFERENCE_TOPIC, self._on_reference,
                                 messages.CONTROL_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/stop', self._on_stop)
        self.held = ''  # why /controller/stop holds zero effort until the next reset
        self.torque_writer = messages.LabelledArrayWriter(messages.TORQUE_LABELS)
        self.error_writer = messages.LabelledArrayWriter(messages.ERROR_LABELS)
        self.pose = None
        self.reference = None
        self.answered = None  # (stamp, torques, errors) of the last step answered
        self.started_at = None  # internal reference: the odometry stamp of the episode's t = 0

    def _take_sampling(self, scenario: Scenario) -> None:
        self.control_dt = scenario.control_dt
        self.substeps = scenario.sampling.substeps
        self.pair.h = scenario.control_dt
        self.pair.configure(scenario.controller)
        self.delay_steps = scenario.delay_steps
        self.compensates_delay = scenario.compensates_delay
        self.references.resize(self.delay_steps + 1)  # steps j - D to j

    # --- parameters -------------------------------------------------------------------------

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        tuned = GAIN_PARAMETERS + (LATERAL_GAIN_PARAMETER,)
        changes_gains = any(parameter.name in tuned for parameter in parameters)
        if changes_gains and self.robot.drives_a_robot and not self.robot.standing():
            v, theta_dot = self.robot.speeds
            return SetParametersResult(successful=False, reason=(
                f'the robot is moving (v {v:.3f} m/s, turn rate {theta_dot:.3f} rad/s): gains '
                'change only when it stands still or between episodes'))
        for parameter in parameters:
            if parameter.name in GAIN_PARAMETERS:
                problem = gain_error(parameter.name, parameter.value)
                if problem:
                    return SetParametersResult(successful=False, reason=problem)
        return self.scenario_parameters.check(parameters) or SetParametersResult(successful=True)

    def _on_parameters_set(self, parameters) -> None:
        for parameter in parameters:
            if parameter.name in GAIN_PARAMETERS:
                self.pair.gains[GAIN_PARAMETERS.index(parameter.name)] = float(parameter.value)
        if self.scenario_parameters.commit(parameters):
            self._take_sampling(self.scenario_parameters.scenario)

    # --- callbacks --------------------------------------------------------------------------

    def _on_reset(self, request, response):
        self.pair.reset()
        self.references.clear()
        self.pose = self.reference = self.answered = self.started_at = None
        self.held = ''
        self.robot.reset()
        response.success = True
        response.message = 'controller reset'
        return response

    def _on_stop(self, request, response):
        self.held = f'stopped by {self.get_fully_qualified_name()}/stop'
        self.get_logger().info(f'{self.held}: commanding zero effort until reset')
        if self.robot.drives_a_robot and not self.robot.fault:
            self.robot.stop(self.held)
        response.success = True
        response.message = 'controller holds zero effort until reset'
        return response

    def _on_odom(self, msg) -> None:
        self.pose = messages.read_pose(msg)
        self.robot.odometry(msg)
        if self.robot.reference_source == 'internal':
            self.reference = self._internal_reference(self.pose[0])
            self.references.add(self.reference)
        if self.reference is not None and self.reference[0] == self.pose[0]:
            self._answer(resend=True)

    def _internal_reference(self, stamp: int) -> tuple:
        """Return the scenario's reference at the odometry's time since the episode began."""
        if self.started_at is None or stamp < self.started_at:
            self.started_at = stamp
            self.pair.reset()
        sample = reference(self.scenario_parameters.scenario.trajectory,
                           (stamp - self.started_at) * 1e-9)
        return (stamp, float(sample.x[0]), float(sample.y[0]), float(sample.theta[0]))

    def _on_reference(self, msg) -> None:
        self.reference = messages.read_pose(msg)
        self.references.add(self.reference)
        if self.pose is not None and self.pose[0] == self.reference[0]:
            self._answer(resend=False)

    def _answer(self, resend: bool) -> None:
        """
        Answer the step both inputs are stamped with.

        A step already answered is answered again only when its ``/odom`` comes again (the
        simulator's retry), so that each retry gets one answer.
        """
        stamp = self.pose[0]
        loops = None
        if self.answered is None or self.answered[0] != stamp:
            torques, errors, loops = self._control(stamp)
            self.answered = (stamp, torques, errors)
        elif not resend:
            return
        _, torques, errors = self.answered
        if self.held:
            torques = (0.0, 0.0)
        self.torque_publisher.publish(self.torque_writer.message(torques, stamp))
        self.robot.command(torques, errors)
        index = messages.step_index(stamp, self.control_dt)
        if index is None or index % self.substeps == 0:
            self.error_publisher.publish(self.error_writer.message(errors, stamp))
        if loops is not None:  # once per step computed, after the torques, if subscribed
            for publisher, writer, values in zip(self.pid_publishers, self.pid_writers, loops):
                if values is not None:
                    publisher.publish(writer.message(stamp, values))

    def compared_reference(self, stamp: int) -> tuple:
        """
        Return the reference the pose stamped ``stamp`` is compared with: ``(stamp, x_d, ...)``.

        The one stamped ``stamp``; with ``delay_compensation: reference_time`` that of step
        ``max(j - D, 0)`` (``core.sensing.compared_step``), the newest held at or before it.
        """
        if not self.compensates_delay:
            return self.reference
        step = messages.step_index(stamp, self.control_dt)
        if step is None:  # off the control grid: D steps of time earlier
            target = max(stamp - messages.stamp_ns(self.delay_steps, self.control_dt), 0)
        else:
            target = messages.stamp_ns(compared_step(step, self.delay_steps, True),
                                       self.control_dt)
        return self.references.at(target) or self.reference

    def _control(self, stamp: int) -> tuple[tuple, tuple, tuple | None]:
        """
        Step the PIDs for ``stamp``: ``(torques, errors, loops)``.

        ``loops``: the values of the two PID state messages, each ``None`` where nobody
        subscribes to it (``loops`` ``None``: the PIDs did not step, or nobody subscribes).
        """
        _, x, y, theta = self.pose
        _, x_d, y_d, theta_d = self.compared_reference(stamp)
        if not all(map(math.isfinite, (x, y, theta, x_d, y_d, theta_d))):
            self.get_logger().warning(
                f'non-finite input at t = {stamp * 1e-9:.4f} s (pose {x}, {y}, {theta}; '
                f'reference {x_d}, {y_d}, {theta_d}): answering zero torque',
                throttle_duration_sec=2.0)
            return (0.0, 0.0), NAN_ERRORS, None
        if stamp == 0 and self.robot.reference_source == 'topic':
            self.pair.reset()
        errors = self.pair.errors(x, y, theta, x_d, y_d, theta_d)  # /tracking_error's
        azimuth_error, distance_error = self.pair.controller_errors(x, y, theta, x_d, y_d,
                                                                    theta_d)
        tau_right, tau_left, velocity, azimuth = self.pair.step_detail(distance_error,
                                                                       azimuth_error)
        wanted = [publisher.get_subscription_count() > 0 for publisher in self.pid_publishers]
        if not any(wanted):  # the state is for viewers and recordings: none, no work
            return (tau_right, tau_left), errors, None
        limit = self.pair.settings[C_LIMIT]
        azimuth_state = None
        if wanted[1]:
            azimuth_state = azimuth + (limit, cross_track_error(errors[0], errors[1], theta_d))
        return ((tau_right, tau_left), errors,
                (velocity + (limit,) if wanted[0] else None, azimuth_state))
