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

"""``replay``: metrics recomputed from recorded runs equal the core's; figures; errors."""

import json
import os
import signal
import subprocess
import sys
import time

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.gains import paper_gains
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.graph import InProcessGraph
from diffdrive_pid.ros.mcap_ros2 import McapReader, McapWriter
from diffdrive_pid.ros.recorder import drain, Recorder, RUN_METADATA, run_metadata, RUN_TOPICS
from diffdrive_pid.ros.replay import player_qos
from diffdrive_pid.ros.tuner import PROGRESS_LABELS
from in_process import run_cli
from mcap.reader import make_reader
from nav_msgs.msg import Odometry, Path as PathMsg
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

STABLE = [158.51, 30.15, 3.4, 51.19, 196.89, 0.65]
OTHER = [50.0, 1.0, 0.5, 30.0, 0.0, 0.5]
METRIC_KEYS = ('mse_x', 'mse_y', 'mse_theta', 'mse', 'mse_along', 'mse_lateral', 'diverged',
               't_diverged', 'cross_track_rms', 'cross_track_max', 'outcome')


def replay(*args, timeout=120):
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'replay', *map(str, args)],
                          capture_output=True, text=True, timeout=timeout,
                          env=os.environ.copy())


def assert_metrics_equal(ours, expected, rel=1e-9):
    assert set(METRIC_KEYS) <= set(ours)
    for key in METRIC_KEYS:
        if isinstance(expected[key], float):
            assert ours[key] == pytest.approx(expected[key], rel=rel, abs=0), key
        else:
            assert ours[key] == expected[key], key


def core_traces(gains, scenario=None):
    batch = EpisodeRunner(scenario or load_scenario()).run([gains], traces=True)
    return {key: value[0] for key, value in batch.traces.items()}, batch.record(0)


def write_core_episodes(path, gains_list, metadata=True, chunk_size=256 * 1024, scenario=None):
    """Write /clock, /odom, /reference and /wheel_torques of core episodes, one after another."""
    scenario = scenario or load_scenario()
    odometry, pose = messages.OdometryWriter(), messages.PoseWriter()
    log_time = 1_700_000_000_000_000_000
    with McapWriter(path, chunk_size=chunk_size) as writer:
        if metadata:
            writer.add_metadata(RUN_METADATA, run_metadata(scenario))
        for gains in gains_list:
            traces, _ = core_traces(gains, scenario)
            for k in range(traces['t'].size):
                if not np.isfinite(traces['x'][k]) and k and not np.isfinite(traces['x'][k - 1]):
                    break  # after the diverged sample: the kernel recorded nothing
                stamp = messages.stamp_ns(k, scenario.sampling.dt)
                for topic, message in (
                        ('/clock', messages.clock_message(stamp)),
                        ('/odom', odometry.message(stamp, traces['x'][k], traces['y'][k],
                                                   traces['theta'][k], 0.0, 0.0)),
                        ('/reference', pose.message(stamp, traces['x_d'][k], traces['y_d'][k],
                                                    traces['theta_d'][k])),
                        ('/wheel_torques', Float64MultiArray(
                            data=[traces['tau_right'][k], traces['tau_left'][k]]))):
                    log_time += 1000
                    writer.write(topic, message, log_time)
    return path


@pytest.fixture(scope='module')
def graph_run(tmp_path_factory):
    """Two episodes (OTHER, then STABLE) run through the node graph and recorded."""
    out = tmp_path_factory.mktemp('graph') / 'run.mcap'
    scenario = load_scenario()
    with InProcessGraph(scenario) as graph:
        node = rclpy.create_node('graph_recorder')
        graph.add_node(node)
        client = graph.client()  # its /episode/outcome publisher is one of RUN_TOPICS
        recorder = Recorder(node, out, RUN_TOPICS)
        recorder.add_run_metadata(scenario, algorithm='abc', seed=1, gains=STABLE)
        end = time.monotonic() + 20
        while not recorder.ready:
            assert time.monotonic() < end
            graph.spin_once(0.01)
        records = [client.run(OTHER), client.run(STABLE)]
        for iteration, best in enumerate([1e6, 3e-5, 8.7e-8]):
            progress = Float64MultiArray(data=[iteration, 40.0 * (iteration + 1), best, 0.1]
                                         + STABLE)
            progress.layout.dim = [MultiArrayDimension(label=','.join(PROGRESS_LABELS),
                                                       size=len(PROGRESS_LABELS),
                                                       stride=len(PROGRESS_LABELS))]
            recorder.write('/tuner/progress', progress)
        drain(graph.executor, recorder)
        recorder.close()
    return out, records


def test_replay_json_equals_the_graph_and_the_core(graph_run):
    path, records = graph_run
    result = replay(path, '--json')
    assert result.returncode == 0, result.stderr
    ours = json.loads(result.stdout)
    assert (ours['samples'], ours['episode'], ours['episodes']) == (501, 2, 2)
    assert ours['source'] == str(path)
    assert_metrics_equal(ours, records[1], rel=1e-12)  # what the run itself reported
    assert_metrics_equal(ours, core_traces(STABLE)[1])  # the core's episode


def record_graph_episode(scenario, gains, path):
    """Run one episode of ``gains`` through the node graph, recorded; return its record."""
    with InProcessGraph(scenario, quiet=True) as graph:
        node = rclpy.create_node('graph_recorder')
        graph.add_node(node)
        client = graph.client()  # its /episode/outcome publisher is one of RUN_TOPICS
        recorder = Recorder(node, path, RUN_TOPICS)
        recorder.add_run_metadata(scenario, gains=list(gains))
        end = time.monotonic() + 20
        while not recorder.ready:
            assert time.monotonic() < end
            graph.spin_once(0.01)
        record = client.run(gains)
        drain(graph.executor, recorder)
        recorder.close()
    return record


# realistic (noise, delay, torque limit) with the line of sight and the delay compensated
CONVERGING = {'controller': {'lateral_gain': 2.0, 'delay_compensation': 'reference_time'}}


@pytest.mark.parametrize('gains, outcome', [
    (STABLE, 'limit_cycle'),  # rides the torque limit
    ([0.0, 0.0, 0.0, 30.0, 0.0, 0.5, 3.0], 'lost')])  # no velocity loop: it never drives
def test_replay_gives_the_recorded_runs_cross_track_metrics_and_outcome(
        tmp_path, gains, outcome):
    scenario = scenario_from_dict(merge(load_scenario('realistic').to_dict(), CONVERGING))
    path = tmp_path / 'run.mcap'
    record = record_graph_episode(scenario, gains, path)
    assert record['outcome'] == outcome and not record['diverged']
    result = replay(path, '--json')
    assert result.returncode == 0, result.stderr
    ours = json.loads(result.stdout)
    assert ours['samples'] == 501
    assert_metrics_equal(ours, record, rel=1e-12)  # outcome and cross-track metrics included
    core = EpisodeRunner(scenario).run([gains]).record(0)
    assert core['outcome'] == outcome


ROS_MODULES = ('rclpy', 'rosidl_runtime_py', 'rpyutils', 'builtin_interfaces', 'std_msgs',
               'std_srvs', 'nav_msgs', 'geometry_msgs', 'sensor_msgs', 'rosgraph_msgs',
               'rcl_interfaces')
# python -c: every ROS module fails to import (None in sys.modules), then python -m diffdrive_pid
WITHOUT_ROS = f"""
import sys
for name in {ROS_MODULES!r}:
    sys.modules[name] = None
from diffdrive_pid.__main__ import main
status = main()
loaded = sorted(m for m, v in sys.modules.items() if v is not None and m.split('.')[0] in
                {ROS_MODULES!r})
assert not loaded, loaded
sys.exit(status)
"""


def test_replay_needs_no_ros(graph_run, tmp_path):
    path, records = graph_run
    result = subprocess.run([sys.executable, '-c', WITHOUT_ROS, 'replay', str(path), '--json',
                             '--plot', str(tmp_path / 'figures')],
                            capture_output=True, text=True, timeout=120, env=os.environ.copy())
    assert result.returncode == 0, result.stderr
    ours = json.loads(result.stdout)
    assert ours == json.loads(replay(path, '--json').stdout)
    assert_metrics_equal(ours, records[1], rel=1e-12)
    assert len(list((tmp_path / 'figures').glob('*.png'))) == 6
    blocked = subprocess.run([sys.executable, '-c', WITHOUT_ROS, 'replay', str(path),
                              '--republish'], capture_output=True, text=True, timeout=120,
                             env=os.environ.copy())
    assert blocked.returncode == 2 and blocked.stdout == ''  # the guard works: rclpy is absent
    assert blocked.stderr.count('\n') == 1 and '--republish needs ROS 2 (rclpy)' in blocked.stderr


def test_replay_table_has_the_paper_rows(graph_run):
    result = replay(graph_run[0])
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert 'episode 2 of 2' in lines[0] and 'from run metadata' in lines[0]
    labels = [line.split()[0] for line in lines[2:6]]
    assert labels == ['e_x', 'e_y', 'e_theta', 'total']
    assert float(lines[5].split()[-1]) == pytest.approx(graph_run[1][1]['mse'], rel=1e-4)


def test_replay_plot_writes_the_figures(graph_run, tmp_path):
    result = replay(graph_run[0], '--plot', tmp_path / 'figures')
    assert result.returncode == 0, result.stderr
    names = sorted(p.name for p in (tmp_path / 'figures').iterdir())
    assert names == ['convergence.png', 'error_theta.png', 'error_x.png', 'error_y.png',
                     'path.png', 'wheel_torques.png']
    for name in names:
        data = (tmp_path / 'figures' / name).read_bytes()
        assert data.startswith(b'\x89PNG\r\n\x1a\n') and len(data) > 10_000, name


def test_replay_plot_into_an_unwritable_folder_fails_first(graph_run, tmp_path):
    blocker = tmp_path / 'a-file'
    blocker.write_text('')
    result = replay(graph_run[0], '--plot', blocker / 'figures')
    assert result.returncode == 2 and result.stdout == ''
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and 'is not writable' in lines[0], result.stderr


@pytest.mark.parametrize('joint_states_first', [False, True])
def test_samples_are_taken_by_stamp_not_by_arrival(tmp_path, joint_states_first):
    """Each /joint_states of step k received before /odom k (as on a recorder --all file)."""
    scenario = load_scenario()
    traces, record = core_traces(STABLE)
    odometry, pose = messages.OdometryWriter(), messages.PoseWriter()
    joints = messages.JointStateWriter()
    path = tmp_path / 'early.mcap'
    log_time = 1_700_000_000_000_000_000
    with McapWriter(path) as writer:
        writer.add_metadata(RUN_METADATA, run_metadata(scenario))
        for k in range(traces['t'].size):
            stamp = messages.stamp_ns(k, scenario.sampling.dt)
            sample = [('/clock', messages.clock_message(stamp)),
                      ('/odom', odometry.message(stamp, traces['x'][k], traces['y'][k],
                                                 traces['theta'][k], 0.0, 0.0)),
                      ('/reference', pose.message(stamp, traces['x_d'][k], traces['y_d'][k],
                                                  traces['theta_d'][k]))]
            if k < traces['t'].size - 1:  # the torques applied over step k, k -> k + 1
                effort = ('/joint_states', joints.message(
                    stamp, 0.0, 0.0, traces['tau_right'][k], traces['tau_left'][k]))
                sample = [effort] + sample if joint_states_first else sample + [effort]
            for topic, message in sample:
                log_time += 1000
                writer.write(topic, message, log_time)
    result = replay(path, '--json')
    assert result.returncode == 0, result.stderr
    ours = json.loads(result.stdout)
    for key in ('peak_torque', 'rms_torque', 'torque_total_variation', 'saturated_fraction'):
        assert ours[key] == pytest.approx(record[key], rel=1e-9), key


def test_replay_without_metadata_uses_the_stamps(tmp_path):
    path = write_core_episodes(tmp_path / 'plain.mcap', [OTHER, STABLE], metadata=False)
    result = replay(path, '--json')
    assert result.returncode == 0, result.stderr
    ours = json.loads(result.stdout)
    assert ours['samples'] == 501 and ours['episode'] == 2
    assert_metrics_equal(ours, core_traces(STABLE)[1])


def test_replay_of_a_waypoint_run_with_and_without_its_file(tmp_path):
    points = tmp_path / 'points.csv'
    points.write_text('x,y\n0,0\n1,0\n2,1\n3,1\n4,0\n')
    scenario = scenario_from_dict(merge(load_scenario().to_dict(), {'trajectory': {
        'shape': 'waypoints', 'file': str(points), 'profile': 'trapezoidal', 't_end': 0}}))
    path = write_core_episodes(tmp_path / 'waypoints.mcap', [STABLE], scenario=scenario)
    expected = core_traces(STABLE, scenario)[1]
    result = replay(path, '--json')
    assert result.returncode == 0 and result.stderr == '', result.stderr
    ours = json.loads(result.stdout)
    assert ours['samples'] == round(scenario.trajectory.t_end / 0.01) + 1
    assert_metrics_equal(ours, expected)
    points.unlink()  # replayed on another machine: the recorded /reference is what counts
    result = replay(path, '--json')
    assert result.returncode == 0, result.stderr
    assert result.stderr.strip().splitlines() == [
        f"replay: warning: the run's waypoints file {str(points)!r} is not here: the recorded "
        '/reference is replayed as it is']
    assert_metrics_equal(json.loads(result.stdout), expected)


def test_replay_of_a_diverged_episode(tmp_path):
    path = write_core_episodes(tmp_path / 'diverged.mcap', [paper_gains('ga')])
    result = replay(path, '--json')
    assert result.returncode == 0, result.stderr
    ours = json.loads(result.stdout)
    expected = core_traces(paper_gains('ga'))[1]
    assert expected['diverged']
    assert_metrics_equal(ours, expected)


def test_truncated_file_warns_and_uses_the_last_complete_episode(tmp_path):
    full = write_core_episodes(tmp_path / 'full.mcap', [OTHER, STABLE], chunk_size=32 * 1024)
    with open(full, 'rb') as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    cut = chunks[-3].chunk_start_offset + chunks[-3].chunk_length // 2  # inside episode 2
    truncated = tmp_path / 'truncated.mcap'
    truncated.write_bytes(full.read_bytes()[:cut])
    result = replay(truncated, '--json')
    assert result.returncode == 0, result.stderr
    warnings = result.stderr.strip().splitlines()
    assert len(warnings) == 2 and all(w.startswith('replay: warning: ') for w in warnings)
    assert 'truncated file' in warnings[0] and 'recovered' in warnings[0]
    assert 'using episode 1 of 2' in warnings[1]
    ours = json.loads(result.stdout)
    assert ours['episode'] == 1
    assert_metrics_equal(ours, core_traces(OTHER)[1])


def test_bad_files_exit_2_with_one_line(tmp_path):
    text = tmp_path / 'notes.mcap'
    text.write_text('not a bag\n')
    no_reference = tmp_path / 'odom_only.mcap'
    with McapWriter(no_reference) as writer:
        writer.write('/odom', Odometry())
    corrupt = tmp_path / 'corrupt.mcap'
    content = bytearray(write_core_episodes(tmp_path / 'good.mcap', [OTHER]).read_bytes())
    content[200:260] = bytes(60)
    corrupt.write_bytes(bytes(content))
    cases = {text: 'not an MCAP file', no_reference: 'no messages on /reference',
             corrupt: 'corrupt', tmp_path / 'missing.mcap': 'no such file'}
    for path, expected in cases.items():
        result = run_cli('replay', path, '--json')
        assert result.returncode == 2, (path, result.stderr)
        assert result.stdout == ''
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and expected in lines[0] and str(path) in lines[0], lines
    result = run_cli('replay', text, '--rate', '0', '--republish')
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1


# 500: a burst of the whole file (1,503 messages in ~10 ms) that a keep-last-10 player lost
@pytest.mark.parametrize('rate', ['25', '500'])
def test_republish_plays_the_messages_back(tmp_path, rate):
    path = tmp_path / 'play.mcap'
    write_core_episodes(path, [STABLE], metadata=False)
    reference_path = PathMsg()
    reference_path.header.frame_id = 'odom'
    with McapWriter(path.with_name('play_path.mcap')) as writer:
        for item in McapReader(path).messages():
            if item.topic != '/reference':
                writer.write_serialized(item.topic, item.data, item.log_time,
                                        type_name=item.type_name)
        writer.add_channel('/reference_path', 'nav_msgs/msg/Path',
                           [QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)])
        writer.write('/reference_path', reference_path, 1_800_000_000_000_000_000)
    recorded = [m.message for m in McapReader(path).messages(['/odom'])]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node('viewer', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    received = {'/odom': [], '/clock': [], '/wheel_torques': [], '/reference_path': []}
    types = {'/odom': Odometry, '/clock': Clock, '/wheel_torques': Float64MultiArray,
             '/reference_path': PathMsg}
    for topic, cls in types.items():
        qos = (QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
               if topic == '/reference_path' else QoSProfile(depth=2000))
        node.create_subscription(cls, topic, received[topic].append, qos)
    process = subprocess.Popen(
        [sys.executable, '-m', 'diffdrive_pid', 'replay', str(path.with_name('play_path.mcap')),
         '--republish', '--rate', rate, '--wait-for-subscribers'],
        env=os.environ.copy(), start_new_session=True, stderr=subprocess.PIPE, text=True)
    expected = {'/odom': len(recorded), '/clock': len(recorded),
                '/wheel_torques': len(recorded), '/reference_path': 1}
    try:
        end = time.monotonic() + 60
        finished_at = None
        while (process.poll() is None
               or any(len(received[t]) < n for t, n in expected.items())):
            assert time.monotonic() < end, 'republishing timed out'
            executor.spin_once(timeout_sec=0.01)
            if process.poll() is not None:
                finished_at = finished_at or time.monotonic()
                if time.monotonic() - finished_at > 2.0:
                    break  # everything it sent has had time to arrive
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert process.returncode == 0, process.stderr.read()
    assert received['/odom'] == recorded
    assert {t: len(m) for t, m in received.items()} == expected


def test_the_player_keeps_a_history_deep_enough_for_a_burst():
    volatile = QoSProfile(depth=10)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    assert player_qos(volatile).depth == messages.STREAM_QOS.depth
    assert player_qos(QoSProfile(depth=5000)).depth == 5000
    assert player_qos(latched).depth == 1  # a late subscriber gets the last one only
