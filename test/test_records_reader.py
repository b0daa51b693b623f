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

"""The ROS-free reader: each file read once per replay, a cut file read lazily, one name table."""

import io

from diffdrive_pid.records import names
from diffdrive_pid.records.reader import RecordError, RecordReader
from diffdrive_pid.records.replay import replay_metrics
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.mcap_ros2 import McapReader
from diffdrive_pid.ros.recorder import RUN_TOPICS
from mcap.reader import make_reader
import pytest
from test_replay import OTHER, STABLE, write_core_episodes


class CountingFile(io.FileIO):
    """A file that adds up the bytes read from it."""

    total = 0

    def readinto(self, buffer):
        count = super().readinto(buffer)
        CountingFile.total += count or 0
        return count


@pytest.fixture
def counted(monkeypatch):
    def open_counted(reader):
        return io.BufferedReader(CountingFile(reader.path, 'r'))
    monkeypatch.setattr(RecordReader, '_open', open_counted)
    CountingFile.total = 0
    return CountingFile


@pytest.fixture(scope='module')
def two_episodes(tmp_path_factory):
    path = tmp_path_factory.mktemp('records') / 'two.mcap'
    return write_core_episodes(path, [OTHER, STABLE], chunk_size=32 * 1024)


def test_a_replay_reads_a_whole_file_once(two_episodes, counted):
    expected = replay_metrics(McapReader(two_episodes).path)
    counted.total = 0
    assert replay_metrics(two_episodes) == expected
    size = two_episodes.stat().st_size
    # the chunks once, the summary and the header (and the buffers' read-ahead); not twice
    assert size < counted.total < 1.5 * size


def test_a_replay_reads_a_cut_file_once(two_episodes, tmp_path, counted):
    with open(two_episodes, 'rb') as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(two_episodes.read_bytes()[:chunks[-1].chunk_start_offset + 100])
    record = replay_metrics(cut)
    assert (record['episode'], record['episodes']) == (1, 2)  # the second one is cut short
    assert cut.stat().st_size < counted.total < 1.5 * cut.stat().st_size


def test_a_cut_file_is_known_after_the_first_pass(two_episodes, tmp_path):
    content = two_episodes.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(content[:len(content) // 2])
    lazy = RecordReader(cut)
    assert lazy.truncated and not lazy.known and lazy.warning is None
    ours = [(m.topic, m.log_time, m.data) for m in lazy.messages()]
    whole = McapReader(cut)  # scans at once
    assert lazy.known and lazy.warning == whole.warning and 'recovered' in lazy.warning
    assert lazy.message_counts == whole.message_counts
    assert ours == [(m.topic, m.log_time, m.data) for m in whole.messages()]
    odom = [m.message for m in lazy.messages(['/odom'])]
    assert [messages.read_pose(m) for m in odom] == [
        messages.read_pose(m.message) for m in whole.messages(['/odom'])]


def test_a_whole_file_opens_from_its_summary(two_episodes, counted):
    reader = RecordReader(two_episodes)
    assert reader.complete and reader.known and reader.warning is None
    assert counted.total < 0.25 * two_episodes.stat().st_size  # no chunk read yet
    assert reader.message_counts == McapReader(two_episodes).message_counts


def test_the_names_are_one_table():
    assert messages.ODOM_TOPIC == names.TOPICS['odom'] == 'odom'
    assert messages.SIMULATOR_RESET == names.SERVICES['simulator_reset']
    assert RUN_TOPICS == names.RUN_TOPICS
    assert all(topic == names.recorded_name(names.TOPICS[key])
               for key, topic in names.RECORDED.items())
    assert {names.recorded_name(getattr(messages, f'{kind}_TOPIC')) for kind in (
        'CLOCK', 'ODOM', 'REFERENCE', 'PATH', 'TORQUE', 'ERROR', 'GROUND_TRUTH',
        'JOINT_STATES', 'PID_VELOCITY', 'PID_AZIMUTH', 'EPISODE_END', 'OUTCOME')} == \
        set(RUN_TOPICS)
    from diffdrive_pid.core.control import LOOP_STATE_LABELS
    assert all(names.PID_STATE_NAMES[key][:len(LOOP_STATE_LABELS)] == LOOP_STATE_LABELS
               for key in ('pid_velocity', 'pid_azimuth'))


def test_a_corrupt_chunk_of_a_whole_file_is_one_line_when_read(two_episodes, tmp_path):
    content = bytearray(two_episodes.read_bytes())
    with open(two_episodes, 'rb') as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[3]
    position = chunk.chunk_start_offset + chunk.chunk_length - 100
    content[position:position + 8] = bytes(8)
    corrupt = tmp_path / 'corrupt.mcap'
    corrupt.write_bytes(bytes(content))
    reader = RecordReader(corrupt)  # opens from the summary
    with pytest.raises(RecordError) as error:
        for _ in reader.messages():
            pass
    assert 'corrupt chunk' in str(error.value) and str(corrupt) in str(error.value)
    assert '\n' not in str(error.value)
