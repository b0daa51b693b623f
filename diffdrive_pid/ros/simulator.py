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
``simulator``: the plant, stepped by the core's RK4 model, publishing ``/clock`` and ``/odom``.

    simulator [--preset NAME] [--config FILE] [--trajectory SHAPE]
              [--mode lockstep|realtime] [--no-autostart] [--ros-args ...]

Lockstep: control step ``j`` (period ``h = dt / substeps``) is published as ``/clock`` and
``/odom`` stamped ``round(j h 1e9)`` ns; the plant advances one RK4 step of ``h`` only when the
``/wheel_torques`` stamped for step ``j`` arrives, clipped to ``robot.tau_max``.
``/odom`` is what the robot's sensors report (``sensing.*``: the pose ``delay_samples`` samples
ago plus the scenario's fixed noise sequence, as the core's kernel sees it);
``/simulator/ground_truth`` (nav_msgs/Odometry) is the true state of step ``j``, and
``/joint_states`` (sensor_msgs/JointState, ``right_wheel_joint``, ``left_wheel_joint``) the
wheel angles (from 0 at the episode's start, ``core.model.wheel_turn``), the wheel speeds and
the torques applied over step ``j``, published as the plant takes the step.
If no torque arrives within ``retry_timeout`` wall seconds the same step is published again.
After the last sample ``N = t_end / dt`` the episode ends (no torque is applied after it).
Real time: a wall timer of period ``h`` steps the plant with the last torque received.

An episode starts on ``/simulator/reset`` (std_srvs/Trigger; the reply says ``episode <n>
started``) or, with ``autostart``, once a controller and a trajectory node are matched. Its end
is published on ``/simulator/episode_end`` (see ``messages``); a non-finite pose ends it as
``diverged`` with a log line: a WARN each time under non-finite torques (a fault), else an INFO
at most every ``DIVERGED_PERIOD`` (10 s) that counts the ones held back since, and the count
still held when the node ends (a tuning session diverges thousands of candidates).
"""

from __future__ import annotations

import math
import time

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.model import body_velocity, limit_torque, wheel_turn
from diffdrive_pid.core.plant import ModelPlant, Plant
from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.core.sensing import pose_covariance, PoseSensor
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.node_support import (CountedLines, declare, describe,
                                            ScenarioParameters, SIMULATOR_SECTIONS)
from rcl_interfaces.msg import SetParametersResult
from rclpy import clock as rclpy_clock
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

MODES = ('lockstep', 'realtime')
DIVERGED_PERIOD = 10.0  # s between two INFO lines of diverged episodes (the rest counted)


class SimulatorNode(Node):
    """
    The robot of eq 8: state ``[x, y, theta, omega_R, omega_L]``, one RK4 step per torque.

    The plant is ``make_plant(scenario)`` (a ``core.plant.Plant``); ``mujoco_simulator``
    subclasses this node with MuJoCo's. ``SECTIONS`` are the scenario sections it declares.
    """

    SECTIONS = SIMULATOR_SECTIONS

    def __init__(self, scenario: Scenario | None = None, mode: str = 'lockstep',
                 autostart: bool = True, retry_timeout: float = 0.1,
                 name: str = 'simulator', **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.scenario_parameters = ScenarioParameters(self, scenario or Scenario(),
                                                      self.SECTIONS)
        declare(self, 'mode', mode, describe(
            'mode', mode, 'lockstep: step when the torque arrives; realtime: a wall timer of '
            'dt/substeps (applies at the next reset)', choices=MODES))
        declare(self, 'autostart', autostart, describe(
            'autostart', autostart, 'start episode 1 once a controller and a trajectory node '
            'are matched'))
        declare(self, 'retry_timeout', float(retry_timeout), describe(
            'retry_timeout', float(retry_timeout), 'lockstep: publish a step again after this '
            'long without its torque [s] (> 0)'))
        self._check_own({'mode': self.get_parameter('mode').value,
                         'retry_timeout': self.get_parameter('retry_timeout').value})
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self.scenario_parameters.commit)

        self.clock_publisher = self.create_publisher(Clock, messages.CLOCK_TOPIC,
                                                     messages.CONTROL_QOS)
        self.odom_publisher = self.create_publisher(messages.Odometry, messages.ODOM_TOPIC,
                                                    messages.STREAM_QOS)
        self.end_publisher = self.create_publisher(messages.String, '~/episode_end',
                                                   messages.CONTROL_QOS)
        self.truth_publisher = self.create_publisher(messages.Odometry, '~/ground_truth',
                                                     messages.STREAM_QOS)
        self.joint_publisher = self.create_publisher(messages.JointState,
                                                     messages.JOINT_STATES_TOPIC,
                                                     messages.STREAM_QOS)
        self.create_subscription(messages.Float64MultiArray, messages.TORQUE_TOPIC,
                                 self._on_torques, messages.CONTROL_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.odometry = messages.OdometryWriter()
        self.truth = messages.OdometryWriter()
        self.joints = messages.JointStateWriter()

        self.episode = 0
        self.running = False
        self.step = 0
        self.state = (0.0,) * 5
        self.wheel_angles = [0.0, 0.0]  # right, left (rad) since the episode's start
        self.held_torques = (0.0, 0.0)
        self.held_stamp = None
        self.stale_torques = 0
        self.diverged_lines = CountedLines(DIVERGED_PERIOD)
        self.max_late = 0.0
        self.retries = 0
        self._published_at = 0.0
        self._started_at = 0.0
        self._load(self.scenario_parameters.scenario)
        self._realtime_timer = None
        # steady, not ROS time: with use_sim_time that would wait for our own /clock
        self._wall = rclpy_clock.Clock(clock_type=rclpy_clock.ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(self.get_parameter('retry_timeout').value,
                                           self._on_watchdog, clock=self._wall)

    # --- parameters -------------------------------------------------------------------------

    def _check_own(self, values: dict) -> None:
        if 'mode' in values and values['mode'] not in MODES:
            raise UsageError(f'mode must be one of {", ".join(MODES)}, got {values["mode"]!r}')
        timeout = values.get('retry_timeout', 1.0)
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or \
                not math.isfinite(timeout) or timeout <= 0:
            raise UsageError(f'retry_timeout must be a number > 0, got {timeout!r}')

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        try:
            self._check_own({p.name: p.value for p in parameters})
        except UsageError as error:
            return SetParametersResult(successful=False, reason=str(error))
        result = self.scenario_parameters.check(parameters)
        if result is not None and result.successful:
            try:
                self.check_plant(self.scenario_parameters.pending)
            except UsageError as error:
                return SetParametersResult(successful=False, reason=str(error))
        return result or SetParametersResult(successful=True)

    def make_plant(self, scenario: Scenario) -> Plant:
        """Return the plant of ``scenario``: the core's RK4 model."""
        return ModelPlant(scenario)

    def check_plant(self, scenario: Scenario) -> None:
        """Raise ``UsageError`` if ``scenario`` has no plant (the model has one always)."""

    def _load(self, scenario: Scenario) -> None:
        """Take the scenario's model, sampling and initial state (at the start of an episode)."""
        self.scenario = scenario
        self.params = scenario.robot.packed()
        self.tau_max = scenario.robot.tau_max
        self.plant = self.make_plant(scenario)
        self.sensor = PoseSensor(scenario)
        self.odometry.msg.pose.covariance = pose_covariance(scenario)  # what the noise is
        self.initial = tuple(float(v) for v in scenario.initial_state_vector())
        self.control_dt = scenario.control_dt
        self.substeps = scenario.sampling.substeps
        self.last_step = scenario.n_steps * self.substeps
        self.mode = self.get_parameter('mode').value

    # --- episodes ---------------------------------------------------------------------------

    def start_episode(self) -> int:
        """Begin a new episode at ``t = 0`` from the initial state; returns its number."""
        if self.running:
            self._end('interrupted', self.step // self.substeps)
        self._load(self.scenario_parameters.scenario)
        self.episode += 1
        self.running = True
        self.step = 0
        self.state = self.plant.reset(self.initial)
        self.wheel_angles = [0.0, 0.0]
        self.seen = self.sensor.measure(0, self.state)
        self.held_torques = (0.0, 0.0)
        self.held_stamp = None
        self.stale_torques = 0
        self.retries = 0
        self.bad_torque = ''  # the first non-finite torque of the episode, as received
        self.max_late = 0.0  # real time: the worst delay of a step behind its schedule, s
        self._publish_step()
        if self.mode == 'realtime':
            self._started_at = time.monotonic()
            self._realtime_timer = self.create_timer(self.control_dt, self._on_tick,
                                                     clock=self._wall)
        return self.episode

    def _end(self, reason: str, sample: int, cause: str = '') -> None:
        self.running = False
        if self._realtime_timer is not None:
            self.destroy_timer(self._realtime_timer)
            self._realtime_timer = None
        self.end_publisher.publish(messages.episode_end_message(
            self.episode, reason, sample, self.scenario.sampling.dt, self.step,
            self.stale_torques, cause, self.max_late if self.mode == 'realtime' else None))

    def _publish_step(self) -> None:
        """Publish ``/clock``, the ground truth and the sensed ``/odom`` of the current step."""
        stamp = messages.stamp_ns(self.step, self.control_dt)
        self.clock_publisher.publish(messages.clock_message(stamp))
        for publisher, writer, state in ((self.truth_publisher, self.truth, self.state),
                                         (self.odom_publisher, self.odometry, self.seen)):
            x, y, theta, omega_right, omega_left = state
            v, theta_dot = body_velocity(omega_right, omega_left, self.params)
            publisher.publish(writer.message(stamp, x, y, theta, v, theta_dot))
        self._published_at = time.monotonic()

    def _advance(self, tau_right: float, tau_left: float) -> None:
        """Hold the torques over one RK4 step, or end the episode after the last sample."""
        if self.step >= self.last_step:
            self._end('completed', self.step // self.substeps)
            return
        if not self.bad_torque and not (math.isfinite(tau_right) and math.isfinite(tau_left)):
            self.bad_torque = (f'received non-finite /wheel_torques [{tau_right!r}, '
                               f'{tau_left!r}] for t = {self.step * self.control_dt:.4f} s')
        tau_right = limit_torque(tau_right, self.tau_max)
        tau_left = limit_torque(tau_left, self.tau_max)
        self.joint_publisher.publish(self.joints.message(
            messages.stamp_ns(self.step, self.control_dt), self.state[3], self.state[4],
            tau_right, tau_left, position=self.wheel_angles))
        before = self.state
        self.state = self.plant.step(tau_right, tau_left)
        self.wheel_angles = [angle + wheel_turn(self.control_dt, before[3 + k], self.state[3 + k])
                             for k, angle in enumerate(self.wheel_angles)]
        self.step += 1
        self.seen = self.sensor.measure(self.step, self.state)
        self._publish_step()
        x, y, theta = self.state[:3]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
            sample = -(-self.step // self.substeps)
            cause = (f'non-finite state at t = {self.step * self.control_dt:.4f} s (sample '
                     f'{sample})' + (f': {self.bad_torque}' if self.bad_torque else
                                     ' under finite torques'))
            # bad candidates diverge all the time while tuning (a line per DIVERGED_PERIOD s,
            # with a count); bad input is a fault, every time (two calls: rclpy refuses one
            # call site that logs at two severities)
            text = f'episode {self.episode} diverged: {cause}'
            if self.bad_torque:
                self.get_logger().warning(text)
            elif (line := self.diverged_lines.take(text)) is not None:
                self.get_logger().info(line)
            self._end('diverged', sample, cause)

    def destroy_node(self) -> None:
        """Log the count of diverged episodes still held back, then destroy the node."""
        if (line := self.diverged_lines.flush()) is not None:
            self.get_logger().info(line)
        super().destroy_node()

    # --- callbacks --------------------------------------------------------------------------

    def _on_reset(self, request, response):
        episode = self.start_episode()
        response.success = True
        response.message = f'episode {episode} started'
        return response

    def _on_torques(self, msg) -> None:
        try:
            stamp, (tau_right, tau_left) = messages.read_labelled_array(
                msg, messages.TORQUE_LABELS)
        except messages.MessageError as error:
            self.get_logger().warning(f'ignoring /wheel_torques: {error}',
                                      throttle_duration_sec=2.0)
            return
        if self.mode == 'realtime':
            self.held_torques, self.held_stamp = (tau_right, tau_left), stamp
        elif stamp is None:
            self.get_logger().warning('ignoring /wheel_torques without a t_ns: stamp in its '
                                      'layout: in lockstep a torque must name its step',
                                      throttle_duration_sec=2.0)
        elif self.running and stamp == messages.stamp_ns(self.step, self.control_dt):
            self._advance(tau_right, tau_left)

    def _on_tick(self) -> None:
        """
        Real time: step with the torque held, up to the step the wall clock has reached.

        A late timer is caught up with several steps of the held torque, as a real plant
        would move on; steps whose torque was not the answer to the step before are counted.
        """
        elapsed = time.monotonic() - self._started_at
        due = int(elapsed / self.control_dt)
        if self.step < due:
            self.max_late = max(self.max_late, elapsed - (self.step + 1) * self.control_dt)
        while self.running and self.step < due:
            if self.held_stamp != messages.stamp_ns(self.step, self.control_dt):
                self.stale_torques += 1
            self._advance(*self.held_torques)

    def _on_watchdog(self) -> None:
        """Autostart once the graph is matched; re-publish a step nobody answered."""
        if not self.running:
            if self.episode == 0 and self.get_parameter('autostart').value and \
                    self._graph_matched():
                self.get_logger().info('controller and trajectory matched: starting episode 1')
                self.start_episode()
            return
        if self.mode != 'lockstep':
            return
        timeout = self.get_parameter('retry_timeout').value
        if time.monotonic() - self._published_at >= timeout:
            self.retries += 1
            self.get_logger().info(
                f'no /wheel_torques for t = {self.step * self.control_dt:.4f} s within '
                f'{timeout:g} s: publishing it again (is a controller and a trajectory '
                'node running?)', throttle_duration_sec=5.0)
            self._publish_step()

    def _graph_matched(self) -> bool:
        return (self.odom_publisher.get_subscription_count() > 0
                and self.clock_publisher.get_subscription_count() > 0
                and self.count_publishers(messages.TORQUE_TOPIC) > 0)
