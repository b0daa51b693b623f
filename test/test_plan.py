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

"""A nav_msgs/Path as a path (core.plan): from a recording, live on the trajectory node."""

import os
import time

from diffdrive_pid.core import paths
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.plan import Plan, plan_of, plan_points, read_plan
from diffdrive_pid.core.references import reference
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.mcap_ros2 import McapWriter
from diffdrive_pid.ros.node_support import make_executor
from diffdrive_pid.ros.trajectory import TrajectoryNode
from geometry_msgs.msg import PoseStamped
import numpy as np
import pytest
import rclpy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

CIRCLE = load_scenario('default')  # 1 m/s round a circle of radius 1 / (2 pi / 5 s)


def circle_path(frame='odom', every=1, stamped=True):
    """Return the default circle's reference as a nav_msgs/Path (its /reference_path)."""
    times = CIRCLE.control_times()[::every]
    table = reference(CIRCLE.trajectory, times)
    stamps = [round(t * 1e9) if stamped else 7 for t in times]
    return messages.path_message(stamps, table.x, table.y, table.theta, frame)


def with_trajectory(**trajectory):
    return scenario_from_dict(merge(load_scenario().to_dict(), {'trajectory': trajectory}))


def record(file, *items):
    with McapWriter(file) as writer:
        for index, (topic, message) in enumerate(items):
            writer.write(topic, message, log_time_ns=index + 1)
    return str(file)


def test_a_recorded_path_with_its_stamps_is_the_reference_it_was(tmp_path):
    first = circle_path(every=5)
    file = record(tmp_path / 'run.mcap', ('/plan', circle_path(every=25)), ('/plan', first))
    found = with_trajectory(shape='path', file=file, profile='stamps', t_end=0)
    assert found.trajectory.t_end == pytest.approx(5.0)  # the poses' own timing
    times = found.control_times()
    got, expected = reference(found.trajectory, times), reference(CIRCLE.trajectory, times)
    # the last message of the topic, a spline through its 101 poses (5 cm apart)
    assert np.hypot(got.x - expected.x, got.y - expected.y).max() < 1e-4
    assert np.abs(np.angle(np.exp(1j * (got.theta - expected.theta)))).max() < 1e-3
    assert np.abs(got.v[10:-10] - 1.0).max() < 1e-2
    assert paths.path_name(found.trajectory) == 'run'


def test_a_plan_without_timing_takes_the_profile(tmp_path):
    file = record(tmp_path / 'nav2.mcap', ('/plan', circle_path(every=10, stamped=False)))
    points, times = plan_points(read_plan(file, '/plan'))
    assert times is None and len(points) == 51
    found = with_trajectory(shape='path', file=file, profile='trapezoidal', t_end=0, v=0.5)
    assert found.trajectory.t_end > 2 * np.pi * 5 / (2 * np.pi) / 0.5  # 2.5 m from rest to rest
    with pytest.raises(UsageError, match='profile stamps needs waypoint times'):
        with_trajectory(shape='path', file=file, profile='stamps', t_end=0)


def pose_path(xy, frame='odom', stamps=None, pose_frame=None):
    message = messages.path_message(stamps or [0] * len(xy), [p[0] for p in xy],
                                    [p[1] for p in xy], [0.0] * len(xy), frame)
    if pose_frame is not None:
        message.poses[-1].header.frame_id = pose_frame
    return message


@pytest.mark.parametrize('message, reason', [
    (pose_path([[0, 0], [1, 0]], frame='map'), "the path is in frame 'map', not 'odom'"),
    (pose_path([[0, 0], [1, 0]], pose_frame='base_link'), "frame 'base_link', not 'odom'"),
    (pose_path([[0, 0]]), 'a path needs at least 2 poses, got 1'),
    (pose_path([[0, 0], [1, 0], [2, 0]], stamps=[0, 2, 1]),
     "the path's pose stamps do not increase: pose 2"),
    (pose_path([[0, 0], [1, 0], [2, 0]], stamps=[0, 1, 1]), 'do not increase'),
])
def test_a_plan_the_robot_cannot_take_is_refused_with_the_reason(message, reason):
    with pytest.raises(UsageError) as raised:
        plan_points(plan_of(message))
    assert reason in str(raised.value) and '\n' not in str(raised.value)


def test_too_many_poses_are_refused_before_they_are_read():
    class Poses(list):
        def __iter__(self):
            raise AssertionError('read')
    message = pose_path([[0, 0], [1, 0]])
    message.poses = Poses(message.poses * (paths.MAX_POINTS // 2 + 1))
    with pytest.raises(UsageError, match='10,002 poses is more than 10,000'):
        plan_of(message)
    big = Plan('odom', np.zeros((paths.MAX_POINTS + 1, 2)), np.zeros(paths.MAX_POINTS + 1))
    with pytest.raises(UsageError, match='more than 10,000'):
        plan_points(big)


def test_ten_million_poses_in_a_recording_are_refused_before_they_are_decoded(tmp_path):
    message = pose_path([[0, 0], [1, 0]])
    message.poses = [message.poses[0]] * 60_000  # 5 MB of CDR: 10^7 would be 900 MB
    file = record(tmp_path / 'huge.mcap', ('/plan', message))
    with pytest.raises(UsageError, match='message is larger than 4 MB'):
        read_plan(file, '/plan')


def test_the_geometry_checks_apply_to_a_plan(tmp_path):
    file = record(tmp_path / 'bad.mcap', ('/plan', pose_path([[0, 0], [1, 0], [1, 0], [2, 0]])))
    with pytest.raises(UsageError, match='waypoints 1 and 2 are the same point'):
        with_trajectory(shape='path', file=file, t_end=0)
    file = record(tmp_path / 'nan.mcap', ('/plan', pose_path([[0, 0], [float('nan'), 0]])))
    with pytest.raises(UsageError, match='waypoint 1 is not finite'):
        with_trajectory(shape='path', file=file, t_end=0)


@pytest.mark.parametrize('kind, reason', [
    ('missing', 'not a file'), ('directory', 'not a file'), ('fifo', 'not a file'),
    ('yaml', 'is not an MCAP recording'), ('truncated', 'is not a readable MCAP recording'),
    ('other_topic', "has no messages on trajectory.topic '/plan'"),
    ('other_type', '/plan holds std_msgs/msg/String, not nav_msgs/msg/Path'),
    ('no_file', 'trajectory.shape path needs trajectory.file'),
])
def test_a_bad_recording_is_one_line(tmp_path, kind, reason):
    file = tmp_path / 'run.mcap'
    if kind == 'directory':
        file.mkdir()
    elif kind == 'fifo':
        os.mkfifo(file)
    elif kind == 'yaml':
        file.write_text('- [0, 0]\n- [1, 0]\n')
    elif kind in ('truncated', 'other_topic'):
        record(file, ('/reference_path' if kind == 'other_topic' else '/plan',
                      circle_path(every=50)))
        if kind == 'truncated':
            data = file.read_bytes()
            file.write_bytes(data[:len(data) // 2])
    elif kind == 'other_type':
        record(file, ('/plan', String(data='go')))
    with pytest.raises(UsageError) as raised:
        with_trajectory(shape='path', file='' if kind == 'no_file' else str(file), t_end=0)
    assert reason in str(raised.value) and '\n' not in str(raised.value)


# --- live on the trajectory node ----------------------------------------------------------

@pytest.fixture
def trajectory_node():
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = make_executor(context)
    node = TrajectoryNode(load_scenario('default'), context=context)
    probe = rclpy.create_node('plan_probe', context=context)
    for each in (node, probe):
        executor.add_node(each)
    seen = []
    probe.create_subscription(PoseStamped, messages.REFERENCE_TOPIC, seen.append,
                              messages.STREAM_QOS)
    publishers = {'plan': probe.create_publisher(messages.Path, messages.PLAN_TOPIC,
                                                 messages.PLAN_QOS),
                  'clock': probe.create_publisher(Clock, messages.CLOCK_TOPIC,
                                                  messages.CONTROL_QOS)}

    def spin_until(condition, timeout=10.0):
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        return condition()

    def tick(stamp):
        count = len(seen)
        publishers['clock'].publish(messages.clock_message(stamp))
        assert spin_until(lambda: len(seen) > count)
        pose = seen[-1].pose
        return pose.position.x, pose.position.y

    def send(message):
        count = node.plans
        publishers['plan'].publish(message)
        spin_until(lambda: node.plans > count, timeout=2.0)

    assert spin_until(lambda: publishers['plan'].get_subscription_count() > 0
                      and publishers['clock'].get_subscription_count() > 0
                      and probe.count_publishers(messages.REFERENCE_TOPIC) > 0)
    yield node, tick, send
    folder = node.plan_folder
    for each in (node, probe):
        executor.remove_node(each)
        each.destroy_node()
    executor.shutdown()
    rclpy.shutdown(context=context)
    assert folder is None or not os.path.exists(folder)


def test_a_path_on_plan_is_tracked_from_the_next_reset(trajectory_node):
    node, tick, send = trajectory_node
    tick(0)
    before = tick(1_000_000_000)
    send(pose_path([[0, 0], [1, 0], [2, 0.5], [3, 0.5]]))
    assert node.plans == 1 and node.pending_plan is not None
    assert tick(1_000_000_000) == before  # the same episode goes on as it was
    assert tick(0) == pytest.approx((0.0, 0.0))  # the reset: the plan from its start
    x, y = tick(1_000_000_000)
    assert x == pytest.approx(1.0, abs=0.05) and abs(y) < 0.05  # 1 m/s along the plan
    shape, file, t_end = (node.get_parameter(name).value for name in (
        'trajectory.shape', 'trajectory.file', 'trajectory.t_end'))
    assert (shape, t_end) == ('waypoints', 0.0) and file.startswith(node.plan_folder)
    assert node.scenario.trajectory.t_end == pytest.approx(paths.duration(
        node.scenario.trajectory), abs=0.01)
    np.testing.assert_array_equal(paths.read_waypoints(file)[0],
                                  [[0, 0], [1, 0], [2, 0.5], [3, 0.5]])


def test_a_refused_plan_leaves_the_reference_alone(trajectory_node, caplog):
    node, tick, send = trajectory_node
    first = tick(0), tick(500_000_000)
    send(pose_path([[0, 0], [1, 0]], frame='map'))
    send(pose_path([[0, 0], [1, 0], [0, 0.01]]))  # doubles back in place
    assert node.plans == 0 and node.pending_plan is None
    assert (tick(0), tick(500_000_000)) == first
    assert node.get_parameter('trajectory.shape').value == 'circle'
