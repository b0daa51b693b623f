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
``tuner --backend graph`` as real processes: parity with the model backend and graph faults.

The node graph runs in the tuner (``--graph inprocess``) or as three other processes; the
tests check the same gains as ``--backend model``, the core's metrics, a missing node named
at start, a killed simulator ending the run with status 1, and SIGINT ending it with 130.
"""

import contextlib
import json
import os
from pathlib import Path
import queue
import signal
import subprocess
import sys
import threading
import time

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.gains import gains_from_parameter_file
from diffdrive_pid.core.metrics import DIVERGED_COST, record_cost
from diffdrive_pid.core.scenario import config_dir, load_scenario
from graph_helpers import assert_same_metrics, stop
import pytest
import yaml

NODES = ('simulator', 'controller', 'trajectory')
FIRST_PROGRESS = 'iteration    0/'  # the line printed after the initial population


class TunerProcess:
    """A ``python -m diffdrive_pid tuner`` process whose output threads collect (never block)."""

    def __init__(self, *args: str, env: dict | None = None) -> None:
        self.args = args
        self.process = subprocess.Popen(
            [sys.executable, '-m', 'diffdrive_pid', 'tuner', *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env=env if env is not None else os.environ.copy(), start_new_session=True)
        self.lines: queue.Queue = queue.Queue()
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self.threads = [threading.Thread(target=self._read, args=(stream, store), daemon=True)
                        for stream, store in ((self.process.stdout, self.stdout),
                                              (self.process.stderr, self.stderr))]
        for thread in self.threads:
            thread.start()

    def _read(self, stream, store: list) -> None:
        for line in stream:
            store.append(line)
            if store is self.stdout:
                self.lines.put(line)

    def output(self) -> str:
        """Return what the process printed so far (for failure messages)."""
        return ''.join(self.stdout) + '--- stderr ---\n' + ''.join(self.stderr)

    def wait_for_line(self, text: str, timeout: float = 30.0) -> str:
        """Return the first stdout line holding ``text``; fail after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or (self.process.poll() is not None and self.lines.empty()):
                pytest.fail(f'no line with {text!r} within {timeout:g} s:\n{self.output()}')
            try:
                line = self.lines.get(timeout=min(remaining, 0.1))
            except queue.Empty:
                continue
            if text in line:
                return line

    def wait(self, timeout: float) -> int:
        """Wait for the exit (failing after ``timeout`` s) and the end of its output."""
        try:
            status = self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail(f'tuner {" ".join(self.args)} still running after {timeout:g} s:\n'
                        f'{self.output()}')
        for thread in self.threads:
            thread.join(timeout=5)
        return status

    def signal(self, signum: int) -> None:
        """Send ``signum`` to the tuner process itself."""
        self.process.send_signal(signum)

    def kill(self) -> None:
        """SIGKILL the process group if it is still running."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()

    def __enter__(self) -> 'TunerProcess':
        return self

    def __exit__(self, *exc_info) -> None:
        self.kill()


def run_tuners(*arg_lists, timeout: float = 120.0) -> list[TunerProcess]:
    """Run tuners side by side to completion; each must exit 0."""
    tuners = []
    try:
        tuners = [TunerProcess(*args) for args in arg_lists]
        for tuner in tuners:
            assert tuner.wait(timeout) == 0, tuner.output()
    finally:
        for tuner in tuners:
            tuner.kill()
    return tuners


def read_summary(folder: Path) -> dict:
    """Return the run's ``summary.json``."""
    return json.loads((folder / 'summary.json').read_text())


def rate(summary: dict) -> float:
    """Return the run's evaluations per wall second."""
    return summary['evaluations'] / summary['wall_time_s']


def write_narrow_abc(folder: Path) -> Path:
    """
    Write and return an ABC settings file with every gain in [0, 10].

    Most random candidates of the paper's range [0, 200] diverge within a few samples; in this
    range most are stable, so their full-length episodes and real MSEs are compared.
    """
    settings = yaml.safe_load((config_dir() / 'abc.yaml').read_text())
    settings['upper'] = 10.0
    path = folder / 'abc_narrow.yaml'
    path.write_text(yaml.safe_dump(settings))
    return path


@pytest.fixture(scope='module')
def narrow_abc(tmp_path_factory) -> Path:
    """Return the ABC settings file of ``write_narrow_abc``."""
    return write_narrow_abc(tmp_path_factory.mktemp('settings'))


def other_domain(offset: int) -> dict:
    """Return ``os.environ`` with another ``ROS_DOMAIN_ID``: a graph no other test sees."""
    env = os.environ.copy()
    env['ROS_DOMAIN_ID'] = str((int(os.environ['ROS_DOMAIN_ID']) + offset) % 100 + 1)
    return env


def start_logged_node(name: str, log: Path, env: dict | None = None) -> subprocess.Popen:
    """Start ``python -m diffdrive_pid NAME`` in its own group, logging into a file."""
    with open(log, 'w') as stream:  # a file never fills up and blocks the node as a pipe can
        return subprocess.Popen([sys.executable, '-m', 'diffdrive_pid', name],
                                env=env if env is not None else os.environ.copy(),
                                start_new_session=True, stdout=stream,
                                stderr=subprocess.STDOUT)


@contextlib.contextmanager
def node_processes(folder: Path, env: dict | None = None):
    """Run the simulator, controller and trajectory as three processes; stop them after."""
    processes = {}
    try:
        for name in NODES:
            processes[name] = start_logged_node(name, folder / f'{name}.log', env)
        yield processes
    finally:
        stop(processes.values(), signal.SIGINT)


@pytest.mark.parametrize('case, args', [
    ('abc', ['--algo', 'abc', '--iterations', '2']),  # the paper's range: all candidates diverge
    ('abc-narrow', ['--algo', 'abc', '--iterations', '2', '--population', '10']),
    ('ga', ['--algo', 'ga', '--iterations', '2', '--population', '6']),
    ('ga-sine', ['--algo', 'ga', '--iterations', '2', '--population', '6',
                 '--trajectory', 'sine']),
])
def test_same_seed_same_gains_on_both_backends(tmp_path, narrow_abc, case, args):
    if case == 'abc-narrow':
        args = args + ['--algo-config', str(narrow_abc)]
    args = args + ['--seed', '0', '--quiet']
    run_tuners(args + ['--backend', 'graph', '--graph', 'inprocess', '--output',
                       str(tmp_path / 'graph')],
               args + ['--backend', 'model', '--output', str(tmp_path / 'model')])
    graph, model = read_summary(tmp_path / 'graph'), read_summary(tmp_path / 'model')
    print(f'{case}: graph backend in process {rate(graph):.1f} evaluations/s, '
          f'{graph["graph_samples_per_second"]:.0f} samples/s')
    assert graph['backend'] == 'graph' and model['backend'] == 'model'
    assert graph['status'] == model['status'] == 'completed'
    assert graph['best_gains'] == model['best_gains']
    assert graph['evaluations'] == model['evaluations']
    assert len(graph['history']) == len(model['history']) == 3
    for on_graph, on_model in zip(graph['history'], model['history']):
        assert on_graph['iteration'] == on_model['iteration']
        assert on_graph['evaluations'] == on_model['evaluations']
        if on_model['best_cost'] >= DIVERGED_COST:
            assert on_graph['best_cost'] == on_model['best_cost']
        else:
            assert on_graph['best_cost'] == pytest.approx(on_model['best_cost'], rel=1e-9)
    assert_same_metrics(graph['metrics'], model['metrics'])
    stable = model['history'][-1]['best_cost'] < DIVERGED_COST
    assert stable == (case != 'abc')  # the other cases do compare real MSEs
    assert gains_from_parameter_file(tmp_path / 'graph' / 'gains.yaml') == graph['best_gains']


def test_graph_backend_on_node_processes(tmp_path, narrow_abc):
    out = tmp_path / 'run'
    args = ['--algo', 'abc', '--iterations', '1', '--population', '4', '--algo-config',
            str(narrow_abc), '--quiet']
    with node_processes(tmp_path) as processes:
        graph, model = run_tuners(args + ['--backend', 'graph', '--output', str(out)],
                                  args + ['--output', str(tmp_path / 'model')], timeout=60)
        assert all(process.poll() is None for process in processes.values())
    summary = read_summary(out)
    print(f'graph backend on three processes: {rate(summary):.2f} evaluations/s, '
          f'{summary["graph_samples_per_second"]:.0f} samples/s')
    assert summary['backend'] == 'graph' and summary['status'] == 'completed'
    assert summary['evaluations'] >= 6
    assert summary['graph_samples_per_second'] > 0
    assert summary['best_gains'] == read_summary(tmp_path / 'model')['best_gains']
    core = EpisodeRunner(load_scenario()).run([summary['best_gains']]).record(0)
    assert not core['diverged']
    assert_same_metrics(summary['metrics'], core)
    assert summary['best_cost'] == pytest.approx(core['mse'], rel=1e-9)


def test_missing_graph_is_named_and_exits_2(tmp_path):
    started = time.monotonic()  # in a domain of its own: no node of another test is found
    with TunerProcess('--algo', 'abc', '--backend', 'graph', '--output', str(tmp_path / 'out'),
                      env=other_domain(50)) as tuner:
        status = tuner.wait(timeout=20)
    elapsed = time.monotonic() - started
    assert status == 2, tuner.output()
    assert elapsed < 15.0
    lines = ''.join(tuner.stderr).strip().splitlines()
    assert len(lines) == 1, tuner.output()
    assert ('tuner: error: --backend graph: no /simulator, /controller, /trajectory nodes found '
            'within 10 s') in lines[0], lines[0]
    assert 'service /simulator/reset' in lines[0] and 'topic /reference' in lines[0]
    assert 'python -m diffdrive_pid <node>' in lines[0]


def test_sigint_on_the_inprocess_graph_keeps_the_best(tmp_path):
    out = tmp_path / 'run'
    with TunerProcess('--algo', 'abc', '--iterations', '1000000', '--backend', 'graph',
                      '--graph', 'inprocess', '--output', str(out)) as tuner:
        tuner.wait_for_line('iteration   10/')
        sent = time.monotonic()
        tuner.signal(signal.SIGINT)
        status = tuner.wait(timeout=20)
        elapsed = time.monotonic() - sent
    print(f'SIGINT to exit: {elapsed:.2f} s')
    assert status == 130, tuner.output()
    assert elapsed < 10.0  # 0.3-0.9 s quiet, 2-3.4 s at load 5 (2 cores): prompt, not the run
    summary = read_summary(out)
    assert summary['interrupted'] is True and summary['status'] == 'interrupted'
    assert summary['message'] == 'stopped by SIGINT'
    assert summary['evaluations'] >= 20 + 10 * 40
    assert gains_from_parameter_file(out / 'gains.yaml') == summary['best_gains']
    core = EpisodeRunner(load_scenario()).run([summary['best_gains']]).record(0)
    assert_same_metrics(summary['metrics'], core)
    t_end = summary['scenario']['trajectory']['t_end']
    assert record_cost(summary['metrics'], t_end) == summary['best_cost']
    assert 'stopped by SIGINT: keeping the best of' in ''.join(tuner.stdout)


def test_killed_simulator_fails_the_run_with_the_best_so_far(tmp_path):
    # In a domain of its own: the killed simulator may stay in the discovery data a while.
    out, env = tmp_path / 'run', other_domain(25)
    with node_processes(tmp_path, env) as processes, \
            TunerProcess('--algo', 'abc', '--iterations', '1000000', '--backend', 'graph',
                         '--output', str(out), env=env) as tuner:
        tuner.wait_for_line(FIRST_PROGRESS, timeout=40)
        os.killpg(processes['simulator'].pid, signal.SIGKILL)
        killed = time.monotonic()
        status = tuner.wait(timeout=30)
        elapsed = time.monotonic() - killed
    print(f'simulator SIGKILL to tuner exit: {elapsed:.2f} s')
    assert status == 1, tuner.output()
    assert elapsed < 20.0
    summary = read_summary(out)
    assert summary['status'] == 'failed' and summary['interrupted'] is False
    assert 'simulator' in summary['message'], summary['message']
    assert summary['metrics'] is None
    assert summary['evaluations'] >= 20 and summary['best_gains'] is not None
    assert len(summary['best_gains']) == 7  # the six and the scenario's k_lat
    assert gains_from_parameter_file(out / 'gains.yaml') == summary['best_gains']
    stderr = ''.join(tuner.stderr)
    assert f'tuner: error: {summary["message"]}' in stderr, stderr
    assert 'Traceback' not in stderr, stderr
