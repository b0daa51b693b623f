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
Issue 21's goals for safe tuning, measured on a MuJoCo stand-in for a robot.

Run with ``.venv/bin/python bench/safe_goals.py [--runs N] [--budget N]``. The robot is MuJoCo
(the realistic preset: torque limit, sensing noise and delay) with its default soft contact and
parameters away from the defaults (masses +30 %, yaw inertia
-25 %, damping x3; as ``bench/identify_goals.py``). As a user would: ``excite`` it, ``identify``
it, robust-tune on ``identified_set.yaml`` with the certificate's margins and ``--certify``
(the certified start), then ``--runs`` seeded safe tunings on the in-process MuJoCo graph of
the true robot (``tuner --backend graph --graph inprocess --plant mujoco --safe``), each
result certified again on the true robot (``certify --plant mujoco`` on a set around it).
Printed per run: the live cross-track RMS at the start and at the best, the violations, the
held-out outcome on MuJoCo and what the true robot's certificate says (its margins are the
true parameters' linearised loops, which the identified model only approximates). Goals:
median improvement >= 20 %, 0 violations after the first violation-free episode, the gains of
every certificate that passes 100 % tracked on the MuJoCo robot's held-out sample.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

import yaml

# The realistic preset (torque limit, sensing noise and delay), its delay compensated
BASE = {'plant': {'contact': 'default'}, 'robot': {'c': 0.001, 'Ic': 0.02},
        'controller': {'delay_compensation': 'reference_time'}}
TRUTH = {'plant': {'contact': 'default'},
         'robot': {'c': 0.003, 'Ic': 0.02, 'mc': 2.34, 'mw': 0.13, 'm': 2.6, 'I': 0.03375},
         'controller': {'delay_compensation': 'reference_time'}}
PRESET = 'realistic'
GOAL_IMPROVEMENT = 0.2


def run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """Run one executable; stop the benchmark with its stderr if it fails and ``check``."""
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], capture_output=True,
                            text=True, env=os.environ.copy())
    if check and result.returncode != 0:
        sys.exit(f'{" ".join(args[:4])}: exit {result.returncode}: {result.stderr.strip()}')
    return result


def main() -> int:
    """Identify, certify a start, run the seeded safe tunings, print the goals."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    parser.add_argument('--runs', type=int, default=20)
    parser.add_argument('--budget', type=int, default=30)
    args = parser.parse_args()
    print(f'{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start')
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        base, truth = folder / 'base.yaml', folder / 'truth.yaml'
        base.write_text(yaml.safe_dump(BASE))
        truth.write_text(yaml.safe_dump(TRUTH))
        truth_set = folder / 'truth_set.yaml'
        truth_set.write_text(yaml.safe_dump({
            'name': 'truth', 'base': {'preset': PRESET, 'overrides': {
                f'{section}.{key}': value for section, values in TRUTH.items()
                for key, value in values.items()}},
            'sample': {'size': 4, 'seed': 0, 'paths': ['circle', 'sine'], 'ranges': {
                'initial_offset.y': {'range': [-0.02, 0.02]}}},
            'holdout': {'size': 8, 'seed': 1}}))
        started = time.perf_counter()
        run('excite', '--plant', 'mujoco', '--preset', PRESET, '--config', str(truth), '-o',
            str(folder / 'run.mcap'))
        run('identify', str(folder / 'run.mcap'), '--preset', PRESET, '--config', str(base),
            '-o', str(folder / 'id'))
        identified = folder / 'id' / 'identified_set.yaml'
        # the search box and margins of robust_default (the realistic preset's limit rides
        # gains above ~10), as a user would add them to the identified set
        data = yaml.safe_load(identified.read_text())
        data.update(bounds={'lower': 0.0, 'upper': 10.0, 'lateral_gain': [0.0, 20.0]},
                    constraints={'min_phase_margin': 30.0, 'min_delay_margin': 0.01})
        identified.write_text(yaml.safe_dump(data))
        start = run('tuner', '--algo', 'abc', '--scenarios', str(identified), '--certify',
                    '--output', str(folder / 'start'), '--quiet', check=False)
        if start.returncode != 0:
            sys.exit(f'the start is not certified: {start.stderr.strip()}')
        print(f'certified start tuned on the identified set ({time.perf_counter() - started:.0f}'
              ' s)')
        improvements, violations, agree = [], 0, []
        for seed in range(args.runs):
            out = folder / f'safe{seed}'
            run('tuner', '--backend', 'graph', '--graph', 'inprocess', '--plant', 'mujoco',
                '--preset', PRESET, '--config', str(truth), '--safe', '--safe-start',
                str(folder / 'start' / 'gains.yaml'), '--scenarios', str(identified),
                '--safe-budget', str(args.budget), '--seed', str(seed), '--output', str(out))
            summary = json.loads((out / 'summary.json').read_text())
            run('certify', str(out / 'gains.yaml'), '--plant', 'mujoco', '--scenarios',
                str(truth_set), '-o', str(out / 'mujoco'), check=False)
            truth_certificate = json.loads((out / 'mujoco' / 'certificate.json').read_text())
            checks = {c['name']: c for c in truth_certificate['checks']}
            on_mujoco = checks['mujoco_tracked']['passed']
            improvements.append(summary['improvement'] or 0.0)
            violations += summary['violations']
            agree.append(summary['certificate']['verdict'] != 'pass' or on_mujoco)
            failed_on_truth = '; '.join(truth_certificate['failed']) or 'none'
            print(f'  seed {seed:2d}: cross-track RMS {1e3 * summary["cross_track_rms_start"]:.2f}'
                  f' -> {1e3 * summary["cross_track_rms_best"]:.2f} mm '
                  f'({100 * improvements[-1]:+.1f} %), {summary["violations"]} violations in '
                  f'{summary["live_episodes"]} episodes ({summary["status"]}), certificate '
                  f'{summary["certificate"]["verdict"]}; on the MuJoCo robot\'s held-out '
                  f'sample {100 * checks["mujoco_tracked"]["value"]:.0f} % tracked; the '
                  f'certificate on the true robot: {truth_certificate["verdict"]} (failed: '
                  f'{failed_on_truth})')
    median = statistics.median(improvements)
    print(f'median improvement {100 * median:.1f} % (goal >= {100 * GOAL_IMPROVEMENT:.0f} %); '
          f'{violations} violations (goal 0); certificates that pass whose gains are 100 % '
          f"tracked on the MuJoCo robot's held-out sample: {sum(agree)} of {len(agree)}; "
          f'{time.perf_counter() - started:.0f} s')
    met = median >= GOAL_IMPROVEMENT and violations == 0 and all(agree)
    print('PASS' if met else 'FAIL')
    return 0


if __name__ == '__main__':
    sys.exit(main())
