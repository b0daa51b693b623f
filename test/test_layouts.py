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
The shipped Foxglove and PlotJuggler layouts against a run the project recorded itself.

Every topic and message field a layout names must resolve in the recording's ``ros2msg``
schemas (and its arrays be indexed within the recorded lengths); the recorded
``/episode/outcome`` is the episode client's own record; ``replay FILE --layout`` prints where
a layout is and how to open the file with it; an unknown layout is one line, exit status 2.
"""

import json
import os
from pathlib import Path
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.records.layouts import (check_layout, layout_file, layout_paths, LayoutPath,
                                           LAYOUTS, plotjuggler_functions, RecordingFields)
from diffdrive_pid.records.reader import RecordReader
import pytest

GAINS = [10.0, 1.0, 0.5, 5.0, 0.2, 0.1]
SOURCE_LAYOUTS = Path(__file__).resolve().parents[1] / 'layouts'


def run_replay(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run ``python -m diffdrive_pid replay ARGS`` in its own process group, with a timeout."""
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'replay', *map(str, args)],
                          capture_output=True, text=True, timeout=timeout,
                          env=os.environ.copy(), start_new_session=True)


@pytest.fixture(scope='module')
def recorded_run(tmp_path_factory) -> tuple[Path, dict, int]:
    """
    One realistic episode (torque limit, noise, delay) through the node graph, recorded.

    Returns the file, the episode client's record and the episode's number.
    """
    import rclpy
    from diffdrive_pid.ros.graph import InProcessGraph
    from diffdrive_pid.ros.recorder import drain, Recorder, RUN_TOPICS, wait_for_topics
    path = tmp_path_factory.mktemp('layouts') / 'run.mcap'
    scenario = scenario_from_dict(merge(load_scenario(preset='realistic').to_dict(),
                                        {'trajectory': {'t_end': 2.0}}))
    rclpy.init()
    try:
        with InProcessGraph(scenario, quiet=True) as graph:
            node = rclpy.create_node('layout_recorder')
            graph.add_node(node)
            client = graph.client()  # its /episode/outcome publisher is one of RUN_TOPICS
            recorder = Recorder(node, path, RUN_TOPICS)
            recorder.add_run_metadata(scenario, gains=GAINS)
            wait_for_topics(graph.executor, recorder)
            record = client.run(GAINS)
            drain(graph.executor, recorder)
            recorder.close()
            number = client.last_episode['episode']
    finally:
        rclpy.shutdown()
    assert not record['diverged']
    return path, record, number


@pytest.fixture(scope='module')
def recording(recorded_run) -> Path:
    """Return the recorded file of ``recorded_run``."""
    return recorded_run[0]


@pytest.mark.parametrize('name', list(LAYOUTS))
def test_every_topic_and_field_of_the_layout_is_in_a_recorded_run(recording, name):
    reader = RecordReader(recording)
    paths = layout_paths(name, layout_file(name))
    assert len(paths) >= 20
    assert check_layout(name, layout_file(name), reader) == []


def test_the_recorded_pid_states_add_up(recording):
    reader = RecordReader(recording)
    counts = [reader.message_counts[f'/controller/pid/{loop}'] for loop in ('velocity', 'azimuth')]
    assert counts[0] == counts[1] == reader.message_counts['/tracking_error'] == 201
    saturated = 0
    for item in reader.messages(['/controller/pid/velocity', '/controller/pid/azimuth']):
        state = dict(zip(item.message.name, item.message.position))
        assert state['p'] + state['i'] + state['d'] == state['unclamped']
        assert state['limit'] == 0.25  # the realistic preset's torque limit
        saturated += state['saturated'] == 1.0
    assert saturated > 0


def test_the_recorded_outcome_is_the_clients_record_of_the_episode(recorded_run):
    """``/episode/outcome``: one message, stamped with the end, what ``episode --json`` says."""
    from diffdrive_pid.core.metrics import OUTCOMES
    from diffdrive_pid.records.decode import read_outcome
    path, record, number = recorded_run
    reader = RecordReader(path)
    assert reader.topics['/episode/outcome'] == 'diagnostic_msgs/msg/DiagnosticArray'
    messages = [item.message for item in reader.messages(['/episode/outcome'])]
    assert len(messages) == 1
    outcome = read_outcome(messages[0])
    assert outcome['outcome'] == record['outcome'] in OUTCOMES
    assert outcome['code'] == OUTCOMES.index(record['outcome'])
    assert outcome['level'] == {'tracked': 0, 'lost': 1, 'limit_cycle': 1}[record['outcome']]
    for key in ('mse', 'cross_track_rms', 'cross_track_max'):
        assert outcome[key] == record[key] and record[key] > 0  # exact: repr round-trips
    assert outcome['number'] == number
    end = [item.message for item in reader.messages(['/simulator/episode_end'])]
    assert json.loads(end[-1].data)['t_ns'] == outcome['stamp'] == 2_000_000_000  # t_end


@pytest.mark.parametrize('outcome, level', [('diverged', 2), ('lost', 1)])
def test_an_outcome_message_decodes_without_ros_to_what_was_sent(outcome, level):
    """Built by ``ros.messages``, CDR-serialised by rclpy, read back by rosbags' decoder."""
    from diffdrive_pid.core.cdr import decode_cdr
    from diffdrive_pid.records.decode import read_outcome
    from diffdrive_pid.ros.messages import outcome_message
    from rclpy.serialization import serialize_message
    record = {'outcome': outcome, 'mse': None if outcome == 'diverged' else 0.1 / 3,
              'cross_track_rms': None if outcome == 'diverged' else 1e-3,
              'cross_track_max': 0.25}
    message = outcome_message(record, 1_230_000_000, 7)
    decoded = read_outcome(decode_cdr(serialize_message(message),
                                      'diagnostic_msgs/msg/DiagnosticArray'))
    assert decoded == {'stamp': 1_230_000_000, 'level': level, 'outcome': outcome,
                       'code': ('tracked', 'lost', 'limit_cycle', 'diverged').index(outcome),
                       'number': 7, **{key: record[key] for key in (
                           'mse', 'cross_track_rms', 'cross_track_max')}}
    assert read_outcome(message) == decoded  # the rclpy message reads the same
    with pytest.raises(ValueError, match='aborted'):
        outcome_message({**record, 'outcome': 'aborted'}, 0, 1)  # not scored: not sent


def shown(name: str) -> set[str]:
    return {path.text for path in layout_paths(name, layout_file(name))}


def test_the_foxglove_layout_shows_what_a_run_is_judged_by():
    paths = shown('foxglove')
    assert {'/reference_path', '/reference', '/odom.pose.pose.position.x',
            '/odom.pose.pose.position.y'} <= paths  # XY: the 3D panel and an XY plot
    assert {f'/tracking_error.data[{i}]' for i in range(4)} <= paths
    assert '/controller/pid/azimuth.position[8]' in paths  # cross_track
    assert {'/wheel_torques.data[0]', '/wheel_torques.data[1]', '/joint_states.effort[0]',
            '/controller/pid/velocity.position[7]',
            '/controller/pid/velocity.position[7].@negative'} <= paths  # torques, limit
    for loop in ('velocity', 'azimuth'):
        assert {f'/controller/pid/{loop}.position[{i}]' for i in range(1, 7)} <= paths
    # the outcome: its text and metrics, and its code plotted, picked by the key's name
    assert {'/episode/outcome.status[0]', "/episode/outcome.status[0].values[:]{key=='code'}"
            '.value', '/episode/outcome.status[0].level'} <= paths


def test_the_plotjuggler_layout_shows_what_a_run_is_judged_by():
    paths = shown('plotjuggler')
    assert {'/odom/pose/pose/position/x', '/odom/pose/pose/position/y',
            '/reference/pose/position/x', '/reference/pose/position/y'} <= paths
    assert {f'/tracking_error/data[{i}]' for i in range(4)} <= paths
    assert '/controller/pid/azimuth/cross_track/position' in paths
    assert {'/wheel_torques/data[0]', '/joint_states/right_wheel_joint/effort',
            '/controller/pid/velocity/limit/position'} <= paths
    for loop in ('velocity', 'azimuth'):
        assert {f'/controller/pid/{loop}/{term}/position'
                for term in ('p', 'i', 'd', 'unclamped', 'applied', 'saturated')} <= paths
    assert '/episode/outcome/episode/code' in paths  # the outcome's code, by name


def test_the_plotjuggler_torque_plot_has_both_limits():
    """``-limit`` is a custom function: minus the limit series, drawn beside it."""
    root = ElementTree.parse(layout_file('plotjuggler')).getroot()
    functions = plotjuggler_functions(root)
    assert functions == {'-limit': ['/controller/pid/velocity/limit/position']}
    snippet = root.find('customMathEquations/snippet')
    assert snippet.findtext('function').strip() == 'return -value'  # Lua (and older JS)
    plots = [[curve.get('name') for curve in plot.iter('curve')] for plot in root.iter('plot')]
    torques = next(names for names in plots if '/wheel_torques/data[0]' in names)
    assert {'/controller/pid/velocity/limit/position', '-limit'} <= set(torques)
    assert '-limit' not in shown('plotjuggler')  # resolved to the series it is computed from


@pytest.mark.parametrize('syntax, text', [
    ('foxglove', '/odom.pose.pose.position.q'),
    ('foxglove', '/tracking_error.data[4]'),
    ('foxglove', '/controller/pid/velocity.position[8]'),
    ('foxglove', '/controller/pid/azimuth.position'),
    ('foxglove', '/odom.pose.covariance[36]'),
    ('foxglove', '/odom.pose.pose.orientation'),
    ('foxglove', '/odom.pose.pose.position.x.@cube'),
    ('foxglove', '/tracking_errors.data[0]'),
    ('plotjuggler', '/joint_states/middle_wheel_joint/effort'),
    ('plotjuggler', '/controller/pid/velocity/cross_track/position'),
    ('plotjuggler', '/tracking_error/data[7]'),
    ('plotjuggler', '/odom/child_frame_id'),
    ('plotjuggler', '/episode/outcome/episode/outcome'),  # the text: not a number to plot
    ('plotjuggler', '/episode/outcome/episode/speed'),
    ('plotjuggler', '/episode/outcome/run/code'),
    ('foxglove', '/episode/outcome.status[0].message'),
    ('foxglove', '/episode/outcome.status[0].values[:]{key=="speed"}.value'),
    ('foxglove', '/episode/outcome.status[0].values[:]{name=="code"}.value'),
    ('foxglove', '/episode/outcome.status[0].values[:]{key=="outcome"}.value'),
])
def test_a_field_the_recording_cannot_give_is_named(recording, syntax, text):
    problem = RecordingFields(RecordReader(recording)).problem(LayoutPath(text, 'number'), syntax)
    assert problem and problem.startswith(text)


def test_a_layout_naming_a_missing_field_is_reported(recording, tmp_path):
    layout = json.loads(layout_file('foxglove').read_text())
    layout['configById']['Plot!errors']['paths'][0]['value'] = '/tracking_error.data[5]'
    broken = tmp_path / 'foxglove.json'
    broken.write_text(json.dumps(layout))
    problems = check_layout('foxglove', broken, RecordReader(recording))
    assert len(problems) == 1 and problems[0].startswith('/tracking_error.data[5]: index 5')


def test_replay_prints_where_each_layout_is_and_how_to_open_it(recording):
    for name, hint in (('foxglove', 'Layouts > Import from file'), ('plotjuggler', '-l ')):
        result = run_replay(recording, '--layout', name)
        assert result.returncode == 0, result.stderr
        lines = result.stdout.splitlines()
        where = Path(lines[0].split(': ', 1)[1])
        assert lines[0].startswith(f'{name} layout: ') and where.is_file()
        assert where == layout_file(name) == SOURCE_LAYOUTS / LAYOUTS[name]  # the checkout's
        assert hint in result.stdout and str(recording) in result.stdout
        assert 'warning' not in result.stderr


def test_replay_names_what_an_older_recording_lacks(tmp_path, recording):
    """A recording without the PID state topics: the layout's panels on them are named."""
    from diffdrive_pid.ros.mcap_ros2 import McapWriter
    older = tmp_path / 'older.mcap'
    reader = RecordReader(recording)
    kept = [t for t in reader.topics if not t.startswith('/controller/pid/')]
    with McapWriter(older) as writer:
        for topic in kept:
            writer.add_channel(topic, reader.topics[topic])
        for item in reader.messages(kept, deserialize=False):
            writer.write_serialized(item.topic, item.data, item.log_time,
                                    type_name=item.type_name)
    result = run_replay(older, '--layout', 'plotjuggler')
    assert result.returncode == 0, result.stderr
    warned = [line for line in result.stderr.splitlines() if 'does not hold' in line]
    assert warned and all('/controller/pid/' in line for line in warned)


@pytest.mark.parametrize('args', [['--layout', 'nonsense'], ['--layout', 'rviz', '--json'],
                                  ['--layout', 'foxglove', '--json']])
def test_a_layout_we_do_not_ship_is_one_line_and_exit_2(recording, args):
    result = run_replay(recording, *args)
    assert result.returncode == 2
    assert result.stdout == '' and len(result.stderr.splitlines()) == 1, result.stderr
    assert 'Traceback' not in result.stderr and 'error:' in result.stderr
