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
Issue 18's goal on the robust set: tuned k_lat against k_lat = 0, judged on the held-out sample.

Runs ``tuner --scenarios robust_default`` (k_lat searched, the set's default) and the same with
``--no-tune-lateral`` for each search below, and prints per run the held-out outcomes, the
median and p90 cross-track RMS, the median MSE, the gains' k_lat and the wall time; then the
goal's verdict: 100 % ``tracked`` and a median cross-track RMS of at most 10 mm with k_lat
tuned. A benchmark, not a test: it prints, it does not assert.

    .venv/bin/python bench/bench_converge.py [--seeds 0 1 2]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import subprocess
import sys
import tempfile
import time

GOAL_CROSS_TRACK = 0.010  # m: the median cross-track RMS on the held-out sample
SEARCHES = (('abc', ('--warm-start', 'rule')), ('cmaes', ()))


def tune(algorithm: str, extra: tuple, seed: int, lateral: bool, folder: Path) -> dict:
    """Run one robust tuning; return its summary.json and wall time."""
    output = folder / f'{algorithm}-{seed}-{int(lateral)}'
    command = [sys.executable, '-m', 'diffdrive_pid', 'tuner', '--algo', algorithm,
               '--scenarios', 'robust_default', '--seed', str(seed), '--quiet',
               '--output', str(output), *extra] + ([] if lateral else ['--no-tune-lateral'])
    started = time.monotonic()
    subprocess.run(command, check=True, capture_output=True, text=True)
    summary = json.loads((output / 'summary.json').read_text())
    summary['wall'] = time.monotonic() - started
    return summary


def main() -> int:
    """Entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', type=int, nargs='+', default=[0])
    args = parser.parse_args()
    print(f'{"search":24s} {"k_lat":>9s} {"seed":>4s} {"tracked":>8s} {"XT median":>10s} '
          f'{"XT p90":>8s} {"MSE median":>11s} {"wall":>6s}')
    verdicts = []
    with tempfile.TemporaryDirectory(prefix='bench-converge-') as folder:
        for algorithm, extra in SEARCHES:
            for seed in args.seeds:
                for lateral in (True, False):
                    summary = tune(algorithm, extra, seed, lateral, Path(folder))
                    holdout = summary['holdout']
                    name = f'{algorithm} {" ".join(extra)}'.strip()
                    k_lat = summary['best_gains'][6]
                    tracked = f'{holdout["outcomes"]["tracked"]}/{holdout["scenarios"]}'
                    print(f'{name:24s} {("tuned " if lateral else "fixed ") + f"{k_lat:.3g}":>9s} '
                          f'{seed:4d} {tracked:>8s} '
                          f'{1e3 * holdout["cross_track_rms_median"]:7.2f} mm '
                          f'{1e3 * holdout["cross_track_rms_p90"]:5.1f} mm '
                          f'{holdout["mse_median"]:11.4e} {summary["wall"]:5.1f}s', flush=True)
                    if lateral:
                        verdicts.append(holdout['passed'] and holdout['cross_track_rms_median']
                                        <= GOAL_CROSS_TRACK)
    met = sum(verdicts)
    print(f'goal (100 % tracked, median cross-track RMS <= {1e3 * GOAL_CROSS_TRACK:g} mm with '
          f'k_lat tuned): met by {met} of {len(verdicts)} runs')
    return 0


if __name__ == '__main__':
    sys.exit(main())
