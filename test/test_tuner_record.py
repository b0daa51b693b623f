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

"""``tuner --record``: the run's ``run.mcap``, its replay, and ``/tuner/progress`` live."""

import json
import signal
import subprocess
import sys
import time

from diffdrive_pid.core.metrics import METRIC_KEYS
from diffdrive_pid.ros.mcap_ros2 import McapReader
from diffdrive_pid.ros.recorder import RUN_METADATA, RUN_TOPICS
from diffdrive_pid.ros.tuner import PROGRESS_LABELS
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float64MultiArray
from test_tuner_graph import read_summary, run_tuners, TunerProcess, write_narrow_abc

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def narrow_abc(tmp_path_factory):
    """Return an ABC settings file with every gain in [0, 10] (stable best gains)."""
    return write_narrow_abc(tmp_path_factory.mktemp('settings'))


def progress_rows(reader: McapReader) -> list:
    """Return the ``/tuner/progress`` messages of the file."""
    return [item.message for item in reader.messages(['/tuner/progress'])]


def assert_progress_matches(message, entry: dict) -> None:
    """Check one progress message against one ``summary.json`` history entry."""
    assert message.layout.dim[0].label == ','.join(PROGRESS_LABELS)
    assert message.layout.dim[0].label.startswith('iteration,evaluations,best_cost')
    assert list(message.data[:3]) == [entry['iteration'], entry['evaluations'],
                                      entry['best_cost']]


def test_recorded_run_holds_progress_parameters_and_the_best_episode(tmp_path, narrow_abc):
    out = tmp_path / 'run'
    iterations = 5
    run_tuners(['--algo', 'abc', '--iterations', str(iterations), '--algo-config',
                str(narrow_abc), '--record', '--output', str(out), '--quiet'])
    summary = read_summary(out)
    assert summary['status'] == 'completed' and summary['mcap_file'] == 'run.mcap'
    assert not summary['metrics']['diverged']  # so the episode has all its samples
    mcap = out / 'run.mcap'
    reader = McapReader(mcap)
    assert reader.complete and reader.warning is None

    progress = progress_rows(reader)
    assert len(progress) == iterations + 1 == len(summary['history'])
    for message, entry in zip(progress, summary['history']):
        assert_progress_matches(message, entry)
    assert list(progress[-1].data[4:]) == summary['best_gains']

    run = reader.metadata[RUN_METADATA]
    assert json.loads(run['scenario']) == summary['scenario']
    assert run['algorithm'] == 'abc' and int(run['seed']) == 0
    assert json.loads(run['settings']) == summary['settings']
    assert json.loads(run['settings'])['cycles'] == iterations
    assert json.loads(run['gains']) == summary['best_gains']
    assert run['status'] == 'completed'
    assert isinstance(json.loads(run['repeated']), dict)  # retried steps left out, if any

    assert set(RUN_TOPICS) == {'/clock', '/odom', '/reference', '/reference_path',
                               '/wheel_torques', '/tracking_error', '/simulator/ground_truth',
                               '/joint_states', '/controller/pid/velocity',
                               '/controller/pid/azimuth', '/simulator/episode_end',
                               '/episode/outcome'}
    assert all(reader.message_counts.get(topic, 0) > 0 for topic in RUN_TOPICS), \
        reader.message_counts
    assert reader.message_counts['/odom'] == 501

    commands = {'json': ['--json', str(mcap)],
                'plot': ['--plot', str(tmp_path / 'plots'), str(mcap)]}
    replays = {key: subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'replay', *args],
                                   capture_output=True, text=True, timeout=60)
               for key, args in commands.items()}
    assert all(r.returncode == 0 for r in replays.values()), [r.stderr for r in replays.values()]
    replayed = json.loads(replays['json'].stdout)
    assert replayed['diverged'] is False and replayed['samples'] == 501
    for key in METRIC_KEYS:  # the cross-track metrics included
        assert replayed[key] == pytest.approx(summary['metrics'][key], rel=1e-9, abs=0.0), key
    assert replayed['outcome'] == summary['metrics']['outcome']
    figures = {path.name: path.read_bytes() for path in (tmp_path / 'plots').glob('*.png')}
    assert {'convergence.png', 'path.png', 'error_x.png', 'error_y.png', 'error_theta.png',
            'wheel_torques.png'} <= set(figures)
    assert all(data.startswith(PNG_MAGIC) and len(data) > 1000 for data in figures.values())


def test_sigint_leaves_a_complete_recording(tmp_path):
    out = tmp_path / 'run'
    with TunerProcess('--algo', 'abc', '--iterations', '1000000', '--record', '--output',
                      str(out)) as tuner:
        tuner.wait_for_line('iteration   10/')
        tuner.signal(signal.SIGINT)
        status = tuner.wait(timeout=20)
    assert status == 130, tuner.output()
    summary = read_summary(out)
    assert summary['interrupted'] is True and summary['mcap_file'] == 'run.mcap'
    reader = McapReader(out / 'run.mcap')
    assert reader.complete and reader.warning is None
    progress = progress_rows(reader)
    assert len(progress) >= 11 and len(progress) == len(summary['history'])
    for message, entry in zip(progress, summary['history']):
        assert_progress_matches(message, entry)
    run = reader.metadata[RUN_METADATA]
    assert run['status'] == 'interrupted'
    assert json.loads(run['gains']) == summary['best_gains']


def test_progress_is_published_on_the_graph(tmp_path):
    out = tmp_path / 'run'
    received = []
    rclpy.init()
    try:
        node = rclpy.create_node('progress_listener')
        node.create_subscription(Float64MultiArray, '/tuner/progress', received.append, 100)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # A long run: a short one may end before discovery matches the two processes.
        with TunerProcess('--algo', 'abc', '--iterations', '1000000', '--output', str(out),
                          '--quiet') as tuner:
            deadline = time.monotonic() + 30.0
            while not received and time.monotonic() < deadline and tuner.process.poll() is None:
                executor.spin_once(timeout_sec=0.05)
            tuner.signal(signal.SIGINT)
            status = tuner.wait(timeout=20)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown()
    assert received, f'no /tuner/progress message within 30 s:\n{tuner.output()}'
    assert status == 130, tuner.output()
    history = read_summary(out)['history']
    for message in received:
        iteration = int(message.data[0])
        assert_progress_matches(message, history[iteration])
        assert len(message.data) == len(PROGRESS_LABELS)


def test_a_step_published_again_is_recorded_once(tmp_path):
    """
    A lockstep retry (the simulator publishing its step again) is in the run's file once.

    The test node re-publishes each new step once, as the simulator's retry watchdog does
    (``_publish_step``): ``/clock``, the ground truth and ``/odom`` again, and the trajectory
    node's ``/reference`` for the copy of ``/clock``.
    """
    from diffdrive_pid.core.episode import EpisodeRunner
    from diffdrive_pid.core.scenario import load_scenario
    from diffdrive_pid.records.names import RUN_METADATA
    from diffdrive_pid.ros import messages
    from diffdrive_pid.ros.graph import InProcessGraph
    from diffdrive_pid.ros.mcap_ros2 import sim_time_ns, stamp_kind
    from diffdrive_pid.ros.run_recording import RunRecording
    from graph_helpers import assert_same_metrics, GAINS
    from nav_msgs.msg import Odometry
    scenario = load_scenario()
    path = tmp_path / 'run.mcap'
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        with InProcessGraph(scenario, quiet=True, namespace='/retried',
                            executor=SingleThreadedExecutor(context=context)) as graph:
            node = rclpy.create_node('retry_probe', namespace='/retried', context=context)
            retried = set()

            def publish_again(message) -> None:
                stamp = messages.ns_from_time(message.header.stamp)
                if stamp not in retried:  # once per step, as a retry after retry_timeout
                    retried.add(stamp)
                    graph.simulator._publish_step()

            node.create_subscription(Odometry, 'odom', publish_again, messages.STREAM_QOS)
            graph.add_node(node)
            recording = RunRecording(node, path, scenario, algorithm='test')
            client = graph.client()
            client.wait_for_graph()
            record = recording.episode(client, graph.executor, GAINS['tuned'])
            recording.close(GAINS['tuned'], 'completed')
            client.close()
    finally:
        rclpy.shutdown(context=context)
    assert len(retried) > 400  # nearly every step was published twice
    assert_same_metrics(record, EpisodeRunner(scenario).run([GAINS['tuned']]).record(0))
    reader = McapReader(path)
    assert reader.complete
    for topic in ('/odom', '/simulator/ground_truth', '/clock', '/reference', '/wheel_torques',
                  '/tracking_error', '/joint_states'):
        stamps = [sim_time_ns(stamp_kind(item.type_name), item.data)
                  for item in reader.messages([topic])]
        steps = 500 if topic == '/joint_states' else 501  # the applied torques: 500 steps
        assert len(stamps) == len(set(stamps)) == steps, (topic, reader.message_counts)
    repeated = json.loads(reader.metadata[RUN_METADATA]['repeated'])  # the copies left out
    for topic in ('/odom', '/simulator/ground_truth', '/clock', '/reference'):
        assert repeated[topic] == len(retried), (topic, repeated)
    assert '/joint_states' not in repeated
