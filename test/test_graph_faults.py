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

"""Faults of the node graph: duplicate nodes, untrusted episode ends, NaN on the topics."""

import json
import os
import subprocess
import sys
import time

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.metrics import DIVERGED_COST
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.graph import GraphError, InProcessGraph, namespace_options, RESEND_PERIOD
from diffdrive_pid.ros.simulator import SimulatorNode
from graph_helpers import assert_same_metrics, GAINS, output, start_node, stop
import numpy as np
import pytest
import rclpy
from std_msgs.msg import String

SHORT = scenario_from_dict(merge(load_scenario().to_dict(), {'trajectory': {'t_end': 0.3}}))


@pytest.fixture(scope='module')
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


def spin_until(graph, done, timeout=10.0) -> bool:
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        graph.spin_once(0.05)
    return done()


# --- item 1: exactly one simulator, controller, trajectory node ---------------------------------

def test_a_second_simulator_is_refused_by_name(ros):
    namespace = '/dup_refused'
    with InProcessGraph(SHORT, quiet=True, namespace=namespace) as graph:
        extra = SimulatorNode(SHORT, autostart=False, **namespace_options(namespace))
        graph.add_node(extra)
        client = graph.client()
        try:
            assert spin_until(graph, lambda: client.duplicates())
            with pytest.raises(GraphError) as caught:
                client.wait_for_graph()
        finally:
            graph.executor.remove_node(extra)
            extra.destroy_node()
    message = str(caught.value)
    assert f'2 publishers of {namespace}/odom ({namespace}/simulator, {namespace}/simulator)' \
        in message
    assert f'2 servers of {namespace}/simulator/reset' in message
    assert '/clock' in message and 'controller' not in message
    assert '\n' not in message


def test_a_simulator_joining_during_the_run_fails_that_episode(ros):
    namespace = '/dup_joined'
    with InProcessGraph(SHORT, quiet=True, namespace=namespace) as graph:
        client = graph.client()
        client.wait_for_graph()
        first = client.run(GAINS['tuned'])
        assert not first['diverged']
        extra = SimulatorNode(SHORT, autostart=False, **namespace_options(namespace))
        graph.add_node(extra)
        try:
            assert spin_until(graph, lambda: client.duplicates())
            with pytest.raises(GraphError, match='not scored: more than one graph answers'):
                client.run(GAINS['tuned'])
        finally:
            graph.executor.remove_node(extra)
            extra.destroy_node()
        # once it is gone the graph is one graph again
        assert spin_until(graph, lambda: not client.duplicates())
        assert client.run(GAINS['tuned'])['mse'] == first['mse']


def test_a_simulator_joining_during_graph_tuning_refuses_the_run(ros):
    """Found after some episodes, a second graph is the same refusal as at the start (exit 2)."""
    from diffdrive_pid.core.errors import UsageError
    from diffdrive_pid.ros.graph_problem import GraphProblem
    node = rclpy.create_node('test_joining_tuner')
    problem = GraphProblem(node, SHORT, inprocess=True)
    try:
        assert problem.evaluate(np.array([GAINS['tuned']]))[0] < DIVERGED_COST
        graph = problem.graph
        extra = SimulatorNode(SHORT, autostart=False,
                              **namespace_options(graph.simulator.get_namespace()))
        graph.add_node(extra)
        try:
            assert spin_until(graph, lambda: problem.client.duplicates())
            with pytest.raises(UsageError, match='--backend graph: episode 2 not scored: more '
                               'than one graph answers here: .*nothing written'):
                problem.evaluate(np.array([GAINS['tuned']]))
        finally:
            graph.executor.remove_node(extra)
            extra.destroy_node()
    finally:
        problem.close()
        node.destroy_node()


# --- item 3: /simulator/episode_end is untrusted input --------------------------------------

GOOD_END = ('{"episode": 3, "reason": "completed", "sample": 500, "t": 5.0, '
            '"t_ns": 5000000000, "steps": 500, "stale_torques": 0}')


@pytest.mark.parametrize('text, words', [
    ('{"episode": 1e400, "reason": "completed", "sample": 1}', 'episode not an integer'),
    ('{"episode": 1, "reason": "completed", "sample": -1}', 'sample not an integer'),
    ('{"episode": true, "reason": "completed", "sample": 1}', 'episode not an integer'),
    ('{"episode": 1, "reason": "completed", "sample": 1, "steps": "x"}', 'steps not'),
    ('{"episode": 1, "reason": "completed", "sample": 99999999999999999999}', 'sample not'),
    ('{"episode": 1, "reason": "exploded", "sample": 1}', 'unknown reason'),
    ('{"episode": 1, "reason": "completed"}', 'without episode and sample'),
    ('[' * 100_000 + ']' * 100_000, r'characters \(at most'),
    ('[' * 2000 + ']' * 2000, r'not JSON \(RecursionError\)'),
    ('[1, 2]', 'not a JSON object'),
    ('{"episode": 1, "reason": ', 'not JSON'),
    ('x' * 5000, r'characters \(at most'),
])
def test_a_malformed_episode_end_is_a_short_message_error(text, words):
    with pytest.raises(messages.MessageError, match=words) as caught:
        messages.read_episode_end(String(data=text))
    assert len(str(caught.value)) < 200


def test_a_good_episode_end_is_read_with_its_cause():
    end = messages.read_episode_end(String(data=GOOD_END))
    assert end == {'reason': 'completed', 'episode': 3, 'sample': 500, 't_ns': 5_000_000_000,
                   'steps': 500, 'stale_torques': 0, 't': 5.0}
    message = messages.episode_end_message(4, 'diverged', 7, 0.01, 70, cause='why ' * 200)
    end = messages.read_episode_end(message)
    assert end['cause'].startswith('why why') and len(end['cause']) == messages.END_CAUSE_LIMIT


def test_the_client_ignores_malformed_ends_and_keeps_going(ros):
    with InProcessGraph(SHORT, quiet=True, namespace='/bad_ends') as graph:
        client = graph.client()
        client.wait_for_graph()
        for text in ('{"episode": 1e400, "reason": "completed", "sample": 1}',
                     '[' * 2000 + ']' * 2000, 'null'):
            client._on_end(String(data=text))  # what the subscription does with them
        assert client.ignored_ends == 3
        assert not client.run(GAINS['tuned'])['diverged']


def publishers_seen(topic: str, count: int, timeout: float = 30.0) -> bool:
    """Wait until a node of this process sees ``count`` publishers of ``topic``."""
    node = rclpy.create_node('publisher_count_probe')
    try:
        deadline = time.monotonic() + timeout
        while node.count_publishers(topic) < count:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.1)
        return True
    finally:
        node.destroy_node()


def test_episode_cli_with_an_injector_on_episode_end_is_one_line(ros, tmp_path):
    """A node publishing garbage on /simulator/episode_end: no traceback, named, exit 1 or 2."""
    processes = [start_node('simulator', '--no-autostart'), start_node('controller'),
                 start_node('trajectory')]
    injector = subprocess.Popen(
        [sys.executable, '-c', INJECTOR], env=os.environ.copy(), start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        # the injector is up before the two executables start (else a loaded machine runs the
        # episode before the injector exists)
        assert publishers_seen('/simulator/episode_end', 2)
        # The episode process discovers the injector on its own: found after the client's
        # settle, it is refused at the episode's end, so the episode lasts long enough for
        # discovery to have found it by then (DESIGN.md: up to 2.6 s seen; a participant that
        # missed the first announcements waits for the next, some 3 s later). 15 s of
        # simulated time ran in under 2 s of lockstep on a quiet machine and missed it once
        # (fresh-clone CI, 2026-12-25): 45 s lasts some 5 s quiet, 15 s beside a CPU hog.
        longer = tmp_path / 'longer.yaml'
        longer.write_text('trajectory:\n  t_end: 45.0\n')
        result = subprocess.run(
            [sys.executable, '-m', 'diffdrive_pid', 'episode', '--gains', '50', '1', '0.5',
             '30', '0', '0.5', '--wait', '30', '--config', str(longer)],
            env=os.environ.copy(), capture_output=True, text=True, timeout=120)
        tuner = subprocess.run(
            [sys.executable, '-m', 'diffdrive_pid', 'tuner', '--algo', 'random',
             '--evaluations', '3', '--backend', 'graph', '--output', str(tmp_path / 'run')],
            env=os.environ.copy(), capture_output=True, text=True, timeout=90)
    finally:
        stop(processes + [injector])
    # the graph tuner refuses the same graph before any work: no result from mixed episodes
    assert tuner.returncode == 2, tuner.stderr
    assert 'publishers of /simulator/episode_end (/injector, /simulator)' in tuner.stderr
    assert 'Traceback' not in tuner.stderr and not (tmp_path / 'run' / 'summary.json').exists()
    assert 'Traceback' not in result.stderr, result.stderr
    assert result.returncode in (1, 2), (result.stdout, result.stderr)
    error_lines = [line for line in result.stderr.splitlines() if 'error:' in line]
    assert len(error_lines) == 1, result.stderr
    assert 'publishers of /simulator/episode_end (/injector, /simulator)' in error_lines[0]
    for process in processes:
        assert 'Traceback' not in output(process)


INJECTOR = """
import json, time, rclpy
from std_msgs.msg import String
from diffdrive_pid.ros import messages
rclpy.init()
node = rclpy.create_node('injector')
publisher = node.create_publisher(String, messages.EPISODE_END_TOPIC, messages.CONTROL_QOS)
texts = ['{"episode": 1e400, "reason": "completed", "sample": 1}', '[' * 3000 + ']' * 3000,
         '{"episode": 1, "reason": "completed", "sample": 1e999}']
while True:
    for text in texts:
        publisher.publish(String(data=text))
        rclpy.spin_once(node, timeout_sec=0.02)
"""


def drop_first_answer(node, suffix: str) -> list:
    """
    Make ``node``'s service ending in ``suffix`` lose its first answer; returns the requests.

    That is what rmw_fastrtps does when the server's response writer has not yet matched the
    client's reader.
    """
    service = next(s for s in node.services if s.srv_name.endswith(suffix))
    send, requests = service.send_response, []

    def send_all_but_the_first(response, header):
        requests.append(header)
        if len(requests) > 1:
            send(response, header)
    service.send_response = send_all_but_the_first
    return requests


@pytest.mark.parametrize('node_name, suffix', [('simulator', '/set_parameters_atomically'),
                                               ('controller', '/reset')])
def test_an_idempotent_request_whose_answer_is_lost_is_sent_again(ros, node_name, suffix):
    namespace = f'/lost_{node_name}'
    with InProcessGraph(SHORT, quiet=True, namespace=namespace) as graph:
        requests = drop_first_answer(getattr(graph, node_name), suffix)
        client = graph.client()
        started = time.monotonic()
        client.wait_for_graph()
        record = client.run(GAINS['modest'])
        assert time.monotonic() - started >= 1.0  # RESEND_PERIOD
        assert len(requests) == 2 and record['outcome'] == 'tracked'


def hold_first_episode(simulator, seconds: float) -> None:
    """Make each step of the simulator's first episode take at least ``seconds``."""
    advance = simulator._advance

    def slow_advance(*torques):
        if simulator.episode == 1:
            time.sleep(seconds)
        advance(*torques)
    simulator._advance = slow_advance


@pytest.mark.parametrize('t_end', [0.3, 20.0])
def test_a_lost_simulator_reset_answer_is_sent_again_for_a_new_episode(ros, t_end):
    """
    The first reset's episode runs unseen; the record is the second's, equal to the core's.

    0.3 s of lockstep is over before the reset is sent again; 20 s is not: the second reset
    interrupts it, and its samples come before the new episode's on every topic. (Lockstep on
    a quiet machine can run 20 s within the resend period, so the first episode's steps are
    held to take twice that period in all.)
    """
    scenario = scenario_from_dict(merge(SHORT.to_dict(), {'trajectory': {'t_end': t_end}}))
    with InProcessGraph(scenario, quiet=True, namespace='/lost_reset') as graph:
        requests = drop_first_answer(graph.simulator, '/reset')
        if t_end > 1:
            hold_first_episode(graph.simulator, 2 * RESEND_PERIOD / scenario.n_steps)
        client = graph.client()
        client.wait_for_graph()
        record = client.run(GAINS['modest'])
        assert len(requests) == 2 and client.last_episode['episode'] == 2
        assert graph.simulator.episode == 2
        first_end = client._ends.get(1, {}).get('reason')
    assert first_end == ('completed' if t_end < 1 else 'interrupted')
    assert_same_metrics(record, EpisodeRunner(scenario).run([GAINS['modest']]).record(0))


# --- item 2: say what non-finite value was received -----------------------------------------

def test_nan_torques_end_the_episode_saying_what_was_received(ros):
    namespace = '/nan_torques'
    with InProcessGraph(SHORT, quiet=True, namespace=namespace) as graph:
        client = graph.client()
        client.wait_for_graph()
        # the controller is the only torque publisher: make it compute NaN from its gains
        graph.controller.pair.gains[0] = float('nan')
        original = graph.controller._on_parameters_set

        def keep_nan(parameters):
            original(parameters)
            graph.controller.pair.gains[0] = float('nan')
        graph.controller._on_parameters_set = keep_nan
        graph.controller._post_set_parameters_callbacks = [keep_nan]
        record = client.run(GAINS['tuned'])
    assert record['diverged']
    notes = client.last_episode['notes']
    assert any('received non-finite /wheel_torques [nan' in note for note in notes), notes
    assert client.last_episode['end']['cause'].startswith('non-finite state at t = ')


def test_the_graph_tuner_keeps_the_notes_of_its_episodes_for_the_summary(ros):
    from diffdrive_pid.ros.graph_problem import GraphBackend, GraphProblem
    node = rclpy.create_node('test_notes_tuner')
    problem = GraphProblem(node, SHORT, inprocess=True)
    try:
        controller = problem.graph.controller
        original = controller._on_parameters_set

        def keep_nan(parameters):
            original(parameters)
            controller.pair.gains[0] = float('nan')
        controller._on_parameters_set = keep_nan
        controller._post_set_parameters_callbacks = [keep_nan]
        costs = problem.evaluate(np.array([GAINS['tuned'], GAINS['modest']]))
        notes = GraphBackend(problem, problem).summary()['graph_notes']
    finally:
        problem.close()
        node.destroy_node()
    assert np.all(costs >= DIVERGED_COST)
    assert notes['episodes'] >= 2
    assert any('received non-finite /wheel_torques [nan' in note for note in notes['notes'])


def test_nan_tracking_errors_are_named(ros):
    from diffdrive_pid.records.episode_samples import EpisodeSamples
    collection = EpisodeSamples(SHORT)
    collection.add_distance_error(0, float('nan'), (0.0, 0.0, float('nan'), float('nan')))
    collection.add_distance_error(10_000_000, float('nan'), (float('nan'),) * 4)
    assert collection.notes == {
        '/tracking_error': 'received non-finite /tracking_error [0.0, 0.0, nan, nan] at '
                           't = 0.0000 s'}


# --- item 10: the controller gets its gains back -------------------------------------------

def test_the_client_gives_the_controller_its_gains_back(ros):
    with InProcessGraph(SHORT, gains=GAINS['modest'], quiet=True, namespace='/restore') as graph:
        client = graph.client()
        client.wait_for_graph()
        client.run(GAINS['tuned'])
        assert list(graph.controller.pair.gains) == GAINS['tuned']
        assert client.restore_gains() == GAINS['modest']
        assert list(graph.controller.pair.gains) == GAINS['modest']
        assert client.restore_gains(GAINS['azimuth_only']) == GAINS['azimuth_only']
        assert list(graph.controller.pair.gains) == GAINS['azimuth_only']


def test_the_client_gives_the_controller_its_lateral_gain_back(ros):
    """Seven gains round-trip when the controller has a lateral gain; six leave the scenario's."""
    scenario = scenario_from_dict(merge(SHORT.to_dict(), {'controller': {'lateral_gain': 1.5}}))
    with InProcessGraph(scenario, gains=GAINS['modest'], quiet=True,
                        namespace='/restore_lateral') as graph:
        client = graph.client()
        client.wait_for_graph()
        lateral_gain = graph.controller.pair.controller
        client.run(GAINS['tuned'] + [4.0])
        assert graph.controller.get_parameter('lateral_gain').value == 4.0
        assert client.controller_gains() == GAINS['tuned'] + [4.0]
        assert client.restore_gains() == GAINS['modest'] + [1.5]
        assert list(graph.controller.pair.gains) == GAINS['modest']
        assert graph.controller.pair.controller == lateral_gain  # lateral_gain 1.5 again
        assert client.restore_gains(GAINS['azimuth_only'] + [0.5]) == \
            GAINS['azimuth_only'] + [0.5]
        assert graph.controller.pair.controller.lateral_gain == 0.5
        client.restore_gains(GAINS['azimuth_only'])  # six: the scenario's k_lat
        assert graph.controller.pair.controller.lateral_gain == 1.5
    with InProcessGraph(SHORT, gains=GAINS['modest'] + [2.5], quiet=True,
                        namespace='/seven_gains') as graph:
        assert graph.controller.get_parameter('lateral_gain').value == 2.5
        client = graph.client()
        client.wait_for_graph()  # pushes SHORT's lateral_gain, 0: six gains
        assert client.controller_gains() == GAINS['modest']


def controller_gains_of_processes() -> list:
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        from diffdrive_pid.ros.graph import EpisodeClient
        node = rclpy.create_node('gains_probe', context=context)
        client = EpisodeClient(node)
        deadline = time.monotonic() + 30
        while not client._parameters['controller'].services_are_ready():
            assert time.monotonic() < deadline
            client.executor.spin_once(timeout_sec=0.05)
        gains = client.controller_gains()
        client.close()
        node.destroy_node()
        return gains
    finally:
        rclpy.shutdown(context=context)


def test_tuner_and_episode_on_a_running_graph_put_the_gains_back(tmp_path):
    processes = [start_node('simulator', '--no-autostart'),
                 start_node('controller', '--gains', *map(str, GAINS['modest'])),
                 start_node('trajectory')]
    try:
        tune = [sys.executable, '-m', 'diffdrive_pid', 'tuner', '--algo', 'random',
                '--evaluations', '3', '--backend', 'graph', '--quiet', '--seed', '1']
        result = subprocess.run(tune + ['--output', str(tmp_path / 'a')], env=os.environ.copy(),
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr
        assert '/controller has its own gains again' in result.stderr
        assert controller_gains_of_processes() == GAINS['modest']

        result = subprocess.run(tune + ['--output', str(tmp_path / 'b'), '--set-best'],
                                env=os.environ.copy(), capture_output=True, text=True,
                                timeout=120)
        assert result.returncode == 0, result.stderr
        best = json.loads((tmp_path / 'b' / 'summary.json').read_text())['best_gains']
        assert controller_gains_of_processes() == best[:6]  # best_gains: k_lat 7th

        episode = [sys.executable, '-m', 'diffdrive_pid', 'episode', '--gains',
                   *map(str, GAINS['tuned'])]
        result = subprocess.run(episode, env=os.environ.copy(), capture_output=True, text=True,
                                timeout=60)
        assert result.returncode == 0, result.stderr
        assert controller_gains_of_processes() == best[:6]  # best_gains: k_lat 7th
        result = subprocess.run(episode + ['--keep-gains'], env=os.environ.copy(),
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
        assert controller_gains_of_processes() == GAINS['tuned']
    finally:
        stop(processes)
    for process in processes:
        assert 'Traceback' not in output(process)


# --- item 14: what a user meets first ------------------------------------------------------

def test_odometry_covariance_is_the_sensing_noise(ros):
    from diffdrive_pid.core.sensing import pose_covariance
    realistic = load_scenario('realistic')
    sensing = realistic.sensing
    assert sensing.pose_noise_stddev > 0 and sensing.yaw_noise_stddev > 0
    node = SimulatorNode(realistic, autostart=False, namespace='/covariance')
    try:
        covariance = list(node.odometry.msg.pose.covariance)
        assert covariance == pose_covariance(realistic)
        assert covariance[0] == covariance[7] == sensing.pose_noise_stddev ** 2
        assert covariance[35] == sensing.yaw_noise_stddev ** 2
        assert sum(covariance) == covariance[0] + covariance[7] + covariance[35]
        assert not any(node.truth.msg.pose.covariance)  # the ground truth is exact
    finally:
        node.destroy_node()
    assert not any(pose_covariance(load_scenario()))  # no noise: exact


@pytest.mark.parametrize('torque, level', [(1e308, 'info'), (float('nan'), 'warn')])
def test_a_divergence_is_a_warning_only_when_bad_input_caused_it(ros, torque, level):
    """Tuning meets hundreds of diverging candidates: info; a NaN torque received: warning."""
    node = SimulatorNode(SHORT, autostart=False, namespace='/levels')
    logged = []
    logger = node.get_logger()
    logger.warning = lambda text, **_: logged.append(('warn', text))
    logger.info = lambda text, **_: logged.append(('info', text))
    try:
        node.start_episode()
        while node.running:
            node._advance(torque, torque)
    finally:
        node.destroy_node()
    assert [entry[0] for entry in logged if 'diverged' in entry[1]] == [level], logged


# --- item 11: namespaced graphs --------------------------------------------------------------

def test_a_namespaced_process_graph_has_its_own_clock_and_names_itself(tmp_path):
    from diffdrive_pid.core.episode import EpisodeRunner
    namespace = ['--ros-args', '-r', '__ns:=/robot1']
    processes = [start_node('simulator', '--no-autostart', *namespace),
                 start_node('controller', *namespace), start_node('trajectory', *namespace),
                 start_node('simulator', '--no-autostart')]  # a root graph's simulator beside
    try:
        episode = [sys.executable, '-m', 'diffdrive_pid', 'episode', '--gains',
                   *map(str, GAINS['tuned']), '--json', '--wait', '30']
        result = subprocess.run(episode + namespace, env=os.environ.copy(),
                                capture_output=True, text=True, timeout=90)
        assert result.returncode == 0, result.stderr
        core = EpisodeRunner(load_scenario()).run([GAINS['tuned']]).record(0)
        assert 'more than one graph' not in result.stderr
        assert json.loads(result.stdout)['mse'] == pytest.approx(core['mse'], rel=1e-9)
        # the root graph has only its simulator: named by its full names, in the root (the
        # wait is long enough to discover that simulator on a loaded machine)
        result = subprocess.run(episode[:-2] + ['--wait', '10'], env=os.environ.copy(),
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 2
        assert 'no /controller, /trajectory nodes found' in result.stderr, result.stderr
        result = subprocess.run(episode[:-2] + ['--wait', '3', '--ros-args', '-r',
                                                '__ns:=/robot2'],
                                env=os.environ.copy(), capture_output=True, text=True,
                                timeout=60)
        assert 'no /robot2/simulator, /robot2/controller, /robot2/trajectory nodes' in \
            result.stderr and 'service /robot2/simulator/reset' in result.stderr
        assert '-r __ns:=/robot2`' in result.stderr
    finally:
        stop(processes)
    for process in processes:
        assert 'Traceback' not in output(process)


# --- item 12: real time that runs late is scored, and says how late -------------------------

def test_one_simulator_logs_both_kinds_of_divergence(ros):
    """Log both kinds in a row on the real logger (rclpy refuses a site at two severities)."""
    node = SimulatorNode(SHORT, autostart=False, namespace='/both_levels')
    try:
        for torque in (1e308, float('nan'), 1e308):
            node.start_episode()
            while node.running:
                node._advance(torque, torque)
    finally:
        node.destroy_node()


def filled_collection(skip_error: int | None = None, skip_reference: int | None = None):
    from diffdrive_pid.records.episode_samples import EpisodeSamples
    collection = EpisodeSamples(SHORT)
    for k in range(collection.n):
        stamp = messages.stamp_ns(k, collection.dt)
        collection.add_truth(stamp, 0.0, 0.0, 0.0)
        if k != skip_reference:
            collection.add_reference(stamp, 0.0, 0.0, 0.0)
        if k != skip_error:
            collection.add_distance_error(stamp, 0.01 * k)
    for j in range(collection.n_applied):
        collection.add_torques(messages.stamp_ns(j, collection.control_dt), 0.0, 0.0)
    return collection


def end_of(collection, stale: int) -> dict:
    return {'episode': 1, 'reason': 'completed', 'sample': collection.n - 1, 't_ns': 0,
            'steps': collection.n_applied, 'stale_torques': stale, 't': 0.3,
            'max_late_s': 0.0042}


def test_a_late_real_time_episode_is_scored_with_what_it_skipped_held():
    from diffdrive_pid.records.episode_samples import late_note
    collection = filled_collection(skip_error=7, skip_reference=9)
    assert not collection.complete(end_of(collection, 0))
    assert not collection.fill_late(end_of(collection, 0))  # lockstep: a loss is a loss
    end = end_of(collection, 3)
    assert collection.fill_late(end) and collection.complete(end)
    assert collection.distance_error[7] == collection.distance_error[6] == 0.06
    assert collection.filled == {'reference': 1, 'distance_error': 1}
    record, _ = collection.record(end)
    assert not record['diverged']
    note = late_note(end, collection.filled)
    assert note.startswith('real time ran late: 3 of 30 steps held a stale torque, at worst '
                           '4.2 ms behind; 1 /tracking_error samples')


def test_a_late_episode_missing_the_plant_s_own_samples_is_still_an_error():
    collection = filled_collection()
    collection.have['truth'][5] = False
    collection.received -= 1
    assert not collection.fill_late(end_of(collection, 10))
    assert '1 on /simulator/ground_truth (first: sample 5)' in \
        collection.missing_detail(end_of(collection, 10))
