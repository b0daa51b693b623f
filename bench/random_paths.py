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
Write the seeded random waypoint paths ``config/paths/random_<seed>.yaml``.

``python bench/random_paths.py [SEED ...]`` (default 1 2 3): each file is
``core.paths.random_waypoints(seed)``; ``test/test_paths.py`` checks the shipped ones still are.
"""

import os
from pathlib import Path
import sys

from diffdrive_pid.core.paths import random_waypoints

FOLDER = Path(__file__).resolve().parent.parent / 'config' / 'paths'


def text(seed: int) -> str:
    """Return the YAML of ``random_waypoints(seed)``."""
    rows = ''.join(f'- [{x!r}, {y!r}]\n' for x, y in random_waypoints(seed).tolist())
    return f'# core.paths.random_waypoints({seed}): x, y in the odom frame [m]\n{rows}'


def main() -> None:
    """Write one file per seed (atomically)."""
    for seed in [int(arg) for arg in sys.argv[1:]] or [1, 2, 3]:
        path = FOLDER / f'random_{seed}.yaml'
        temporary = path.with_suffix('.yaml.tmp')
        temporary.write_text(text(seed))
        os.replace(temporary, path)
        print(path)


if __name__ == '__main__':
    main()
