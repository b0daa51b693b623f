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
The robot on a running graph as a ``core.plant.Plant``, for ``excite --graph``.

Torques go out on ``/wheel_torques`` (labelled and stamped as the controller node sends
them), the state comes back on the odometry (``/odom`` or any topic): the pose, and the wheel
speeds from its twist (``robot.wheel_speeds``, the configuration's ``R`` and ``L``). Any node
that publishes it and takes the torques is a robot: our ``simulator`` or
``mujoco_simulator`` in lockstep (each torque names the step of the ``/odom`` it answers;
``/simulator/reset`` starts the run at ``t = 0`` when the service exists, from rest and long
enough: see ``prepare_simulator``) or in real time, or a real robot's drivers: with an
efforts topic the torques also go there as plain efforts in a joint order, what ros2_control's
effort controllers take. A step waits for the next odometry (a newer stamp); none within the
timeout, the end of the simulator's episode or a stop request ends the run
(``PlantStopped``). At the end the wheels get zero torque.
"""

from __future__ import annotations

import math
import re
import time

from diffdrive_pid.core.errors import RunFailure
from diffdrive_pid.core.plant import PlantStopped, State
from diffdrive_pid.records.decode import read_pose
from diffdrive_pid.records.names import joint_order_indices
from diffdrive_pid.ros import messages
from rcl_interfaces.msg import Parameter as ParameterMessage
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import Trigger

SPIN_PERIOD = 0.05  # s
DISCOVERY_QUIET = 2.0  # s without a new driver of the wheels before the run
DRIVER_CHECK = 50      # steps between looks for another driver of the wheels during the run
SIMULATOR = 'simulator'
EXCITATION_SETTINGS = ('trajectory.t_end', 'initial_state')  # set for the run, put back


class GraphPlant:
    """A running graph's robot, stepped one ``/odom`` at a time (module doc)."""

    def __init__(self, node, executor, robot, timeout: float = 2.0, stop=None,
                 odom_topic: str = messages.ODOM_TOPIC, efforts_topic: str = '',
                 joint_order: tuple[str, ...] = tuple(reversed(messages.WHEEL_JOINTS))) -> None:
        self.node, self.executor, self.robot = node, executor, robot
        self.timeout, self.stop = timeout, stop
        self.publisher = node.create_publisher(messages.Float64MultiArray,
                                               messages.TORQUE_TOPIC, messages.CONTROL_QOS)
        # a ros2_control robot's effort controller: plain efforts in its joint order
        self.efforts = (node.create_publisher(messages.Float64MultiArray, efforts_topic,
                                              messages.CONTROL_QOS) if efforts_topic else None)
        self.order = joint_order_indices(joint_order, 'the joint order')
        self.odometry = node.create_subscription(messages.Odometry, odom_topic,
                                                 self._on_odom, messages.STREAM_QOS)
        node.create_subscription(messages.String, messages.EPISODE_END_TOPIC, self._on_end,
                                 messages.CONTROL_QOS)
        self.reset_client = node.create_client(Trigger, messages.SIMULATOR_RESET)
        self.writer = messages.LabelledArrayWriter(messages.TORQUE_LABELS)
        self.latest: tuple[int, State] | None = None
        self.episode: int | None = None   # the simulator's episode of the run, if it has one
        self.ended = ''
        self.stamps: list[int] = []
        self._previous: list[Parameter] = []

    # --- the graph --------------------------------------------------------------------------

    def _on_odom(self, msg) -> None:
        stamp, x, y, theta = read_pose(msg)
        twist = msg.twist.twist
        omega_right, omega_left = self.robot.wheel_speeds(twist.linear.x, twist.angular.z)
        self.latest = stamp, (x, y, theta, omega_right, omega_left)

    def _on_end(self, msg) -> None:
        try:
            end = messages.read_episode_end(msg)
        except messages.MessageError:
            return
        if self.episode is not None and end['episode'] == self.episode:
            self.ended = f"ended with the simulator's episode {self.episode} ({end['reason']})"

    def _spin_until(self, done, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not done():
            if self.stop is not None and self.stop.requested:
                raise PlantStopped(f'was {self.stop.reason or "interrupted"}')
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return done()
            self.executor.spin_once(timeout_sec=min(SPIN_PERIOD, remaining))
        return True

    def wait_for_robot(self, wait: float) -> None:
        """Wait for the odometry and a taker of the torques; refuse a second driver."""
        odom = self.odometry.topic_name
        torques = self.node.resolve_topic_name(messages.TORQUE_TOPIC)
        output = self.efforts if self.efforts is not None else self.publisher

        def taken() -> bool:
            return output.get_subscription_count() > 0
        found = self._spin_until(lambda: self.odometry.get_publisher_count() > 0 and taken(),
                                 wait)
        if not found:
            missing = [what for what, there in (
                (f'a publisher of {odom}', self.odometry.get_publisher_count() > 0),
                (f'a subscriber of {output.topic_name}', taken())) if not there]
            raise RunFailure(f'no robot found within {wait:g} s (missing {" and ".join(missing)})'
                             ': start one, e.g. `ros2 run diffdrive_pid simulator`')
        self._spin_until(lambda: self.reset_client.service_is_ready(), min(wait, 1.0))
        # discovery goes on after the robot is found: let the drivers' count settle first
        count, quiet_since = self.node.count_publishers(torques), time.monotonic()
        while time.monotonic() - quiet_since < DISCOVERY_QUIET:
            self._spin_until(lambda: False, SPIN_PERIOD)
            if self.node.count_publishers(torques) != count:
                count, quiet_since = self.node.count_publishers(torques), time.monotonic()
        self.check_drivers()

    def check_drivers(self) -> None:
        """Raise ``RunFailure`` if another node publishes ``/wheel_torques``."""
        torques = self.node.resolve_topic_name(messages.TORQUE_TOPIC)
        others = [f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in
                  self.node.get_publishers_info_by_topic(torques)
                  if i.node_name != self.node.get_name()]
        if others:
            raise RunFailure(f'{", ".join(others)} also publishes {torques}: stop it first '
                             '(excite drives the wheels itself)')

    def prepare_simulator(self, seconds: float, dt: float) -> str:
        """
        Give our simulator an episode of ``seconds`` from rest; returns what was done.

        ``trajectory.t_end`` and ``initial_state: rest`` are set on its parameters (nothing
        when there is no ``/simulator``); ``restore_simulator`` puts the old values back.
        """
        client = AsyncParameterClient(self.node, SIMULATOR)
        if not self.reset_client.service_is_ready() or not client.services_are_ready():
            return ''
        future = client.get_parameters(list(EXCITATION_SETTINGS))
        if not self._spin_until(future.done, self.timeout) or future.result() is None:
            return 'the simulator did not answer for its parameters'
        self._previous = [Parameter.from_parameter_msg(ParameterMessage(name=name, value=value))
                          for name, value in zip(EXCITATION_SETTINGS, future.result().values)]
        t_end = math.ceil(seconds / dt - 1e-9) * dt
        wanted = [Parameter('trajectory.t_end', value=float(t_end)),
                  Parameter('initial_state', value='rest')]
        problem = self._set(client, wanted)
        if problem:
            self._previous = []
            return f'the simulator kept its episode: {problem}'
        return f"the simulator's trajectory.t_end set to {t_end:g} s, initial_state to rest"

    def restore_simulator(self) -> None:
        """Put back the simulator's parameters that ``prepare_simulator`` changed."""
        if self._previous:
            self._set(AsyncParameterClient(self.node, SIMULATOR), self._previous)

    def _set(self, client, parameters) -> str:
        future = client.set_parameters_atomically(parameters)
        # a stop request must not leave the simulator changed: wait without the stop flag
        deadline = time.monotonic() + self.timeout
        while not future.done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=SPIN_PERIOD)
        if not future.done() or future.result() is None:
            return 'it did not answer'
        result = future.result().result
        return '' if result.successful else result.reason

    # --- the Plant protocol -----------------------------------------------------------------

    def reset(self, state: State) -> State:
        """Start the simulator's episode if it has a reset; return the robot's state."""
        self.latest, self.ended, self.episode = None, '', None
        if self.reset_client.service_is_ready():
            future = self.reset_client.call_async(Trigger.Request())
            if not self._spin_until(future.done, self.timeout) or future.result() is None:
                raise RunFailure(f'{self.reset_client.srv_name} did not answer within '
                                 f'{self.timeout:g} s')
            started = re.fullmatch(r'episode (\d+) started', future.result().message)
            self.episode = int(started.group(1)) if started else None
            self._spin_until(lambda: self.latest is not None and self.latest[0] == 0,
                             self.timeout)
        else:
            self._spin_until(lambda: self.latest is not None, self.timeout)
        if self.latest is None:
            raise RunFailure(f'no {self.node.resolve_topic_name(messages.ODOM_TOPIC)} within '
                             f'{self.timeout:g} s of the start')
        self.stamps = [self.latest[0]]
        return self.latest[1]

    def step(self, tau_right: float, tau_left: float) -> State:
        """Send the torques for the last ``/odom``; return the state of the next one."""
        stamp = self.stamps[-1]
        if len(self.stamps) % DRIVER_CHECK == 0:
            self.check_drivers()  # a controller that joined mid-run: the data would be mixed
        self._send((tau_right, tau_left), stamp)
        if not self._spin_until(lambda: self.latest[0] > stamp or bool(self.ended),
                                self.timeout):
            raise PlantStopped(f'sent no newer {self.node.resolve_topic_name(messages.ODOM_TOPIC)}'
                               f' within {self.timeout:g} s')
        if self.latest[0] <= stamp:
            raise PlantStopped(self.ended)
        self.stamps.append(self.latest[0])
        return self.latest[1]

    def _send(self, torques: tuple[float, float], stamp: int) -> None:
        """Publish ``(tau_right, tau_left)`` on /wheel_torques and, if set, the efforts topic."""
        self.publisher.publish(self.writer.message(torques, stamp))
        if self.efforts is not None:
            self.efforts.publish(messages.Float64MultiArray(
                data=[float(torques[i]) for i in self.order]))

    def release(self) -> None:
        """
        Command zero torque; on our simulator, until its episode ends (at most 1 s).

        Lockstep waits for a torque at every step: answering the last steps with zero ends
        the episode instead of leaving the simulator waiting.
        """
        deadline = time.monotonic() + (1.0 if self.episode is not None else 0.2)
        answered = None
        while time.monotonic() < deadline and not self.ended:
            stamp = self.latest[0] if self.latest is not None else 0
            if stamp != answered:
                self._send((0.0, 0.0), stamp)
                answered = stamp
            self.executor.spin_once(timeout_sec=SPIN_PERIOD)
