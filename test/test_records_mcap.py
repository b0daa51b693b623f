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

"""The ROS 2 MCAP writer and reader: format, independent readers, truncation, bad files."""

import json
from pathlib import Path

from builtin_interfaces.msg import Time
from diffdrive_pid.ros.mcap_ros2 import (McapReader, McapWriter, message_definition, RecordError,
                                         share_directory, type_hash)
from geometry_msgs.msg import PoseStamped
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap.writer import Writer
from message_compare import assert_same
from nav_msgs.msg import Odometry, Path as PathMsg
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

TYPES = {'/odom': 'nav_msgs/msg/Odometry', '/reference': 'geometry_msgs/msg/PoseStamped',
         '/wheel_torques': 'std_msgs/msg/Float64MultiArray', '/clock': 'rosgraph_msgs/msg/Clock',
         '/reference_path': 'nav_msgs/msg/Path'}


def stamp(ns):
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def sample_messages(rng, k):
    """One message of each recorded type at sample ``k`` (random contents)."""
    t = k * 10_000_000
    odom = Odometry()
    odom.header.stamp, odom.header.frame_id, odom.child_frame_id = stamp(t), 'odom', 'base_link'
    odom.pose.pose.position.x, odom.pose.pose.position.y = rng.normal(size=2)
    odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = rng.normal(size=2)
    odom.pose.covariance = rng.normal(size=36)
    odom.twist.twist.linear.x, odom.twist.twist.angular.z = rng.normal(size=2)
    reference = PoseStamped()
    reference.header.stamp, reference.header.frame_id = stamp(t), 'odom'
    reference.pose.position.x, reference.pose.position.y = rng.normal(size=2)
    torques = Float64MultiArray(data=list(rng.normal(size=2)))
    torques.layout.dim = [MultiArrayDimension(label='tau_right,tau_left', size=2, stride=2),
                          MultiArrayDimension(label=f't_ns:{t}', size=1, stride=1)]
    clock = Clock(clock=stamp(t))
    return {'/clock': clock, '/odom': odom, '/reference': reference, '/wheel_torques': torques}


def path_message(rng, n=4):
    path = PathMsg()
    path.header.frame_id = 'odom'
    for k in range(n):
        pose = PoseStamped()
        pose.header.stamp = stamp(k * 10_000_000)
        pose.pose.position.x, pose.pose.position.y = rng.normal(size=2)
        path.poses.append(pose)
    return path


def write_sample_file(path, n=200, chunk_size=256 * 1024):
    """Write ``n`` samples of every type; returns [(topic, message, log_time), ...]."""
    rng = np.random.default_rng(7)
    written = []
    log_time = 1_700_000_000_000_000_000
    latched = [QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)]
    with McapWriter(path, chunk_size=chunk_size) as writer:
        writer.add_channel('/reference_path', TYPES['/reference_path'], latched)
        writer.add_metadata('diffdrive_pid.run', {'seed': 3, 'algorithm': 'abc'})
        written.append(('/reference_path', path_message(rng), log_time))
        writer.write('/reference_path', written[-1][1], log_time)
        for k in range(n):
            for topic, message in sample_messages(rng, k).items():
                log_time += 1000
                writer.write(topic, message, log_time)
                written.append((topic, message, log_time))
    return written


@pytest.fixture(scope='module')
def sample_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('mcap') / 'sample.mcap'
    return path, write_sample_file(path)


def test_file_layout_is_what_rosbag2_writes(sample_file):
    path, written = sample_file
    with open(path, 'rb') as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == 'ros2' and header.library.startswith('diffdrive_pid/')
    assert summary.statistics.message_count == len(written)
    assert summary.chunk_indexes and all(c.compression == 'zstd' for c in summary.chunk_indexes)
    schemas = {s.name: s for s in summary.schemas.values()}
    assert sorted(schemas) == sorted(TYPES.values())
    for name, schema in schemas.items():
        assert schema.encoding == 'ros2msg'
        package, _, type_name = name.split('/')
        main_text = (share_directory(package) / 'msg' / f'{type_name}.msg').read_text()
        assert schema.data.decode().startswith(main_text)
    odometry = schemas['nav_msgs/msg/Odometry'].data.decode()
    delimiter = '\n' + '=' * 80 + '\nMSG: '
    dependencies = [part.split('\n', 1)[0] for part in odometry.split(delimiter)[1:]]
    assert dependencies == ['geometry_msgs/PoseWithCovariance', 'geometry_msgs/Pose',
                            'geometry_msgs/Point', 'geometry_msgs/Quaternion',
                            'geometry_msgs/TwistWithCovariance', 'geometry_msgs/Twist',
                            'geometry_msgs/Vector3', 'std_msgs/Header',
                            'builtin_interfaces/Time']
    assert odometry == message_definition('nav_msgs/msg/Odometry')
    hash_file = share_directory('nav_msgs') / 'msg' / 'Odometry.json'
    expected_hash = json.loads(hash_file.read_text())['type_hashes'][0]['hash_string']
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        schema_name = summary.schemas[channel.schema_id].name
        assert channel.metadata['topic_type_hash'] == type_hash(schema_name)
        assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
        if channel.topic == '/odom':
            assert channel.metadata['topic_type_hash'] == expected_hash
        if channel.topic == '/reference_path':
            assert 'durability: transient_local' in channel.metadata['offered_qos_profiles']
    assert metadata == {'diffdrive_pid.run': {'seed': '3', 'algorithm': 'abc'}}


def test_rosbags_and_rclpy_read_back_every_message(sample_file):
    path, written = sample_file
    with AnyReader([Path(path)]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TYPES
        latched = [c for c in reader.connections if c.topic == '/reference_path'][0]
        assert latched.ext.offered_qos_profiles[0].durability.name == 'TRANSIENT_LOCAL'
        theirs = [(c.topic, t, reader.deserialize(raw, c.msgtype))
                  for c, t, raw in reader.messages()]
    ours = list(McapReader(path).messages())
    assert len(theirs) == len(ours) == len(written)
    by_time = sorted(written, key=lambda item: item[2])
    for (topic, message, log_time), (their_topic, their_time, theirs_msg), mine in zip(
            by_time, theirs, ours):
        assert (their_topic, their_time) == (topic, log_time)
        assert (mine.topic, mine.log_time, mine.type_name) == (topic, log_time, TYPES[topic])
        assert_same(message, theirs_msg, topic)
        assert_same(message, mine.message, topic)
        assert mine.message == message
        # written by the program: published when logged (rosbag2's fallback), not its stamp
        assert mine.publish_time == log_time, topic


def test_unstamped_messages_and_attachments(tmp_path):
    path = tmp_path / 'plain.mcap'
    with McapWriter(path) as writer:
        writer.write('/tuner/progress', Float64MultiArray(data=[1.0, 2.0, 3.0]), 12345)
        writer.add_attachment('gains.yaml', b'controller: {}\n', 'application/yaml', 5, 4)
    reader = McapReader(path)
    (item,) = reader.messages()
    assert (item.log_time, item.publish_time) == (12345, 12345)
    assert list(item.message.data) == [1.0, 2.0, 3.0]
    (attachment,) = reader.attachments
    assert (attachment.name, attachment.media_type, attachment.data) == (
        'gains.yaml', 'application/yaml', b'controller: {}\n')
    with open(path, 'rb') as stream:
        (theirs,) = make_reader(stream).iter_attachments()
    assert (theirs.name, theirs.log_time, theirs.create_time) == ('gains.yaml', 5, 4)


def count_with_mcap_stream_reader(path):
    """Count messages with mcap's own non-indexed reader, stopping where it fails."""
    count = 0
    with open(path, 'rb') as stream:
        try:
            for record in StreamReader(stream, validate_crcs=True).records:
                count += isinstance(record, Message)
        except (McapError, ValueError, EOFError, Exception):  # noqa: B902
            pass
    return count


def test_truncated_file_is_read_up_to_its_last_complete_chunk(tmp_path):
    full = tmp_path / 'full.mcap'
    written = write_sample_file(full, n=300, chunk_size=8 * 1024)
    content = full.read_bytes()
    with open(full, 'rb') as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    assert len(chunks) > 10
    middle = chunks[len(chunks) // 2]
    cuts = {'inside a chunk': middle.chunk_start_offset + middle.chunk_length // 2,
            'after a chunk': middle.chunk_start_offset + middle.chunk_length,
            'before the footer': len(content) - 40}
    previous = 0
    for name, cut in sorted(cuts.items(), key=lambda item: item[1]):
        truncated = tmp_path / f'cut_{cut}.mcap'
        truncated.write_bytes(content[:cut])
        reader = McapReader(truncated)
        assert reader.truncated and not reader.complete, name
        recovered = list(reader.messages())
        assert 0 < len(recovered) < len(written) or name == 'before the footer'
        assert len(recovered) == reader.message_count == count_with_mcap_stream_reader(
            truncated), name
        assert len(recovered) >= previous
        previous = len(recovered)
        assert f'recovered {len(recovered)} messages' in reader.warning
        assert '\n' not in reader.warning
        for item, (topic, message, log_time) in zip(recovered, written):
            assert (item.topic, item.log_time) == (topic, log_time)
            assert item.message == message
    assert previous == len(written)  # cut before the footer: every chunk is complete


def test_complete_file_has_no_warning(sample_file):
    reader = McapReader(sample_file[0])
    assert reader.complete and reader.warning is None
    assert reader.metadata['diffdrive_pid.run']['algorithm'] == 'abc'


def test_bad_files_raise_one_line_errors(tmp_path, sample_file):
    cases = {}
    cases['empty'] = (tmp_path / 'empty.mcap', b'', 'empty file')
    cases['text'] = (tmp_path / 'notes.mcap', b'hello, not a bag\n' * 10, 'not an MCAP file')
    foreign = tmp_path / 'foreign.mcap'
    with open(foreign, 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile='', library='other')
        schema = writer.register_schema('x', 'jsonschema', b'{}')
        channel = writer.register_channel('/x', 'json', schema)
        writer.add_message(channel, 1, b'{}', 1)
        writer.finish()
    cases['foreign'] = (foreign, None, "profile is '', not 'ros2'")
    content = bytearray(Path(sample_file[0]).read_bytes())
    with open(sample_file[0], 'rb') as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[0]
    position = chunk.chunk_start_offset + chunk.chunk_length - 100
    content[position:position + 8] = bytes(8)
    cases['corrupt'] = (tmp_path / 'corrupt.mcap', bytes(content), 'corrupt chunk')
    for name, (path, data, expected) in cases.items():
        if data is not None:
            path.write_bytes(data)
        with pytest.raises(RecordError) as error:
            McapReader(path)
        message = str(error.value)
        assert expected in message and str(path) in message and '\n' not in message, name
    with pytest.raises(RecordError, match='no such file'):
        McapReader(tmp_path / 'missing.mcap')
    reader = McapReader(sample_file[0])
    with pytest.raises(RecordError, match='no messages on /nothing'):
        reader.require_topics(['/odom', '/nothing'])
