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
The node graph driven the way a ROS user drives it: the real ``ros2`` command line.

Skipped (with the reason) when ros2cli is not installed. It is not on PyPI: install ros2cli
(jazzy) and rosidl_runtime_py from their sources into a venv with the ROS 2 wheels; point
``DIFFDRIVE_PID_ROS2`` at its ``bin/ros2`` or put it on ``PATH``. The nodes run from this
interpreter; ``ros2`` runs from its own venv, whose prefix is put on ``AMENT_PREFIX_PATH``
(without it ``ros2 interface`` and ``ros2 service call`` find no message packages).
"""

import os
from pathlib import Path
import shutil
import signal
import subprocess
import threading
import time

from graph_helpers import output, start_node, stop
import pytest

ROS2 = os.environ.get('DIFFDRIVE_PID_ROS2') or shutil.which('ros2')
pytestmark = pytest.mark.skipif(
    ROS2 is None, reason='the ros2 command line is not installed (see the module docstring)')
NODES = ('simulator', 'controller', 'trajectory')


def ros2_env() -> dict:
    env = os.environ.copy()
    prefix = str(Path(ROS2).resolve().parent.parent)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(
        p for p in (prefix, env.get('AMENT_PREFIX_PATH', '')) if p)
    return env


def ros2(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([ROS2, *args], env=ros2_env(), capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope='module')
def graph():
    processes = [start_node('simulator', '--no-autostart'), start_node('controller'),
                 start_node('trajectory')]
    try:
        deadline = time.monotonic() + 60
        while True:
            names = ros2('node', 'list').stdout.split()
            if all(f'/{name}' in names for name in NODES):
                break
            assert time.monotonic() < deadline, f'nodes not listed: {names}'
            time.sleep(0.5)
        yield processes
    finally:
        stop(processes)
        ros2('daemon', 'stop')
    for process in processes:
        assert 'Traceback' not in output(process)


def test_node_and_topic_list(graph):
    topics = ros2('topic', 'list', '-t').stdout
    for line in ('/odom [nav_msgs/msg/Odometry]', '/clock [rosgraph_msgs/msg/Clock]',
                 '/tracking_error [std_msgs/msg/Float64MultiArray]',
                 '/simulator/episode_end [std_msgs/msg/String]',
                 '/joint_states [sensor_msgs/msg/JointState]'):
        assert line in topics, topics
    services = ros2('service', 'list').stdout.split()
    assert '/simulator/reset' in services and '/controller/reset' in services


def test_param_describe_gives_each_parameter_its_own_descriptor(graph):
    result = ros2('param', 'describe', '/controller', 'velocity.kp', 'azimuth.kd',
                  'torque_limit')
    assert result.returncode == 0, result.stderr
    blocks = result.stdout.split('Parameter name: ')[1:]
    assert [block.split('\n')[0] for block in blocks] == ['velocity.kp', 'azimuth.kd',
                                                          'torque_limit']
    assert 'Type: double' in blocks[0] and 'Min value: 0.0' in blocks[0]
    assert 'proportional gain of the velocity PID' in blocks[0]
    assert 'derivative gain of the azimuth PID' in blocks[1]


def test_param_set_keeps_a_gain_a_double(graph):
    refused = ros2('param', 'set', '/controller', 'velocity.kp', '120')
    assert 'Wrong parameter type' in refused.stdout + refused.stderr
    assert 'successful' in ros2('param', 'set', '/controller', 'velocity.kp', '120.0').stdout
    assert 'Double value is: 120.0' in ros2('param', 'get', '/controller', 'velocity.kp').stdout
    negative = ros2('param', 'set', '/controller', 'velocity.kp', '-1.0')
    assert 'out of range' in negative.stdout + negative.stderr
    ros2('param', 'set', '/controller', 'velocity.kp', '50.0')


def test_service_call_runs_an_episode_and_the_documented_echo_sees_every_sample(graph):
    """``ros2 topic echo`` with the QoS docs/node_graph.md gives: all 501 samples."""
    echo = subprocess.Popen(
        [ROS2, 'topic', 'echo', '/tracking_error', '--csv', '--qos-reliability', 'reliable',
         '--qos-depth', '1000'], env=ros2_env(), stdout=subprocess.PIPE, text=True,
        start_new_session=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(echo.stdout), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 30
        while 'Subscription count: 0' in ros2('topic', 'info', '/tracking_error').stdout:
            assert time.monotonic() < deadline, 'the echo never subscribed'
            time.sleep(0.5)
        result = ros2('service', 'call', '/simulator/reset', 'std_srvs/srv/Trigger')
        assert result.returncode == 0, result.stderr
        assert "message='episode" in result.stdout and "started'" in result.stdout
        deadline = time.monotonic() + 30
        while len(lines) < 501 and time.monotonic() < deadline:
            time.sleep(0.2)
    finally:
        os.killpg(echo.pid, signal.SIGINT)
        echo.wait(timeout=10)
    stamps = [line.split(',')[6] for line in lines if line.startswith('ex,ey,etheta,ed')]
    assert stamps[0] == 't_ns:0' and len(stamps) == 501


def test_interface_show_finds_the_message_packages(graph):
    result = ros2('interface', 'show', 'nav_msgs/msg/Odometry')
    assert result.returncode == 0, result.stderr
    assert 'geometry_msgs/PoseWithCovariance pose' in result.stdout
