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

"""``excite --graph`` against real node processes: the same run as on the model, refusals."""

import os
import signal
import subprocess
import sys
import time

from diffdrive_pid.records.wheels import read_wheel_recording
from graph_helpers import output, start_node, stop, wait_for_output
import numpy as np
import pytest
import rclpy


def excite(*args, timeout=120):
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'excite', *args],
                          capture_output=True, text=True, timeout=timeout, env=os.environ.copy(),
                          start_new_session=True)


@pytest.fixture(scope='module')
def simulator():
    process = start_node('simulator')
    try:
        yield process
    finally:
        stop([process])


def test_a_graph_run_is_the_model_run(simulator, tmp_path):
    on_graph, on_model = tmp_path / 'graph.mcap', tmp_path / 'model.mcap'
    result = excite('--graph', '--duration', '4', '--wait', '20', '-o', str(on_graph))
    assert result.returncode == 0, result.stderr
    assert 'trajectory.t_end set to 4.01 s, initial_state to rest' in result.stderr
    assert 'excite: 401 samples of 0.01 s on graph' in result.stdout
    assert excite('--duration', '4', '-o', str(on_model)).returncode == 0
    (graph, _), (model, _) = read_wheel_recording(on_graph), read_wheel_recording(on_model)
    assert len(graph.t) == len(model.t) == 401
    np.testing.assert_allclose(graph.t, model.t, atol=1e-9)
    np.testing.assert_allclose(graph.tau, model.tau, atol=1e-9)
    np.testing.assert_allclose(graph.omega, model.omega, atol=1e-9)
    np.testing.assert_allclose(graph.pose, model.pose, atol=1e-9)
    # and the simulator's episode ends with the excitation: nothing drives it afterwards
    again = excite('--graph', '--duration', '1', '--wait', '20', '-o', str(on_graph),
                   '--overwrite')
    assert again.returncode == 0 and 'excite: 101 samples' in again.stdout, again.stderr


def test_no_robot_is_one_line_and_exit_2(tmp_path):
    result = excite('--graph', '--wait', '1', '-o', str(tmp_path / 'run.mcap'),
                    '--ros-args', '-r', '__ns:=/nobody_here')
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and 'no robot found within 1 s (missing a publisher of ' \
        '/nobody_here/odom and a subscriber of /nobody_here/wheel_torques)' in lines[0], lines
    assert not (tmp_path / 'run.mcap').exists()


def test_a_second_driver_of_the_wheels_is_refused(simulator, tmp_path):
    controller = start_node('controller')
    try:
        rclpy.init()
        probe = rclpy.create_node('excite_test_probe')
        deadline = time.monotonic() + 30
        while probe.count_publishers('/wheel_torques') < 1 and time.monotonic() < deadline:
            rclpy.spin_once(probe, timeout_sec=0.1)
        probe.destroy_node()
        rclpy.shutdown()
        result = excite('--graph', '--wait', '20', '-o', str(tmp_path / 'run.mcap'))
    finally:
        stop([controller])
    # refused at the start (2), or found during the run on a loaded machine (1)
    assert result.returncode in (1, 2), result.stderr
    assert '/controller also publishes /wheel_torques: stop it first' in result.stderr
    assert 'Traceback' not in result.stderr
    assert not (tmp_path / 'run.mcap').exists()


def test_ctrl_c_keeps_what_was_recorded(simulator, tmp_path):
    from diffdrive_pid.ros import messages
    recording = tmp_path / 'run.mcap'
    rclpy.init()
    probe = rclpy.create_node('ctrl_c_probe')
    steps = set()  # the simulator's odometry stamps: it steps only when the excitation drives
    # it (a step it publishes again, unanswered, has the same stamp)
    probe.create_subscription(messages.Odometry, messages.ODOM_TOPIC,
                              lambda m: steps.add((m.header.stamp.sec, m.header.stamp.nanosec)),
                              1000)
    process = start_node('excite', '--graph', '--duration', '600', '--box', '1000',
                         '--max-speed', '1000', '--max-turn-rate', '1000', '--wait', '20',
                         '-o', str(recording))
    try:
        assert wait_for_output(process, 'trajectory.t_end set', timeout=60), output(process)
        deadline = time.monotonic() + 60
        while len(steps) < 150 and process.poll() is None and time.monotonic() < deadline:
            rclpy.spin_once(probe, timeout_sec=0.05)
        # the run is well under way (a wheel recording needs 50 samples): interrupt it
        assert len(steps) >= 150, output(process)
        os.killpg(process.pid, signal.SIGINT)
        process.wait(timeout=30)
    finally:
        stop([process])
        probe.destroy_node()
        rclpy.shutdown()
    printed = output(process)
    assert process.returncode == 130, printed
    assert 'stopped at t = ' in printed and 'the robot was stopped by SIGINT' in printed, printed
    assert 'Traceback' not in printed
    assert len(read_wheel_recording(recording)[0].t) > 10


def test_the_efforts_topic_gets_the_torques_in_joint_order(simulator, tmp_path):
    """--efforts-topic: plain efforts for a ros2_control effort controller too."""
    from diffdrive_pid.ros import messages
    rclpy.init()
    probe = rclpy.create_node('efforts_probe')
    efforts, torques = [], []
    probe.create_subscription(messages.Float64MultiArray, '/effort_controller/commands',
                              lambda m: efforts.append(list(m.data)), 1000)
    probe.create_subscription(messages.Float64MultiArray, '/wheel_torques',
                              lambda m: torques.append(list(m.data)), 1000)
    process = start_node('excite', '--graph', '--duration', '1', '--wait', '20',
                         '--efforts-topic', '/effort_controller/commands', '-o',
                         str(tmp_path / 'run.mcap'))
    try:
        deadline = time.monotonic() + 60
        while process.poll() is None and time.monotonic() < deadline:
            rclpy.spin_once(probe, timeout_sec=0.05)
        for _ in range(20):
            rclpy.spin_once(probe, timeout_sec=0.05)
    finally:
        stop([process])
        probe.destroy_node()
        rclpy.shutdown()
    assert process.returncode == 0, output(process)
    assert len(efforts) >= 100 and len(efforts) == len(torques)
    assert all(effort == [right_left[1], right_left[0]]  # left_wheel_joint first
               for effort, right_left in zip(efforts, torques))
    assert any(effort != [0.0, 0.0] for effort in efforts)


def test_a_joint_order_of_other_joints_is_refused(tmp_path):
    result = excite('--graph', '--joint-order', 'left_wheel_joint,caster', '-o',
                    str(tmp_path / 'run.mcap'))
    assert result.returncode == 2 and '--joint-order must name' in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
