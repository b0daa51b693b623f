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
Benchmark the vectorised kernel on every path shape against the paper's circle (issue 19, 5).

Run with ``.venv/bin/python bench/bench_paths.py``. A reference is a table of samples whatever
its shape, so the kernel's speed should not depend on it. For each shape (the circle and sine
of the paper, a lemniscate, a rounded square, a trapezoidal square, a random waypoint spline,
a ``nav_msgs/Path`` read from a recording) on ``default`` with 5 s episodes, a batch of 1,000
stable candidates through ``FastRunner.run`` (threaded), best of interleaved runs in one
process (``bench_fast_kernel.best_rates``); printed: episodes/s, the ratio to the circle, the
diverged fraction (a diverged episode ends early, so it runs faster) and the time to build the
runner (the reference table: a spline and its profile, once per trajectory). Goal: every shape
at >= 90 % of the circle's rate. Two control rows (not judged): the circle at the square's
0.8 m/s and the square with gentler corners, to tell the shape from the speed and the corners.
"""

from __future__ import annotations

import os
from pathlib import Path
import sys
import tempfile
import time

from bench_fast_kernel import best_rates, stable_candidates, verdict
from diffdrive_pid.core.fast_episode import FastRunner
from diffdrive_pid.core.references import reference
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.mcap_ros2 import McapWriter

BATCH = 1000
GOAL = 0.9
PATHS = Path(__file__).resolve().parent.parent / 'config' / 'paths'
CONTROLS = ('circle at 0.8 m/s', 'square, radius 0.6')  # printed, not judged
GAINS = stable_candidates(BATCH) * [0.3, 0.3, 0.3, 1.0, 1.0, 1.0]  # a gentle speed loop


def shapes(folder: str) -> dict:
    """Return name -> trajectory keys; the path shape's recording is written to ``folder``."""
    circle = load_scenario('default')
    table = reference(circle.trajectory, circle.control_times()[::5])
    recording = os.path.join(folder, 'plan.mcap')
    with McapWriter(recording) as writer:
        writer.write('/plan', messages.path_message(
            [round(t * 1e9) for t in table.t], table.x, table.y, table.theta), log_time_ns=1)
    return {
        'circle': {'shape': 'circle'},
        'sine': {'shape': 'sine'},
        'lemniscate': {'shape': 'lemniscate', 'scale': 1.5},
        'square': {'shape': 'square', 'scale': 1.5, 'corner_radius': 0.3, 'v': 0.8},
        'square trapezoidal': {'shape': 'square', 'scale': 1.5, 'corner_radius': 0.3,
                               'profile': 'trapezoidal', 'a_lat_max': 1.5},
        'waypoints random_1': {'shape': 'waypoints', 'file': str(PATHS / 'random_1.yaml')},
        'path (recorded)': {'shape': 'path', 'file': recording, 'profile': 'stamps'},
        # controls: the square's speed on the circle, the square with gentler corners
        'circle at 0.8 m/s': {'shape': 'circle', 'v': 0.8},
        'square, radius 0.6': {'shape': 'square', 'scale': 3.0, 'corner_radius': 0.6, 'v': 0.8},
    }


def main() -> int:
    """Print each shape's rate, its ratio to the circle's, and the verdict."""
    load = os.getloadavg()[0]
    print(f'{os.cpu_count()} CPUs, load average {load:.2f} at start; batch {BATCH:,}, '
          'default preset, t_end 5 s, FastRunner.run threaded')
    with tempfile.TemporaryDirectory() as folder:
        runners, built = {}, {}
        base = load_scenario('default').to_dict()
        for name, keys in shapes(folder).items():
            scenario = scenario_from_dict(merge(base, {'trajectory': dict(keys, t_end=5.0)}))
            start = time.perf_counter()
            runners[name] = FastRunner(scenario)
            built[name] = time.perf_counter() - start
        rates = best_rates({name: (lambda r=runner: r.run(GAINS, parallel=True))
                            for name, runner in runners.items()}, BATCH)
    worst = 1.0
    for name, rate in rates.items():
        ratio = rate / rates['circle']
        if name not in CONTROLS:
            worst = min(worst, ratio)
        diverged = runners[name].run(GAINS)['diverged'].mean()
        print(f'    {name:20s} {rate:10,.0f} episodes/s  x{ratio:.2f} of the circle  '
              f'{diverged:5.1%} diverged  runner built in {built[name] * 1e3:6.1f} ms')
    print(f'    {verdict(worst >= GOAL)} every shape >= {GOAL:.0%} of the circle: worst '
          f'{worst:.1%}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
