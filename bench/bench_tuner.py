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
Benchmark: the tuner from process start to ``gains.yaml`` written (goal: < 3 s, model backend).

    .venv/bin/python bench/bench_tuner.py [--repeat N] [--graph-iterations N]

Runs ``python -m diffdrive_pid tuner --algo abc`` (the paper's budget) as a fresh process
N times and prints the wall time of each, import and numba cache loading included; the first
run after an install or a code change also pays numba's compilation (reported separately
by running once with an empty ``NUMBA_CACHE_DIR``). With ``--graph-iterations N`` it also runs
the graph backend (``--graph inprocess``) for N iterations and prints its evaluations per
second beside the node graph's lockstep rate.
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

GOAL_SECONDS = 3.0


def run_tuner(output: Path, env: dict, *extra: str) -> float:
    """Run the tuner to completion; return the wall seconds until gains.yaml existed."""
    start = time.perf_counter()
    subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'tuner', '--algo', 'abc', '--quiet',
                    '--output', str(output), *extra], check=True, env=env,
                   stdout=subprocess.DEVNULL)
    elapsed = time.perf_counter() - start
    if not (output / 'gains.yaml').is_file():
        raise SystemExit('bench_tuner: the tuner wrote no gains.yaml')
    return elapsed


def main() -> int:
    """Print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--graph-iterations', type=int, default=0)
    args = parser.parse_args()
    env = os.environ.copy()
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        cold_env = dict(env, NUMBA_CACHE_DIR=str(folder / 'empty-numba-cache'))
        cold = run_tuner(folder / 'cold', cold_env)
        print(f'cold numba cache (compiles the kernels): {cold:.2f} s')
        warm = [run_tuner(folder / f'warm{i}', env) for i in range(args.repeat)]
        summary = json.loads((folder / 'warm0' / 'summary.json').read_text())
        print(f'warm, process start to gains.yaml: {", ".join(f"{t:.2f}" for t in warm)} s '
              f'(best {min(warm):.2f} s) for {summary["evaluations"]} evaluations; '
              f'the optimizer itself took {summary["wall_time_s"]:.2f} s')
        print(f'goal < {GOAL_SECONDS:.0f} s: {"PASS" if min(warm) < GOAL_SECONDS else "FAIL"}')
        if args.graph_iterations:
            graph = folder / 'graph'
            seconds = run_tuner(graph, env, '--backend', 'graph', '--graph', 'inprocess',
                                '--iterations', str(args.graph_iterations))
            data = json.loads((graph / 'summary.json').read_text())
            rate = data['evaluations'] / data['wall_time_s']
            print(f'graph backend (in-process graph), {args.graph_iterations} iterations: '
                  f'{data["evaluations"]} evaluations in {data["wall_time_s"]:.1f} s = '
                  f'{rate:.1f} evaluations/s ({seconds:.1f} s with start-up); '
                  f'{data["graph_samples_per_second"]:.0f} lockstep samples/s. Early '
                  'iterations are mostly candidates that diverge within 0.1 s, so a full '
                  'run, whose later candidates are stable 501-sample episodes, is slower '
                  'per evaluation.')
    return 0


if __name__ == '__main__':
    sys.exit(main())
