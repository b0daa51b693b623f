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

"""The ``episode`` executable and the node executables, as real processes."""

import json
import os
import signal
import subprocess
import sys
import time

from diffdrive_pid.cli.evaluate import format_margins_table
from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.ros import messages
from diffdrive_pid.tuning.margins import loop_margins, margins_record
from graph_helpers import assert_same_metrics, GAINS, start_node, stop
from in_process import run_cli
import pytest
import rclpy
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger


def run(*args, timeout=30):
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], env=os.environ.copy(),
                          capture_output=True, text=True, timeout=timeout)


def gains_args(name):
    return ['--gains'] + [str(g) for g in GAINS[name]]


@pytest.mark.parametrize('args, message', [
    (['episode', '--gains', '1', '2', '3'], 'expected 6 gains'),
    (['episode', '--paper-gains', 'ga', '--preset', 'nope'], "unknown preset 'nope'"),
    (['episode', '--paper-gains', 'ga', '--timeout', '0'], '--timeout must be > 0'),
    (['simulator', '--trajectory', 'triangle'], "unknown trajectory 'triangle'"),
    (['simulator', '--ros-args', '-p', 'sampling.dt:=-0.01'], 'sampling.dt must be > 0'),
    (['controller', '--ros-args', '-p', 'velocity.kp:=-3.0'], 'velocity.kp must be >= 0'),
    (['controller', '--ros-args', '-p', 'lateral_gain:=-1.0'], 'lateral_gain must be >= 0'),
    (['controller', '--ros-args', '-p', 'delay_compensation:=predict'],
     'controller.delay_compensation must be one of none, reference_time'),
    (['controller', '--gains', '1', '2', '3', '4', '5'], '--gains: expected 6 gains'),
    (['controller', '--gains', '1', '2', '3', '4', '5', '6', 'nan'], 'k_lat must be finite'),
    (['simulator', '--ros-args', '-p', 'mode:=fast'], 'mode must be one of'),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    result = run_cli(*args)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert 'Traceback' not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr


FIRST_LINES = {  # each prefix once: the node's own name only when it is not the program's
    ('tuner', '--algo', 'abc', '--ros-args', '-p', 'seed:=abc'):
        "diffdrive_pid tuner: error: seed must be an integer, got 'abc'",
    ('controller', '--ros-args', '-p', 'velocity.kp:=-1.0'):
        'diffdrive_pid controller: error: velocity.kp must be >= 0, got -1.0',
    ('controller', '--ros-args', '-r', '__node:=left', '-p', 'velocity.kp:=-1.0'):
        'diffdrive_pid controller: error: left: velocity.kp must be >= 0, got -1.0',
    ('simulator', '--ros-args', '-p', 'sensing.delay_samples:=-1'):
        'diffdrive_pid simulator: error: sensing.delay_samples must be an integer from 0 to '
        '2147483648, got -1',
    ('episode', '--paper-gains', 'ga', '--timeout', '-1'):
        'diffdrive_pid episode: error: --timeout must be > 0, got -1.0',
}


def test_error_lines_name_the_program_and_error_once():
    processes = {args: subprocess.Popen(
        [sys.executable, '-m', 'diffdrive_pid', *args], env=os.environ.copy(),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
        for args in FIRST_LINES}
    try:
        for args, line in FIRST_LINES.items():
            _, stderr = processes[args].communicate(timeout=60)
            assert processes[args].returncode == 2, stderr
            assert stderr.splitlines() == [line], args
    finally:
        stop(list(processes.values()), signal.SIGKILL)


def test_a_repeated_prefix_is_printed_once(monkeypatch, capsys):
    from diffdrive_pid.cli.common import print_error, print_warning
    monkeypatch.setattr(sys, 'argv', ['diffdrive_pid tuner'])
    print_error('error: tuner: error: the message: with colons')
    print_warning('tuner: warning: careful')
    print_error('controller: not this program')
    assert capsys.readouterr().err.splitlines() == [
        'diffdrive_pid tuner: error: the message: with colons',
        'diffdrive_pid tuner: warning: careful',
        'diffdrive_pid tuner: error: controller: not this program']


@pytest.fixture(scope='module')
def ros():
    rclpy.init()
    node = rclpy.create_node('cli_test_probe')
    yield node
    node.destroy_node()
    rclpy.shutdown()


def spin_until(node, done, timeout):
    from diffdrive_pid.ros.node_support import make_executor
    executor = make_executor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        return done()
    finally:
        executor.remove_node(node)
        executor.shutdown()


@pytest.fixture(scope='module')
def controller_and_trajectory(ros):
    processes = [start_node('controller'), start_node('trajectory')]
    reset = ros.create_client(Trigger, messages.CONTROLLER_RESET)
    try:
        assert spin_until(ros, lambda: reset.service_is_ready()
                          and ros.count_publishers(messages.REFERENCE_TOPIC) > 0, 30)
        yield processes
    finally:
        ros.destroy_client(reset)
        stop(processes, signal.SIGKILL)


def test_episode_without_a_simulator_names_it_and_gives_up(controller_and_trajectory):
    """It waits its START_TIMEOUT (10 s) and stops; how long that is: bench/bench_startup.py."""
    result = run('episode', *gains_args('tuned'), timeout=120)  # not a timing check: no hang
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert 'no /simulator node found' in lines[0]
    assert 'controller' not in lines[0].split('(')[0]


def test_episode_on_processes_then_the_simulator_is_killed(controller_and_trajectory, ros,
                                                           tmp_path):
    simulator = start_node('simulator', '--no-autostart')
    try:
        # A scenario given on the command line is pushed to the graph...
        result = run('episode', '--paper-gains', 'abc', '--trajectory', 'sine', '--json',
                     '--wait', '20')
        assert result.returncode == 0, result.stderr
        sine = load_scenario('default', None, 'sine')
        record = json.loads(result.stdout)
        assert_same_metrics(record, EpisodeRunner(sine).run([GAINS['abc']]).record(0))
        # evaluate's margins, from the same function (JSON turns a tuple into a list)
        assert record['margins'] == json.loads(json.dumps(
            margins_record(loop_margins(sine, GAINS['abc']))))
        # ... and without one the graph's scenario (now sine) is used; the tables as evaluate's.
        result = run('episode', *gains_args('tuned'))
        assert result.returncode == 0, result.stderr
        core = EpisodeRunner(sine).run([GAINS['tuned']]).record(0)
        assert result.stdout.startswith('sine, distance_error=along, 501 samples of 0.01 s')
        assert f'{core["mse"]:.4e}' in result.stdout
        margins = format_margins_table(margins_record(loop_margins(sine, GAINS['tuned'])))
        assert result.stdout.rstrip('\n').endswith(margins) and 'velocity' in margins
        # seven gains: the seventh is the controller's lateral_gain for that episode only
        seven = GAINS['modest'] + [3.0]
        result = run('episode', '--gains', *map(str, seven), '--json')
        assert result.returncode == 0, result.stderr
        record = json.loads(result.stdout)
        assert {'cross_track_rms', 'cross_track_max', 'outcome'} <= set(record)
        # lockstep: no stale torque, no real-time lag, the episode lockstep runs
        assert (record['stale_torques'], record['max_late_s'], record['degraded']) == \
            (0, None, False)
        assert_same_metrics(record, EpisodeRunner(sine).run([seven]).record(0))
        result = run('episode', *gains_args('modest'), '--json')  # k_lat put back: 0
        assert result.returncode == 0, result.stderr
        assert_same_metrics(json.loads(result.stdout),
                            EpisodeRunner(sine).run([GAINS['modest']]).record(0))

        config = tmp_path / 'long.yaml'
        config.write_text('trajectory: {t_end: 120.0}\n')
        stamps = []
        subscription = ros.create_subscription(
            Float64MultiArray, messages.ERROR_TOPIC,
            lambda m: stamps.append(messages.read_labelled_array(m, messages.ERROR_LABELS)[0]),
            messages.STREAM_QOS)
        episode = subprocess.Popen(
            [sys.executable, '-m', 'diffdrive_pid', 'episode', *gains_args('tuned'),
             '--config', str(config)], env=os.environ.copy(), start_new_session=True,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert spin_until(ros, lambda: stamps and stamps[-1] > 200_000_000, 30)
            os.killpg(simulator.pid, signal.SIGKILL)
            # it gives up on the stall (5 s without a sample), not at the episode's end 120 s
            # on: within communicate's 30 s (a 15 s bound failed at 15.7 s in a fresh-clone CI)
            _, stderr = episode.communicate(timeout=30)
            assert episode.returncode == 1, stderr
            assert 'simulator' in stderr.strip().splitlines()[-1]
            assert 'no new sample' in stderr
        finally:
            ros.destroy_subscription(subscription)
            stop([episode], signal.SIGKILL)
    finally:
        stop([simulator], signal.SIGKILL)
