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
Where Ray and several graphs pay off: episodes/s against the in-process evaluation.

Run with ``.venv/bin/python bench/bench_cluster.py [--skip-graphs]``. Prints, each figure the
best of ``REPEATS`` runs:

(a) Ray's fixed costs: starting a local instance, and the round trip of a task that does
    nothing (``cluster.node_id``), per task;
(b) MuJoCo robust-style batches (``BATCH`` candidates x the first ``SCENARIOS`` training
    scenarios of ``robust_default``): in-process (``threads`` MjData per scenario) against
    Ray with 1 and with 2 workers;
(c) the core model, the same batch shape on the vectorised kernel: in-process against Ray
    with 2 workers (the kernel is so fast that Ray's task cost dominates);
(d) the graph backend over 1 and 2 graphs, each graph three processes under its own namespace
    (``GraphProblem(namespaces=...)``): episodes/s for ``GRAPH_EPISODES`` stable candidates.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 80))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='bench_cluster_log_'))

from diffdrive_pid.core.scenario_set import load_scenario_set  # noqa: E402
from diffdrive_pid.physics import runner_factory  # noqa: E402
from diffdrive_pid.tuning.cluster import node_id, RayCluster, RayEvaluator  # noqa: E402
from diffdrive_pid.tuning.problem import TrackingProblem  # noqa: E402
from diffdrive_pid.tuning.robust import RobustProblem  # noqa: E402
import numpy as np  # noqa: E402

BATCH = 8
SCENARIOS = 4
REPEATS = 2
TRIVIAL_TASKS = 200
GRAPH_EPISODES = 8
ROBUST_GAINS = np.array([5.506, 2.259, 0.698, 1.852, 5.854, 0.154])


def best_time(function) -> float:
    """Return the shortest wall time of ``REPEATS`` calls."""
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def candidates(n: int) -> np.ndarray:
    """Return ``n`` gain vectors within +-20 % of the robust-tuned ones (no divergence)."""
    rng = np.random.default_rng(0)
    return ROBUST_GAINS * (1.0 + 0.2 * rng.uniform(-1.0, 1.0, (n, 6)))


def ray_section(scenarios, batch) -> None:
    """Print (a) to (c)."""
    episodes = len(batch) * len(scenarios)
    local = RobustProblem([TrackingProblem(s, runner=runner_factory('mujoco')(s))
                           for s in scenarios], [str(i) for i in range(len(scenarios))])
    local.cost_matrix(batch[:2])
    seconds = best_time(lambda: local.cost_matrix(batch))
    print(f'(b) MuJoCo, in process ({os.cpu_count()} threads per scenario): '
          f'{episodes / seconds:.1f} episodes/s ({episodes} episodes in {seconds:.2f} s)')
    expected = local.cost_matrix(batch)
    for workers in (1, 2):
        start = time.perf_counter()
        cluster = RayCluster(num_cpus=workers)
        started = time.perf_counter() - start
        try:
            if workers == 1:
                cluster.run_tasks([()] * 4, function=node_id)
                seconds = best_time(lambda: cluster.run_tasks([()] * TRIVIAL_TASKS,
                                                              function=node_id))
                print(f'(a) Ray: local instance up in {started:.1f} s; an empty task round '
                      f'trip {seconds / TRIVIAL_TASKS * 1e3:.2f} ms ({TRIVIAL_TASKS} tasks)')
            evaluator = RayEvaluator(cluster, scenarios, 'mujoco')
            evaluator.cost_matrix(batch[:2])  # workers build their plants
            seconds = best_time(lambda: evaluator.cost_matrix(batch))
            same = np.array_equal(evaluator.cost_matrix(batch), expected)
            print(f'(b) MuJoCo on Ray, {workers} worker{"s" if workers > 1 else ""}: '
                  f'{episodes / seconds:.1f} episodes/s (same costs: {same})')
            if workers == 2:
                core = RobustProblem.for_set(load_scenario_set('robust_default'))
                big = candidates(64)
                core.cost_matrix(big)
                lanes = len(big) * len(core.problems)
                local_s = best_time(lambda: core.cost_matrix(big))
                remote = RayEvaluator(cluster, [p.scenario for p in core.problems], 'model',
                                      vectorised=True)
                remote.cost_matrix(big)
                ray_s = best_time(lambda: remote.cost_matrix(big))
                print(f'(c) core model, {len(big)} x {len(core.problems)}: in process '
                      f'{lanes / local_s:,.0f} episodes/s, on Ray (2 workers) '
                      f'{lanes / ray_s:,.0f} episodes/s')
        finally:
            cluster.close()


def graph_section() -> None:
    """Print (d)."""
    import signal
    import subprocess
    import sys
    import rclpy
    from diffdrive_pid.core.scenario import load_scenario
    from diffdrive_pid.ros.graph_problem import GraphProblem
    processes = []
    for namespace in ('/bench1', '/bench2'):
        remap = ['--ros-args', '-r', f'__ns:={namespace}', '-r', f'/clock:={namespace}/clock']
        for name, extra in (('simulator', ['--no-autostart']), ('controller', []),
                            ('trajectory', [])):
            processes.append(subprocess.Popen(
                [sys.executable, '-m', 'diffdrive_pid', name, *extra, *remap],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
    rclpy.init()
    node = rclpy.create_node('bench_cluster')
    try:
        batch = candidates(GRAPH_EPISODES)
        rates = {}
        for namespaces in (['/bench1'], ['/bench1', '/bench2']):
            problem = GraphProblem(node, load_scenario(), namespaces=namespaces)
            # new client nodes on running graphs: let the simulators' side of discovery
            # catch up before the first episode (the client sees their publishers first)
            time.sleep(2.0)
            try:
                problem.evaluate(batch[:len(namespaces)])
                seconds = best_time(lambda: problem.evaluate(batch))
            finally:
                problem.close()
            rates[len(namespaces)] = GRAPH_EPISODES / seconds
            print(f'(d) graph backend, {len(namespaces)} graph{"s" if len(namespaces) > 1 else ""}'
                  f' (3 processes each): {rates[len(namespaces)]:.2f} episodes/s')
        print(f'    2 graphs / 1 graph: {rates[2] / rates[1]:.2f}x')
    finally:
        node.destroy_node()
        rclpy.shutdown()
        for process in processes:
            os.killpg(process.pid, signal.SIGINT)
        for process in processes:
            process.wait(timeout=10)


def main() -> None:
    """Parse the options and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--skip-graphs', action='store_true', help='skip (d)')
    parser.add_argument('--only-graphs', action='store_true', help='only (d)')
    args = parser.parse_args()
    print(f'machine: {os.cpu_count()} CPUs')
    if not args.only_graphs:
        ray_section(load_scenario_set('robust_default').training[:SCENARIOS],
                    candidates(BATCH))
    if not args.skip_graphs:
        graph_section()


if __name__ == '__main__':
    main()
