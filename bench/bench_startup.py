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
Start-up of the executables: ``--help``, a whole ``tuner --algo abc``, the missing-graph error.

    python bench/bench_startup.py [--repeat 3]     (ROS_DOMAIN_ID 64 unless set; ~1 minute)

Prints the median wall time of each, beside the baselines measured in the same run: the bare
interpreter (``python -c pass``) and ``import numpy, rclpy``. The goals (issue 24, item 5):
``--help`` of any executable at most 0.5 s, ``tuner --algo abc`` at most 2 s warm, the
missing-graph error at most 10 s (the client's ``START_TIMEOUT``) plus start-up. Figures, not
assertions: the tests check only that each of these ends as it should.
"""

import argparse
import os
from pathlib import Path
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from diffdrive_pid.executables import EXECUTABLES  # noqa: E402 (after the path)

WORK = Path(tempfile.mkdtemp(prefix='diffdrive_pid_startup_'))
ENV = dict(os.environ, PYTHONPATH=str(ROOT), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
ENV.setdefault('ROS_DOMAIN_ID', '64')
ENV.setdefault('ROS_LOG_DIR', str(WORK / 'roslog'))
GAINS = ['5.506', '2.259', '0.698', '1.852', '5.854', '0.154']


def timed(argv: list[str], expect: int) -> float:
    """Return the wall time of one run of ``python argv``; its exit status must be ``expect``."""
    start = time.monotonic()
    result = subprocess.run([sys.executable, *argv], capture_output=True, text=True, env=ENV,
                            timeout=300)
    elapsed = time.monotonic() - start
    if result.returncode != expect:
        raise SystemExit(f'{" ".join(argv)}: exit {result.returncode}, not {expect}: '
                         f'{result.stderr.strip()[-300:]}')
    return elapsed


def median(argv: list[str], repeat: int, expect: int = 0) -> float:
    """Return the median wall time of ``repeat`` runs (after one run that warms the caches)."""
    timed(argv, expect)
    return statistics.median(timed(argv, expect) for _ in range(repeat))


def main() -> None:
    """Measure and print."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--repeat', type=int, default=3)
    repeat = parser.parse_args().repeat
    try:
        bare = median(['-c', 'pass'], repeat)
        imports = median(['-c', 'import numpy, rclpy'], repeat)
        print(f'baseline: python -c pass {bare:.2f} s, import numpy, rclpy {imports:.2f} s')
        helps = {name: median(['-m', 'diffdrive_pid', name, '--help'], repeat)
                 for name in sorted(EXECUTABLES)}
        for name, seconds in sorted(helps.items(), key=lambda item: -item[1]):
            print(f'  {name:18s} --help {seconds:5.2f} s')
        slowest = max(helps, key=helps.get)
        print(f'--help: slowest {slowest} {helps[slowest]:.2f} s (goal 0.5 s), median '
              f'{statistics.median(helps.values()):.2f} s')
        tuner = median(['-m', 'diffdrive_pid', 'tuner', '--algo', 'abc', '--quiet',
                        '--overwrite', '--output', str(WORK / 'abc')], repeat)
        print(f'tuner --algo abc (whole process, warm): {tuner:.2f} s (goal 2 s)')
        missing = timed(['-m', 'diffdrive_pid', 'episode', '--gains', *GAINS], expect=2)
        print(f'episode without a graph: exit 2 after {missing:.2f} s '
              f'(goal 10 s + start-up, {10.0 + bare:.2f} s with the bare interpreter)')
    finally:
        shutil.rmtree(WORK, ignore_errors=True)


if __name__ == '__main__':
    main()
