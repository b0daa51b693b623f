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

"""The recorder: library API in one process, the executable under its stop signals, SIGKILL."""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from diffdrive_pid.core.errors import RunFailure
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.ros.mcap_ros2 import McapReader
from diffdrive_pid.ros.recorder import Recorder, RUN_METADATA, wait_for_topics
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from message_compare import assert_same
from nav_msgs.msg import Odometry, Path as PathMsg
import numpy as np
import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from signal_helpers import stop_signals_at_default
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

TIMEOUT = 20.0
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture
def ros_context():
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)


def odometry(k, rng):
    message = Odometry()
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(k * 10_000_000, 10**9)
    message.header.frame_id, message.child_frame_id = 'odom', 'base_link'
    message.pose.pose.position.x, message.pose.pose.position.y = rng.normal(size=2)
    message.pose.covariance = rng.normal(size=36)
    message.twist.twist.angular.z = float(k)
    return message


def spin_until(executor, condition, timeout=TIMEOUT):
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, 'timed out'
        executor.spin_once(timeout_sec=0.01)


def test_recorder_library_records_what_was_published(tmp_path, ros_context):
    rng = np.random.default_rng(3)
    source = Node('source', context=ros_context)
    sink = Node('sink', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(source)
    executor.add_node(sink)
    publishers = {'/odom': source.create_publisher(Odometry, '/odom', 100),
                  '/reference': source.create_publisher(PoseStamped, '/reference', 100),
                  '/clock': source.create_publisher(Clock, '/clock', 100),
                  '/wheel_torques': source.create_publisher(Float64MultiArray,
                                                            '/wheel_torques', 100),
                  '/reference_path': source.create_publisher(PathMsg, '/reference_path',
                                                             LATCHED)}
    path_message = PathMsg()
    path_message.header.frame_id = 'odom'
    path_message.poses = [PoseStamped() for _ in range(5)]
    for index, pose in enumerate(path_message.poses):
        pose.pose.position.x = float(index)
    publishers['/reference_path'].publish(path_message)  # before the recorder exists: latched
    out = tmp_path / 'library.mcap'
    recorder = Recorder(sink, out, list(publishers))
    published = [('/reference_path', path_message)]
    try:
        spin_until(executor, lambda: recorder.ready and all(
            p.get_subscription_count() for p in publishers.values()))
        spin_until(executor, lambda: recorder.message_count == 1)  # the latched path
        for k in range(50):
            reference = PoseStamped()
            reference.header.stamp.sec, reference.header.stamp.nanosec = divmod(
                k * 10_000_000, 10**9)
            reference.pose.position.x = float(rng.normal())
            torques = Float64MultiArray(data=list(rng.normal(size=2)))
            torques.layout.dim = [MultiArrayDimension(label='tau_right,tau_left', size=2,
                                                      stride=2)]
            clock = Clock()
            clock.clock = reference.header.stamp
            for topic, message in (('/clock', clock), ('/odom', odometry(k, rng)),
                                   ('/reference', reference), ('/wheel_torques', torques)):
                publishers[topic].publish(message)
                published.append((topic, message))
            executor.spin_once(timeout_sec=0)
        progress = Float64MultiArray(data=[1.0, 40.0, 0.5])
        recorder.write('/tuner/progress', progress)
        published.append(('/tuner/progress', progress))
        recorder.add_run_metadata(load_scenario(), seed=7, algorithm='ga')
        spin_until(executor, lambda: recorder.message_count == len(published))
    finally:
        recorder.close()
        executor.shutdown()
        source.destroy_node()
        sink.destroy_node()
    reader = McapReader(out)
    assert reader.complete and reader.message_count == len(published)
    metadata = reader.metadata[RUN_METADATA]
    assert json.loads(metadata['scenario']) == load_scenario().to_dict()
    assert metadata['seed'] == '7' and metadata['algorithm'] == 'ga'
    qos = {c.topic: c.qos_profiles[0] for c in reader.channels.values()}
    assert qos['/reference_path'].durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos['/odom'].durability == DurabilityPolicy.VOLATILE
    ours = {}
    for item in reader.messages():
        ours.setdefault(item.topic, []).append(item.message)
    with AnyReader([Path(out)]) as bag:
        theirs = {}
        for connection, _, raw in bag.messages():
            theirs.setdefault(connection.topic, []).append(
                bag.deserialize(raw, connection.msgtype))
    expected = {}
    for topic, message in published:
        expected.setdefault(topic, []).append(message)
    assert sorted(ours) == sorted(theirs) == sorted(expected)
    for topic, messages in expected.items():
        assert ours[topic] == messages, topic  # per topic, in publication order
        for index, (mine, their) in enumerate(zip(messages, theirs[topic])):
            assert_same(mine, their, f'{topic}[{index}]')


@pytest.mark.parametrize('executor_kind', ['single', 'events'])
def test_log_time_is_the_receipt_in_the_recorders_clock_publish_time_the_publishers(
        tmp_path, ros_context, executor_kind):
    """
    rosbag2's meaning: log time = received (recorder's clock), publish time = published.

    On the single-threaded executor both come from the message info (the publisher's source
    timestamp, before the receipt); the events executor gives none: the publish time is the
    log time. Neither is the message's sim time (its header stamp), and a recorder with
    ``use_sim_time`` logs at its ``/clock``.
    """
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter
    source = Node('time_source', context=ros_context)
    sink = Node('time_sink', context=ros_context)
    simulated = Node('sim_time_sink', context=ros_context,
                     parameter_overrides=[Parameter('use_sim_time', value=True)])
    executor = (SingleThreadedExecutor if executor_kind == 'single' else EventsExecutor)(
        context=ros_context)
    for node in (source, sink, simulated):
        executor.add_node(node)
    odom = source.create_publisher(Odometry, '/timed_odom', 100)
    clock = source.create_publisher(Clock, '/clock', 10)
    recorders = [Recorder(node, tmp_path / f'{node.get_name()}.mcap', ['/timed_odom'])
                 for node in (sink, simulated)]
    sim_now = Clock()
    sim_now.clock.sec = 4242
    rng = np.random.default_rng(5)
    try:
        spin_until(executor, lambda: all(r.ready for r in recorders)
                   and odom.get_subscription_count() == 2 and clock.get_subscription_count())
        deadline = time.monotonic() + TIMEOUT
        while simulated.get_clock().now().nanoseconds != 4242 * 10**9:
            assert time.monotonic() < deadline, 'the sim-time recorder never saw /clock'
            clock.publish(sim_now)
            executor.spin_once(timeout_sec=0.05)
        before = time.time_ns()
        for k in range(20):
            odom.publish(odometry(k, rng))  # header stamps k * 10 ms: sim time
        spin_until(executor, lambda: all(r.message_count == 20 for r in recorders))
        after = time.time_ns()
        recorders[0].write('/tuner/progress', Float64MultiArray(data=[1.0]))
    finally:
        for recorder in recorders:
            recorder.close()
        executor.shutdown()
        for node in (source, sink, simulated):
            node.destroy_node()
    items = list(McapReader(tmp_path / 'time_sink.mcap').messages())
    received = [item for item in items if item.topic == '/timed_odom']
    assert len(received) == 20
    for item in received:
        assert before <= item.log_time <= after  # the system clock at receipt, not the stamp
        if executor_kind == 'single':
            assert before <= item.publish_time <= item.log_time  # the publisher's clock
        else:
            assert item.publish_time == item.log_time
    if executor_kind == 'single':
        assert len({item.publish_time for item in received}) == 20
    (own,) = [item for item in items if item.topic == '/tuner/progress']
    assert after <= own.log_time == own.publish_time <= time.time_ns()
    for item in McapReader(tmp_path / 'sim_time_sink.mcap').messages():
        assert item.log_time == 4242 * 10**9  # the recorder's clock: /clock
        assert before <= item.publish_time <= after or (
            executor_kind == 'events' and item.publish_time == item.log_time)


def start_recorder(out, *extra):
    with stop_signals_at_default():
        return subprocess.Popen(
            [sys.executable, '-m', 'diffdrive_pid', 'recorder', '-o', str(out),
             '--topics', '/odom', '/reference_path', *extra],
            env=os.environ.copy(), start_new_session=True, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)


class Source:
    """A node publishing /odom and a latched /reference_path, for a recorder process."""

    def __init__(self, context):
        self.node = Node('odom_source', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.odom = self.node.create_publisher(Odometry, '/odom', 1000)
        self.path = self.node.create_publisher(PathMsg, '/reference_path', LATCHED)
        self.path.publish(PathMsg(poses=[PoseStamped() for _ in range(3)]))
        self.rng = np.random.default_rng(11)
        self.sent = []

    def wait_for_recorder(self):
        spin_until(self.executor, lambda: self.odom.get_subscription_count() > 0
                   and self.path.get_subscription_count() > 0)

    def publish(self, n):
        for _ in range(n):
            message = odometry(len(self.sent), self.rng)
            self.odom.publish(message)
            self.sent.append(message)
            if len(self.sent) % 50 == 0:
                self.executor.spin_once(timeout_sec=0.001)
        assert self.odom.wait_for_all_acked(Duration(seconds=TIMEOUT))

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def stop(process, number):
    os.killpg(process.pid, number)
    try:
        process.wait(timeout=TIMEOUT)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


@pytest.mark.parametrize('number', [signal.SIGINT, signal.SIGTERM, signal.SIGHUP,
                                    signal.SIGQUIT, signal.SIGUSR1])
def test_recorder_finalises_the_file_on_every_stop_signal(tmp_path, ros_context, number):
    out = tmp_path / 'recorded.mcap'
    process = start_recorder(out)
    source = Source(ros_context)
    try:
        source.wait_for_recorder()
        source.publish(400)
    finally:
        stop(process, number)
        source.close()
    stderr = process.stderr.read()
    assert process.returncode == 0, stderr
    assert 'wrote 401 messages on 2 topics' in stderr
    with open(out, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics.message_count == 401
    reader = McapReader(out)
    assert reader.complete and reader.warning is None
    assert reader.message_counts == {'/odom': 400, '/reference_path': 1}
    assert [item.message for item in reader.messages(['/odom'])] == source.sent


def test_recorder_killed_leaves_its_finished_chunks_readable(tmp_path, ros_context):
    out = tmp_path / 'killed.mcap'
    chunk = 16 * 1024
    process = start_recorder(out, '--chunk-size', str(chunk), '--flush-period', '1000')
    source = Source(ros_context)
    try:
        source.wait_for_recorder()
        source.publish(600)
        end = time.monotonic() + TIMEOUT
        while out.stat().st_size < 8 * chunk:  # wait until enough data is on disk
            assert time.monotonic() < end and process.poll() is None
            source.executor.spin_once(timeout_sec=0.01)
    finally:
        stop(process, signal.SIGKILL)
        source.close()
    assert process.returncode == -signal.SIGKILL
    reader = McapReader(out)
    assert reader.truncated
    recovered = [item.message for item in reader.messages(['/odom'])]
    assert 100 < len(recovered) < len(source.sent)  # the last, unfinished chunk is lost
    assert recovered == source.sent[:len(recovered)]
    assert f'recovered {reader.message_count} messages in {reader.chunk_count}' in reader.warning
    count = 0
    with open(out, 'rb') as stream:  # mcap's own reader agrees until it hits the cut
        try:
            for record in StreamReader(stream).records:
                count += isinstance(record, Message)
        except Exception:  # noqa: B902
            pass
    assert count == reader.message_count


def test_waiting_for_a_topic_nobody_publishes_names_it(tmp_path, ros_context):
    node = rclpy.create_node('waiting', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    recorder = Recorder(node, tmp_path / 'nothing.mcap', ['/nobody_publishes_this'])
    try:
        with pytest.raises(RunFailure, match='cannot record /nobody_publishes_this'):
            wait_for_topics(executor, recorder, timeout=0.5)
    finally:
        recorder.close()
        executor.shutdown()
        node.destroy_node()


def test_two_recorders_on_one_graph_have_two_node_names(tmp_path, ros_context):
    """Each is ``recorder_<pid>``: ``ros2 node list`` tells them apart."""
    processes = [start_recorder(tmp_path / f'{index}.mcap') for index in range(2)]
    probe = Node('node_list_probe', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(probe)
    expected = {f'recorder_{process.pid}' for process in processes}
    try:
        spin_until(executor, lambda: expected <= {
            name for name, _ in probe.get_node_names_and_namespaces()})
        names = [name for name, namespace in probe.get_node_names_and_namespaces()
                 if name.startswith('recorder')]
        assert sorted(names) == sorted(expected)  # two names, no /recorder twice
    finally:
        for process in processes:
            stop(process, signal.SIGINT)
        executor.shutdown()
        probe.destroy_node()
    for process in processes:
        assert process.returncode == 0, process.stderr.read()


def test_recorder_bad_arguments_exit_2(tmp_path):
    cases = [['--topics', '/odom'],
             ['-o', str(tmp_path), '--topics', '/odom'],
             ['-o', str(tmp_path / 'missing' / 'x.mcap'), '--topics', '/odom'],
             ['-o', str(tmp_path / 'x.mcap'), '--all', '--duration', '-1']]
    for args in cases:
        result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'recorder', *args],
                                capture_output=True, text=True, timeout=60,
                                env=os.environ.copy())
        assert result.returncode == 2, (args, result.stderr)
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
