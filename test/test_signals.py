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

"""Signals at any moment of a run: 128 + n, no traceback, exit status and summary.json agree."""

import json
import os
import signal
import subprocess
import sys
import time

from diffdrive_pid.ros.mcap_ros2 import McapReader
from diffdrive_pid.tuning import stop as tuning_stop
from diffdrive_pid.tuning.stop import keep_handlers, STOP_SIGNALS, StopSignals
import pytest
import rclpy
from signal_helpers import stop_signals_at_default


def start(*args: str, ignored: tuple = ()) -> subprocess.Popen:
    with stop_signals_at_default(ignored):
        return subprocess.Popen([sys.executable, '-m', 'diffdrive_pid', *args],
                                env=os.environ.copy(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)


def finish(process: subprocess.Popen, timeout: float = 30.0) -> tuple[str, str]:
    try:
        return process.communicate(timeout=timeout)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


@pytest.mark.parametrize('delay', [0.15, 0.4, 0.8])
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_start_up_is_quiet(tmp_path, delay, signum):
    out = tmp_path / 'run'
    process = start('tuner', '--algo', 'abc', '--output', str(out))
    time.sleep(delay)  # somewhere in the imports, rclpy's start or the first iterations
    process.send_signal(signum)
    _, stderr = finish(process)
    assert 'Traceback' not in stderr and 'KeyboardInterrupt' not in stderr, stderr
    # killed by the signal before Python runs (-signum) or exited with the shell's 128 + n
    assert process.returncode in (128 + signum, -signum), stderr
    if (out / 'summary.json').exists():
        assert json.loads((out / 'summary.json').read_text())['status'] == 'interrupted'


@pytest.fixture
def probe():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('signal_probe', context=context)
    yield node
    node.destroy_node()
    rclpy.shutdown(context=context)


def wait_for_node(node, name: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while name not in node.get_node_names():
        assert time.monotonic() < deadline, f'no {name} node within {timeout:g} s'
        time.sleep(0.05)


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_graph_tuner_waits_for_the_graph(tmp_path, probe, signum):
    out = tmp_path / 'run'
    process = start('tuner', '--algo', 'abc', '--backend', 'graph', '--output', str(out))
    try:
        wait_for_node(probe, 'tuner')  # up, and waiting for a graph that never comes
    except AssertionError:
        finish(process, 1)
        raise
    process.send_signal(signum)
    stdout, stderr = finish(process)
    assert process.returncode == 128 + signum, (stdout, stderr)
    assert f'stopped by {signal.Signals(signum).name} before the search started: nothing ' \
           'written' in stderr
    assert 'Traceback' not in stderr
    assert not (out / 'summary.json').exists() and not (out / 'gains.yaml').exists()


def test_a_signal_after_the_results_changes_nothing(tmp_path):
    out = tmp_path / 'run'
    process = start('tuner', '--algo', 'ga', '--iterations', '2', '--output', str(out))
    for line in process.stdout:
        if line.startswith('results:'):
            process.send_signal(signal.SIGINT)  # the files are written, the process cleans up
            break
    stdout, stderr = finish(process)
    assert 'Traceback' not in stderr
    status = json.loads((out / 'summary.json').read_text())['status']
    assert (status, process.returncode) == ('completed', 0), stderr


def wait_for_progress(process: subprocess.Popen) -> None:
    """Read the tuner's stdout up to its first progress line: the search is running."""
    for line in process.stdout:
        if line.startswith('iteration'):
            return
    finish(process, 1)
    raise AssertionError('the tuner ended before its first progress line')


@pytest.mark.parametrize('signum', [signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1])
def test_every_stop_signal_keeps_the_best_and_finishes_the_recording(tmp_path, signum):
    out = tmp_path / 'run'
    process = start('tuner', '--algo', 'abc', '--record', '--output', str(out))
    wait_for_progress(process)
    process.send_signal(signum)
    stdout, stderr = finish(process, 60)
    assert process.returncode == 128 + signum, (stdout, stderr)
    assert 'Traceback' not in stderr
    summary = json.loads((out / 'summary.json').read_text())
    name = signal.Signals(signum).name
    assert (summary['status'], summary['message']) == ('interrupted', f'stopped by {name}')
    assert summary['evaluations'] > 0 and (out / 'gains.yaml').exists()
    reader = McapReader(out / 'run.mcap')
    assert reader.complete and reader.warning is None  # finished, footer and all
    assert f'stopped by {name}: keeping the best of' in stdout


def test_a_signal_ignored_at_the_start_stays_ignored(tmp_path):
    out = tmp_path / 'run'  # as under nohup: SIGHUP ignored, the run goes on to its end
    process = start('tuner', '--algo', 'abc', '--output', str(out), ignored=(signal.SIGHUP,))
    wait_for_progress(process)
    process.send_signal(signal.SIGHUP)
    stdout, stderr = finish(process, 120)
    assert process.returncode == 0, (stdout, stderr)
    assert json.loads((out / 'summary.json').read_text())['status'] == 'completed'


@pytest.fixture
def handlers_kept():
    saved = {number: signal.getsignal(number) for number in STOP_SIGNALS}
    ignored = set(tuning_stop._IGNORED_HERE)  # a final exit's record, as the handlers: put back
    tuning_stop._IGNORED_HERE.clear()  # as in a fresh process (a run_cli may have filled it)
    yield
    for number, handler in saved.items():
        signal.signal(number, handler)
    tuning_stop._IGNORED_HERE.clear()
    tuning_stop._IGNORED_HERE.update(ignored)


def test_stop_signals_leave_an_ignored_signal_and_retake_their_own(handlers_kept):
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as nohup leaves it
    with StopSignals(final=True) as stop:
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGUSR1) == stop._handle
    assert signal.getsignal(signal.SIGUSR1) == signal.SIG_IGN  # a final exit ignores them
    with StopSignals() as stop:  # ignored by that exit, not by our parent: taken again
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
        signal.raise_signal(signal.SIGUSR1)
        assert stop.requested and stop.reason == 'stopped by SIGUSR1'
        assert stop.exit_status == 128 + signal.SIGUSR1
    assert signal.getsignal(signal.SIGUSR1) == signal.SIG_IGN  # put back as it was


def test_keep_handlers_undoes_what_a_library_installs(handlers_kept):
    with StopSignals() as stop:
        with keep_handlers():
            signal.signal(signal.SIGTERM, lambda *_: sys.exit(15))  # what ray.init does
        signal.raise_signal(signal.SIGTERM)
        assert stop.requested and stop.exit_status == 143
