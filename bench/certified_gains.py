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
Make the shipped certified gains, ``config/certified/robust_default/``, from today's code.

Runs, from the repository root, what a user would::

    tuner --algo abc --scenarios robust_default --seed 0 --output <tmp>
    certify gains.yaml --plant mujoco     # in a folder holding a copy of the tuner's gains.yaml

and puts the tuner's ``gains.yaml`` and the certificate (``certificate.json``,
``certificate.md``; the HTML page is left out of the package) in
``config/certified/robust_default``. It fails, writing nothing
into the folder, when the certificate does not pass. It prints each step's wall time.
``test/test_certify.py`` checks that the shipped certificate names the shipped gains and
that ``certify`` of today's code gives them the same margins and verdict.

    .venv/bin/python bench/certified_gains.py
"""

from __future__ import annotations

from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / 'config' / 'certified' / 'robust_default'
SHIPPED = ('gains.yaml', 'certificate.json', 'certificate.md')


def step(*argv: str, cwd: Path = ROOT) -> None:
    """Run ``python -m diffdrive_pid ARGV`` in ``cwd``; print its wall time."""
    start = time.monotonic()
    done = subprocess.run([sys.executable, '-m', 'diffdrive_pid', *argv], cwd=cwd,
                          capture_output=True, text=True)
    print(f'{" ".join(argv[:2])}: {time.monotonic() - start:.1f} s, exit {done.returncode}')
    if done.returncode != 0:
        sys.exit(f'certified_gains.py: {argv[0]} failed: {done.stderr.strip()[-400:]}')


def main() -> None:
    """Tune, certify, and replace the shipped folder's files."""
    with tempfile.TemporaryDirectory() as scratch:
        run, certified = Path(scratch) / 'run', Path(scratch) / 'certified'
        step('tuner', '--algo', 'abc', '--scenarios', 'robust_default', '--seed', '0',
             '--quiet', '--output', str(run))
        certified.mkdir()
        shutil.copy(run / 'gains.yaml', certified / 'gains.yaml')
        # in the folder itself: the certificate names its gains file 'gains.yaml'
        step('certify', 'gains.yaml', '--plant', 'mujoco', cwd=certified)
        FOLDER.mkdir(parents=True, exist_ok=True)
        for name in SHIPPED:  # each replaced atomically
            shutil.copy(certified / name, FOLDER / f'.{name}.tmp')
            (FOLDER / f'.{name}.tmp').replace(FOLDER / name)
    print(f'wrote {", ".join(SHIPPED)} to {FOLDER.relative_to(ROOT)}')


if __name__ == '__main__':
    main()
