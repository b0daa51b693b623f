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

"""The controller towards a real robot: ros2_control efforts, the watchdog, certified gains."""

import os
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from diffdrive_pid.core.references import reference
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.node_support import make_executor
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
import yaml

EFFORTS = 'effort_controller/commands'  # relative: in each test's namespace
ODOM = 'robot/odom'
GAINS = [3.0, 0.3, 0.3, 2.0, 0.1, 0.1, 1.0]


@pytest.fixture(scope='module')
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


class Robot:
    """A stand-in for a robot's drivers: odometry out, efforts and diagnostics in."""

    def __init__(self, executor, namespace):
        self.executor = executor
        self.node = rclpy.create_node('robot_probe', namespace=namespace)
        executor.add_node(self.node)
        self.efforts, self.torques, self.diagnostics = [], [], []
        self.odometry = self.node.create_publisher(messages.Odometry, ODOM,
                                                   messages.STREAM_QOS)
        self.node.create_subscription(messages.Float64MultiArray, EFFORTS,
                                      lambda m: self.efforts.append(list(m.data)),
                                      messages.CONTROL_QOS)
        self.node.create_subscription(messages.Float64MultiArray, messages.TORQUE_TOPIC,
                                      self._on_torques, messages.CONTROL_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics',
                                      lambda m: self.diagnostics.append(m.status[0]), 10)
        self.writer = messages.OdometryWriter()

    def _on_torques(self, msg):
        self.torques.append(messages.read_labelled_array(msg, messages.TORQUE_LABELS))

    def spin_until(self, done, timeout=10.0):
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
        return done()

    def send(self, stamp, x, y, theta, v=0.0, theta_dot=0.0):
        self.odometry.publish(self.writer.message(stamp, x, y, theta, v, theta_dot))


def make_controller(executor, namespace, **parameters):
    from diffdrive_pid.ros.controller import ControllerNode
    # a long odometry timeout but where the test is about it: a loaded machine can stall
    overrides = [Parameter(key, value=value) for key, value in dict(
        {'input.odom_topic': ODOM, 'input.reference': 'internal', 'output.topic': EFFORTS,
         'output.joint_order': ['left_wheel_joint', 'right_wheel_joint'],
         'watchdog.odom_timeout': 5.0}, **parameters).items()]
    controller = ControllerNode(load_scenario(), gains=GAINS, namespace=namespace,
                                parameter_overrides=overrides)
    executor.add_node(controller)
    return controller


@pytest.fixture
def graph(ros, request):
    executor = make_executor()
    namespace = f'/robot_{request.node.name[:20].replace("[", "_").replace("]", "_")}'
    robot = Robot(executor, namespace)
    controller = make_controller(executor, namespace, **getattr(request, 'param', {}))
    efforts = robot.node.resolve_topic_name(EFFORTS)
    assert robot.spin_until(lambda: robot.odometry.get_subscription_count() > 0
                            and robot.node.count_publishers(efforts) > 0)
    # /diagnostics is global: wait for this controller's first report on it
    name = controller.get_fully_qualified_name()
    assert robot.spin_until(lambda: any(s.name.startswith(name) for s in robot.diagnostics))
    yield robot, controller
    executor.remove_node(controller)
    controller.destroy_node()
    robot.node.destroy_node()
    executor.shutdown()


def drive(robot, steps, start=0, dt=0.01, offset=0.0):
    """Send odometry on the circle's reference (``offset`` m to its side), one per ``dt``."""
    trajectory = load_scenario().trajectory
    for k in range(start, start + steps):
        sample = reference(trajectory, k * dt)
        robot.send(round(k * dt * 1e9), float(sample.x[0]), float(sample.y[0]) + offset,
                   float(sample.theta[0]), 1.0, 1.0)
        count = len(robot.efforts)
        robot.spin_until(lambda: len(robot.efforts) > count, 2.0)


def test_efforts_go_out_in_joint_order_with_the_internal_reference(graph):
    robot, _ = graph
    drive(robot, 20, offset=0.02)
    assert len(robot.efforts) == 20 and robot.spin_until(lambda: len(robot.torques) >= 20)
    for effort, (stamp, (right, left)) in zip(robot.efforts, robot.torques):
        assert effort == [left, right]
    # off to the side of the path: the wheels differ (the line of sight turns the robot back)
    assert any(abs(left - right) > 1e-6 for left, right in robot.efforts)
    assert robot.spin_until(lambda: any(s.level == DiagnosticStatus.OK for s in
                                        robot.diagnostics), 3.0)


@pytest.mark.parametrize('graph', [{'watchdog.odom_timeout': 1.0}], indirect=True)
def test_old_odometry_zeroes_the_efforts_until_a_reset(graph):
    robot, controller = graph
    drive(robot, 5)
    count = len(robot.efforts)
    # no odometry for longer than the 1 s timeout
    assert robot.spin_until(lambda: len(robot.efforts) > count, 5.0), robot.efforts
    assert robot.efforts[-1] == [0.0, 0.0]
    assert robot.spin_until(lambda: any(s.level == DiagnosticStatus.ERROR
                                        for s in robot.diagnostics), 3.0)
    errors = [s for s in robot.diagnostics if s.level == DiagnosticStatus.ERROR]
    assert errors and f'odometry {robot.node.resolve_topic_name(ODOM)} is ' in \
        errors[-1].message and 's old (watchdog.odom_timeout 1 s)' in errors[-1].message
    count = len(robot.efforts)
    drive(robot, 3, start=5)
    assert len(robot.efforts) == count  # held at zero: nothing more is sent
    from std_srvs.srv import Trigger
    client = robot.node.create_client(Trigger, f'{controller.get_namespace()}/controller/reset')
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    assert robot.spin_until(future.done)
    drive(robot, 3)
    assert len(robot.efforts) == count + 3 and robot.efforts[-1] != [0.0, 0.0]


def test_a_position_error_beyond_the_bound_stops_the_robot(graph):
    robot, _ = graph
    drive(robot, 3)
    drive(robot, 1, start=3, offset=0.8)
    assert robot.efforts[-1] == [0.0, 0.0]
    assert robot.spin_until(lambda: any('position error 0.8' in s.message
                                        for s in robot.diagnostics), 3.0)


def test_gains_change_only_while_the_robot_stands_still(graph):
    robot, controller = graph
    client = AsyncParameterClient(robot.node, f'{controller.get_namespace()}/controller')
    assert robot.spin_until(client.services_are_ready)

    def set_kp(value):
        future = client.set_parameters([Parameter('velocity.kp', value=value)])
        assert robot.spin_until(future.done)
        return future.result().results[0]
    drive(robot, 3)
    refused = set_kp(5.0)
    assert not refused.successful and 'the robot is moving' in refused.reason
    robot.send(round(0.03 * 1e9), 0.0, 0.0, 0.0, 0.0, 0.0)  # it stopped
    robot.spin_until(lambda: False, 0.1)
    assert set_kp(5.0).successful and controller.pair.gains[0] == 5.0


def run(*args, timeout=60):
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], capture_output=True,
                          text=True, timeout=timeout, env=os.environ.copy())


@pytest.mark.parametrize('args, message', [
    (['-p', 'output.joint_order:=[left_wheel_joint, caster]'], "(unknown: 'caster')"),
    (['-p', 'input.reference:=magic'], 'input.reference must be one of topic, internal'),
    (['-p', 'watchdog.odom_timeout:=-1.0'], 'watchdog.odom_timeout must be >= 0'),
])
def test_bad_robot_parameters_are_one_line_and_exit_2(args, message):
    result = run('controller', '--ros-args', *args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr


def test_an_uncertified_gains_file_is_refused_unless_asked(tmp_path):
    gains = tmp_path / 'gains.yaml'
    gains.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'velocity': {'kp': 3.0, 'ki': 0.3, 'kd': 0.3},
        'azimuth': {'kp': 2.0, 'ki': 0.1, 'kd': 0.1}}}}))
    result = run('controller', '--gains-file', str(gains))
    assert result.returncode == 2 and 'is not certified (no certificate.json beside' in \
        result.stderr
    (tmp_path / 'certificate.json').write_text('{"verdict": "pass", "gains_sha256": "0"}')
    result = run('controller', '--gains-file', str(gains))
    assert result.returncode == 2 and 'certifies other gains' in result.stderr
    process = subprocess.Popen([sys.executable, '-m', 'diffdrive_pid', 'controller',
                                '--gains-file', str(gains), '--uncertified'],
                               env=os.environ.copy(), stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            process.wait(timeout=4)  # it runs
    finally:
        os.killpg(process.pid, 2)
        process.wait(timeout=10)


def test_stop_holds_zero_effort_until_a_reset(graph):
    """``/controller/stop``: zero on both outputs, ERROR on /diagnostics, until ``reset``."""
    from std_srvs.srv import Trigger
    robot, controller = graph
    drive(robot, 3, offset=0.02)
    assert robot.efforts[-1] != [0.0, 0.0]

    def call(service):
        client = robot.node.create_client(
            Trigger, f'{controller.get_namespace()}/controller/{service}')
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(Trigger.Request())
        assert robot.spin_until(future.done) and future.result().success
    call('stop')
    assert robot.efforts[-1] == [0.0, 0.0]
    count = len(robot.efforts)
    assert robot.spin_until(lambda: len(robot.torques) >= 3)
    torques = len(robot.torques)
    for k in (3, 4):
        robot.send(round(k * 0.01 * 1e9), 0.0, 0.02, 0.0, 1.0, 1.0)
    assert robot.spin_until(lambda: len(robot.torques) >= torques + 2)
    assert len(robot.efforts) == count  # held at zero: nothing more goes to the robot
    assert all(values == (0.0, 0.0) for _, values in robot.torques[torques:])
    assert robot.spin_until(lambda: any('stopped by' in s.message and
                                        s.level == DiagnosticStatus.ERROR
                                        for s in robot.diagnostics), 3.0)
    call('reset')
    drive(robot, 2, offset=0.02)
    assert len(robot.efforts) == count + 2 and robot.efforts[-1] != [0.0, 0.0]
