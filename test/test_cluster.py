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

"""Ray: batches as tasks on a local instance give the results of the run without Ray."""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys

from diffdrive_pid.core.scenario_set import load_scenario_set
from diffdrive_pid.physics import episode_runner
from diffdrive_pid.tuning.cluster import RayCluster, RayEvaluator
from diffdrive_pid.tuning.robust import RobustProblem
import numpy as np
import pytest


@pytest.fixture(scope='module')
def cluster():
    cluster = RayCluster(num_cpus=2)
    yield cluster
    cluster.close()


@pytest.fixture(scope='module')
def ray_address(cluster) -> str:
    """Return the address of the module's local Ray instance, for executables to join."""
    return cluster.ray.get_runtime_context().gcs_address


FAULT_ENV = 'DIFFDRIVE_PID_TEST_RAY_FAULT'  # read by fault_injection/sitecustomize.py


def with_faults(fault: str) -> dict:
    """Return the environment additions that make Ray tasks die (``fault_injection``)."""
    folder = str(Path(__file__).resolve().parent / 'fault_injection')
    path = os.pathsep.join(filter(None, [folder, os.environ.get('PYTHONPATH')]))
    return {FAULT_ENV: fault, 'PYTHONPATH': path}


def tune(tmp_path, name, *argv, env=None):
    output = tmp_path / name
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'tuner', '--quiet',
                             '--output', str(output), *argv], capture_output=True, text=True,
                            timeout=600, env=dict(os.environ, **(env or {})))
    summary = None
    if (output / 'summary.json').exists():
        summary = json.loads((output / 'summary.json').read_text())
    return result, summary


def test_robust_cost_matrices_are_the_local_ones_bit_for_bit(cluster):
    scenario_set = load_scenario_set('robust_default')
    candidates = np.random.default_rng(3).uniform(0.0, 10.0, (70, 6))
    local = RobustProblem.for_set(scenario_set).cost_matrix(candidates)  # vectorised kernel
    remote = RayEvaluator(cluster, scenario_set.training, vectorised=True).cost_matrix(
        candidates)
    np.testing.assert_array_equal(remote, local)
    plain = RayEvaluator(cluster, scenario_set.training, vectorised=False, chunk=16)
    expected = np.column_stack([p.evaluate(candidates)
                                for p in RobustProblem.for_set(scenario_set).problems])
    np.testing.assert_array_equal(plain.cost_matrix(candidates), expected)
    assert plain.tasks == 16 * 5  # 16 scenarios x 5 chunks of at most 16 candidates


def test_mujoco_batches_and_records_are_the_local_ones(cluster):
    scenarios = load_scenario_set('robust_default').training[:2]
    candidates = np.array([[5.506, 2.259, 0.698, 1.852, 5.854, 0.154],
                           [3.0, 0.3, 0.3, 2.0, 0.1, 0.1], [4.0, 1.0, 0.5, 2.0, 3.0, 0.1]])
    evaluator = RayEvaluator(cluster, scenarios, 'mujoco')
    local = np.column_stack([episode_runner(s, 'mujoco', threads=1).run(candidates).cost
                             for s in scenarios])
    np.testing.assert_array_equal(evaluator.cost_matrix(candidates), local)
    records = evaluator.records(candidates[0])
    assert records == [episode_runner(s, 'mujoco', threads=1).run(candidates[:1]).record(0)
                       for s in scenarios]
    batch = evaluator.runner(1).run(candidates)
    np.testing.assert_array_equal(batch.cost, local[:, 1])


def test_tuner_on_ray_finds_the_gains_of_the_tuner_without_it(tmp_path, ray_address):
    argv = ['--algo', 'abc', '--iterations', '5']
    _, alone = tune(tmp_path, 'alone', *argv)
    # it joins the module's Ray instance (--ray-address); the tests below start their own
    result, on_ray = tune(tmp_path, 'ray', *argv, '--cluster', 'ray', '--ray-address',
                          ray_address)
    assert result.returncode == 0, result.stderr
    assert on_ray['best_gains'] == alone['best_gains']
    assert on_ray['best_cost'] == alone['best_cost']
    assert on_ray['cluster']['kind'] == 'ray' and on_ray['cluster']['tasks'] > 0
    assert on_ray['cluster']['address'] == ray_address
    assert alone['cluster'] is None


def test_mujoco_set_tuning_on_ray_equals_it_without_and_survives_a_dead_worker(tmp_path):
    argv = ['--algo', 'random', '--evaluations', '6', '--scenarios', 'two_paths',
            '--plant', 'mujoco']
    _, alone = tune(tmp_path, 'alone', *argv)
    marker = tmp_path / 'worker_died'
    result, on_ray = tune(tmp_path, 'ray', *argv, '--cluster', 'ray',
                          env=with_faults(str(marker)))
    assert result.returncode == 0, result.stderr
    assert marker.exists()  # one worker was killed mid-task, and Ray ran the task again
    assert on_ray['best_gains'] == alone['best_gains']
    assert on_ray['training'] == alone['training']


def test_a_task_that_keeps_dying_stops_the_run_with_one_line_and_its_outputs(tmp_path):
    result, summary = tune(tmp_path, 'ray', '--algo', 'random', '--evaluations', '4',
                           '--cluster', 'ray', env=with_faults('always'))
    assert result.returncode == 1
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines[-1].startswith('diffdrive_pid tuner: error:') and 'Ray task failed' in \
        lines[-1], result.stderr
    assert 'Traceback' not in result.stderr
    assert summary['status'] == 'failed' and 'Ray task failed' in summary['message']
    assert not (tmp_path / 'ray' / 'gains.yaml').exists()  # nothing was scored


@pytest.mark.parametrize('argv, message', [
    (['--cluster', 'dask'], "unknown cluster 'dask'"),
    (['--ray-address', 'auto'], '--ray-address needs --cluster ray'),
    (['--cluster', 'ray', '--backend', 'graph'], '--cluster ray needs --backend model'),
    (['--cluster', 'ray', '--ray-address', '127.0.0.1:1'], 'no Ray cluster answers there'),
])
def test_bad_cluster_options_are_one_line_and_exit_2(tmp_path, argv, message):
    # a process each: the module's Ray instance would answer for an in-process tuner
    result, summary = tune(tmp_path, 'out', '--algo', 'abc', *argv)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert summary is None


def test_evaluate_a_set_on_ray_prints_the_local_records(ray_address):
    gains = ['5.506', '2.259', '0.698', '1.852', '5.854', '0.154']
    command = [sys.executable, '-m', 'diffdrive_pid', 'evaluate', '--gains', *gains,
               '--scenarios', 'two_paths', '--json']
    local = subprocess.run(command, capture_output=True, text=True, timeout=300)
    on_ray = subprocess.run(command + ['--cluster', 'ray', '--ray-address', ray_address],
                            capture_output=True, text=True, timeout=300)
    assert on_ray.returncode == 0, on_ray.stderr
    assert json.loads(on_ray.stdout) == json.loads(local.stdout)


@pytest.mark.parametrize('signum, group', [(signal.SIGINT, True), (signal.SIGTERM, False),
                                           (signal.SIGTERM, True)],
                         ids=['SIGINT-group', 'SIGTERM-process', 'SIGTERM-group'])
def test_a_signal_during_a_ray_run_keeps_the_best_result_and_exits_128_plus_n(tmp_path, signum,
                                                                              group):
    # ray.init sets SIGTERM's handler to sys.exit(15): the tuner puts its own back. To the
    # group, SIGTERM also ends Ray's local processes (they block SIGINT only): the stopped
    # run's last records are then scored in the tuner, not on the dying cluster.
    output = tmp_path / 'stopped'
    process = subprocess.Popen([sys.executable, '-m', 'diffdrive_pid', 'tuner', '--algo', 'abc',
                                '--cluster', 'ray', '--output', str(output)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    try:
        for line in process.stdout:  # the first progress line: tasks are running
            if line.startswith('iteration'):
                break
        (os.killpg if group else os.kill)(process.pid, signum)
        _, stderr = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    assert process.returncode == 128 + signum, stderr
    assert 'Traceback' not in stderr and 'SIGTERM received' not in stderr
    summary = json.loads((output / 'summary.json').read_text())
    assert summary['status'] == 'interrupted' and summary['evaluations'] > 0
    assert summary['message'] == f'stopped by {signal.Signals(signum).name}'
    assert (output / 'gains.yaml').exists()
