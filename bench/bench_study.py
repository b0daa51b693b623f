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
Benchmark: the optimizer study, from process start to ``report.md`` (goal: <= 180 s).

    .venv/bin/python bench/bench_study.py [--seeds 30] [--evaluations 4120] [--workers 0]
                                          [--algorithms ga,abc,cmaes,de,pso,random]

Runs ``python -m diffdrive_pid reproduce --algorithms ... --seeds N --evaluations N`` as a
fresh process into a temporary folder and prints its wall time (imports, numba cache loading,
the worker processes' start and the report included), the study's own time as the report
states it, the load average before and after (the CPUs may be shared), and, from
``study.json``, the summed run time of each algorithm inside the workers.
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

GOAL_SECONDS = 180.0


def main() -> int:
    """Run the study once and print the times."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--algorithms', default='ga,abc,cmaes,de,pso,random')
    parser.add_argument('--seeds', type=int, default=30)
    parser.add_argument('--evaluations', type=int, default=4120)
    parser.add_argument('--workers', type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        output = Path(folder) / 'study'
        command = [sys.executable, '-m', 'diffdrive_pid', 'reproduce', '--algorithms',
                   args.algorithms, '--seeds', str(args.seeds), '--evaluations',
                   str(args.evaluations), '--workers', str(args.workers), '--output', str(output)]
        load_before = os.getloadavg()
        start = time.perf_counter()
        result = subprocess.run(command, capture_output=True, text=True, env=os.environ.copy())
        wall = time.perf_counter() - start
        load_after = os.getloadavg()
        if result.returncode != 0:
            print(result.stderr, file=sys.stderr)
            return result.returncode
        study = json.loads((output / 'study.json').read_text())
    print(f'command: {" ".join(command[1:-2])}')
    print(f'process wall time: {wall:.1f} s (goal <= {GOAL_SECONDS:g} s: '
          f'{"met" if wall <= GOAL_SECONDS else "NOT met"}); the study itself: '
          f'{study["wall_time_s"]:.1f} s with {study["workers"]} workers on {os.cpu_count()} CPUs')
    print(f'load average (1 min) before {load_before[0]:.2f}, after {load_after[0]:.2f}')
    totals: dict[str, float] = {}
    for run in study['runs']:
        totals[run['algorithm']] = totals.get(run['algorithm'], 0.0) + run['wall_time_s']
    for algorithm, seconds in totals.items():
        print(f'  {algorithm:10s} {seconds:7.1f} s summed over its runs')
    for line in result.stdout.splitlines():
        if line.startswith('ranking'):
            print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
