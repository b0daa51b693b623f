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

"""ament_flake8 over the package, its tests, launch scripts, benchmarks and setup.py."""

from pathlib import Path
import subprocess
import sys

import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
CHECKED = ('diffdrive_pid', 'test', 'launch', 'launch_scripts', 'bench', 'setup.py')


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    """
    ament_flake8 over the sources, in a process of its own.

    flake8 checks files in a fork-based process pool; forked from a test worker whose
    earlier tests left threads running (DDS, the live view's server), a pool hung until CI's
    timeout. A fresh process has no such threads.
    """
    paths = [name for name in CHECKED if (PACKAGE_ROOT / name).exists()]
    result = subprocess.run([sys.executable, '-m', 'ament_flake8.main', *paths],
                            cwd=PACKAGE_ROOT, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, 'code style errors / warnings:\n' + result.stdout \
        + result.stderr
