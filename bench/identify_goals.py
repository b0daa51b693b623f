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
Issue 20's goals, measured: identify MuJoCo robots unlike the base, tune on what was found.

Run with ``.venv/bin/python bench/identify_goals.py [--quick]``. For each robot (masses
+30 %, yaw inertia -25 %, damping x3, each alone and all together; MuJoCo's default soft
contact; the base has ``Ic`` 0.02 so that its yaw inertia can shrink, and ``c`` 0.001), as a
user would: ``excite --plant mujoco`` on the true robot, ``identify`` with the base, then
``tuner --algo abc --scenarios identified_set.yaml`` (robust, on the model) against
``tuner --algo abc --config TRUE`` (the true parameters, nominal), both gains evaluated on the
true MuJoCo robot on the circle and the sine. Printed: each estimate's error against the
truth (goal: within 10 % for m, I and mc d), and the MSE ratio of the identified-set gains to
the true-parameter gains with both outcomes (goal: <= 1.2, tracked). ``--quick``: only the
robot with every change, and its circle.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import yaml

BASE_ROBOT = {'c': 0.001, 'Ic': 0.02}
ROBOTS = {
    'masses +30 %': {'mc': 2.34, 'mw': 0.13, 'm': 2.6},
    'yaw inertia -25 %': {'I': 0.75 * (0.02 + 1.8 * 0.01 + 2 * 0.1 * 0.01 + 2 * 0.0025)},
    'damping x3': {'c': 0.003},
}
ROBOTS['all together'] = {k: v for change in ROBOTS.values() for k, v in change.items()}
GOAL_ERROR, GOAL_RATIO = 0.10, 1.2


def run(*args: str) -> subprocess.CompletedProcess:
    """Run one executable; stop the benchmark with its stderr if it fails."""
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], capture_output=True,
                            text=True, env=os.environ.copy())
    if result.returncode != 0:
        sys.exit(f'{" ".join(args[:3])}: {result.stderr.strip()}')
    return result


def truth_of(change: dict) -> dict:
    """Return the true robot's m, I, c and mc d."""
    robot = {'mc': 1.8, 'mw': 0.1, 'm': 2.0, 'Im': 0.0025, 'd': 0.1, 'L': 0.1, **BASE_ROBOT,
             **change}
    inertia = robot.get('I', robot['Ic'] + robot['mc'] * robot['d'] ** 2
                        + 2 * robot['mw'] * robot['L'] ** 2 + 2 * robot['Im'])
    return {'m': robot['m'], 'I': inertia, 'c': robot['c'], 'mc d': robot['mc'] * robot['d']}


def main() -> int:
    """Run every robot; print the estimates' errors and the tuned gains' MSE ratios."""
    quick = '--quick' in sys.argv[1:]
    robots = {'all together': ROBOTS['all together']} if quick else ROBOTS
    shapes = ('circle',) if quick else ('circle', 'sine')
    print(f'{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start')
    verdicts = []
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        base = folder / 'base.yaml'
        base.write_text(yaml.safe_dump({'plant': {'contact': 'default'}, 'robot': BASE_ROBOT}))
        for index, (name, change) in enumerate(robots.items()):
            start = time.perf_counter()
            true_config = folder / f'truth{index}.yaml'
            true_config.write_text(yaml.safe_dump(
                {'plant': {'contact': 'default'}, 'robot': dict(BASE_ROBOT, **change)}))
            recording = folder / f'run{index}.mcap'
            run('excite', '--plant', 'mujoco', '--config', str(true_config), '-o', str(recording))
            found = folder / f'id{index}'
            data = json.loads(run('identify', str(recording), '--config', str(base), '-o',
                                  str(found), '--json').stdout)['parameters']
            estimates = {'m': data['m']['estimate'], 'I': data['I']['estimate'],
                         'c': data['c']['estimate'], 'mc d': data['d']['estimate'] * 1.8}
            truth = truth_of(change)
            errors = {key: estimates[key] / truth[key] - 1.0 for key in truth}
            inside = {key: data[key]['low'] <= truth[key] <= data[key]['high']
                      for key in ('m', 'I', 'c')}
            print(f'{name}: ' + ', '.join(f'{key} {estimates[key]:.4g} (truth {truth[key]:.4g}, '
                                          f'{100 * errors[key]:+.1f} %)' for key in truth)
                  + '; truth inside the 95 % interval: '
                  + ', '.join(f'{k} {"yes" if v else "no"}' for k, v in inside.items()))
            verdicts.append(all(abs(e) <= GOAL_ERROR for e in errors.values()))
            gains = {}
            tunings = (('identified set', ['--scenarios', str(found / 'identified_set.yaml')]),
                       ('true parameters', ['--config', str(true_config)]))
            for label, args in tunings:
                out = folder / f'tune{index}-{label[:4]}'
                run('tuner', '--algo', 'abc', *args, '--output', str(out))
                gains[label] = out / 'gains.yaml'
            for shape in shapes:
                scores = {}
                for label, path in gains.items():
                    scores[label] = json.loads(run(
                        'evaluate', '--gains-file', str(path), '--config', str(true_config),
                        '--plant', 'mujoco', '--trajectory', shape, '--json').stdout)
                ratio = scores['identified set']['mse'] / scores['true parameters']['mse']
                outcomes = {label: s['outcome'] for label, s in scores.items()}
                print(f'    {shape} on the true MuJoCo robot: MSE identified-set gains '
                      f'{scores["identified set"]["mse"]:.4g} / true-parameter gains '
                      f'{scores["true parameters"]["mse"]:.4g} = x{ratio:.3f}; outcomes '
                      f'{outcomes["identified set"]} / {outcomes["true parameters"]}')
                verdicts.append(ratio <= GOAL_RATIO and outcomes['identified set'] == 'tracked')
            print(f'    ({time.perf_counter() - start:.0f} s)')
    print(f'{"PASS" if all(verdicts) else "FAIL"}: estimates within {GOAL_ERROR:.0%}, MSE ratio '
          f'<= {GOAL_RATIO} and tracked ({sum(verdicts)} of {len(verdicts)} checks)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
