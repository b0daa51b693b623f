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

"""The ``tuner`` executable with the model backend: outputs, determinism, signals, errors."""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.gains import gains_from_parameter_file
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.tuning.runs import default_output_dir, prepare_output_dir
from in_process import run_cli
import pytest
import rclpy
from rclpy.parameter_client import AsyncParameterClient
import yaml


def tuner(*args, timeout=120):
    """Run ``python -m diffdrive_pid tuner`` to completion."""
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'tuner', *args],
                          capture_output=True, text=True, timeout=timeout, env=os.environ.copy())


def read_summary(folder: Path) -> dict:
    return json.loads((folder / 'summary.json').read_text())


def test_outputs_are_consistent(tmp_path):
    out = tmp_path / 'run'
    result = tuner('--algo', 'ga', '--trajectory', 'sine', '--iterations', '30',
                   '--output', str(out), '--seed', '4')
    assert result.returncode == 0, result.stderr
    summary = read_summary(out)
    assert summary['algorithm'] == 'ga' and summary['backend'] == 'model'
    assert summary['seed'] == 4 and summary['status'] == 'completed'
    assert summary['scenario']['trajectory']['shape'] == 'sine'
    assert len(summary['history']) == 31
    assert summary['history'][-1]['evaluations'] == summary['evaluations']
    costs = [entry['best_cost'] for entry in summary['history']]
    assert costs == sorted(costs, reverse=True)
    gains = gains_from_parameter_file(out / 'gains.yaml')
    assert gains == summary['best_gains']
    record = EpisodeRunner(load_scenario(shape='sine')).run([gains]).record(0)
    assert record == summary['metrics']
    assert summary['metrics']['mse'] == pytest.approx(summary['best_cost'], rel=1e-12)
    assert 'results:' in result.stdout and 'best gains' in result.stdout
    parameters = yaml.safe_load((out / 'gains.yaml').read_text())
    names = set(parameters['/**']['ros__parameters'])
    assert names == {'velocity', 'azimuth', 'distance_error', 'torque_limit',
                     'antiwindup_strategy', 'tracking_time_constant',
                     'derivative_filter_time_constant', 'lateral_gain', 'delay_compensation'}
    assert not [p for p in out.iterdir() if p.name.startswith('.')]  # no temporary files


def test_same_seed_same_gains_and_seed_parameter(tmp_path):
    runs = [tuner('--algo', 'abc', '--iterations', '10', '--output', str(tmp_path / name), *extra)
            for name, extra in (('a', ['--seed', '3']), ('b', ['--seed', '3']),
                                ('c', ['--ros-args', '-p', 'seed:=3']),
                                ('d', ['--seed', '5']))]
    assert all(run.returncode == 0 for run in runs), [run.stderr for run in runs]
    gains = [read_summary(tmp_path / name)['best_gains'] for name in 'abcd']
    assert gains[0] == gains[1] == gains[2]
    assert gains[3] != gains[0]
    assert read_summary(tmp_path / 'c')['seed'] == 3


@pytest.mark.parametrize('signum, status', [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_keeps_best_so_far(tmp_path, signum, status):
    out = tmp_path / 'run'
    process = subprocess.Popen(
        [sys.executable, '-m', 'diffdrive_pid', 'tuner', '--algo', 'abc', '--iterations',
         '1000000', '--output', str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=os.environ.copy(), start_new_session=True)
    try:
        for line in process.stdout:
            if 'iteration   20/' in line:
                break
        else:
            pytest.fail(f'no progress: {process.stderr.read()}')
        sent = time.monotonic()
        process.send_signal(signum)
        stdout, stderr = process.communicate(timeout=30)
        assert time.monotonic() - sent < 10.0  # 0.3-1 s quiet; the run alone would take hours
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    assert process.returncode == status, stderr
    summary = read_summary(out)
    assert summary['interrupted'] is True and summary['status'] == 'interrupted'
    assert summary['evaluations'] >= 20 * 41
    assert gains_from_parameter_file(out / 'gains.yaml') == summary['best_gains']
    assert summary['metrics']['mse'] == pytest.approx(summary['best_cost'], rel=1e-12)
    assert 'best gains' in stdout


@pytest.mark.parametrize('args, message', [
    (['--algo', 'simplex'], 'unknown algorithm'),
    (['--algo', 'abc', '--backend', 'gazebo'], 'unknown backend'),
    (['--algo', 'ga', '--population', '1'], 'population must be at least 2'),
    (['--algo', 'abc', '--population', '2'], 'colony_size must be at least 4'),
    (['--algo', 'abc', '--iterations', '-5'], 'cycles must be at least 0'),
    (['--algo', 'abc', '--trajectory', 'triangle'], 'unknown trajectory'),
    (['--algo', 'abc', '--preset', 'nope'], 'unknown preset'),
    (['--algo', 'abc', '--config', '/nonexistent.yaml'], 'no such file'),
    (['--algo', 'abc', '--ros-args', '-p', 'algo:=simplex'], 'unknown algorithm'),
    (['--algo', 'abc', '--output', '/proc/diffdrive_pid_cannot_write'], 'not writable'),
    (['--algo'], 'expected one argument'),
    (['--algo', 'abc', '--seed', '-1'], '--seed must be >= 0'),
    (['--algo', 'abc', '--seed', str(2 ** 64)], '--seed must be < 2^63, got 18446744073709551616'),
    (['--algo', 'abc', '--ros-args', '-p', 'seed:=abc'], "seed must be an integer, got 'abc'"),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    result = run_cli('tuner', *args)
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert 'Traceback' not in result.stderr


def test_gains_file_loads_into_the_controller_node(tmp_path):
    out = tmp_path / 'run'
    assert tuner('--algo', 'ga', '--iterations', '3', '--preset', 'realistic', '--output',
                 str(out)).returncode == 0
    best = read_summary(out)['best_gains']
    rclpy.init()
    controller = subprocess.Popen(
        [sys.executable, '-m', 'diffdrive_pid', 'controller', '--ros-args', '--params-file',
         str(out / 'gains.yaml')], env=os.environ.copy(), start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        node = rclpy.create_node('gains_check')
        client = AsyncParameterClient(node, 'controller')
        deadline = time.monotonic() + 30
        while not client.services_are_ready():
            assert time.monotonic() < deadline, 'the controller did not come up'
            rclpy.spin_once(node, timeout_sec=0.1)
        names = [f'{loop}.{term}' for loop in ('velocity', 'azimuth')
                 for term in ('kp', 'ki', 'kd')]
        future = client.get_parameters(names + ['distance_error', 'torque_limit',
                                                'antiwindup_strategy',
                                                'derivative_filter_time_constant'])
        while not future.done():
            assert time.monotonic() < deadline, 'no answer from the controller'
            rclpy.spin_once(node, timeout_sec=0.1)
        values = [value.double_value for value in future.result().values]
        assert values[:6] == best[:6]  # best_gains: the seven, k_lat last
        controller_values = future.result().values[6:]
        assert controller_values[0].string_value == 'along'  # the tuned controller, whole
        assert controller_values[1].double_value == 0.25
        assert controller_values[2].string_value == 'back_calculation'
        assert controller_values[3].double_value == 0.02
        node.destroy_node()
    finally:
        os.killpg(controller.pid, signal.SIGINT)
        try:
            controller.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(controller.pid, signal.SIGKILL)
            controller.wait()
        rclpy.shutdown()


def test_default_folders_never_collide(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    first = prepare_output_dir(default_output_dir('abc', 'circle', 'seed0'))
    second = default_output_dir('abc', 'circle', 'seed0')
    assert first != second and not second.exists()
    assert first.parent == second.parent == Path('runs')


def test_all_diverged_run_says_so(tmp_path):
    out = tmp_path / 'run'
    result = tuner('--algo', 'ga', '--iterations', '1', '--output', str(out))
    assert result.returncode == 0, result.stderr
    summary = read_summary(out)
    assert summary['metrics']['diverged'] is True
    assert 'every candidate diverged' in result.stdout
    assert 'WARNING: every candidate diverged' in (out / 'gains.yaml').read_text()
    assert gains_from_parameter_file(out / 'gains.yaml') == summary['best_gains']
