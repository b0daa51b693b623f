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
Reproduce the paper's experiment: GA and ABC on circle and sine, as report.md with figures.

    python launch_scripts/reproduce_paper.py [--seeds N] [--output DIR]

The same as ``python -m diffdrive_pid reproduce``.
"""

import sys

from diffdrive_pid.cli.common import run_main
from diffdrive_pid.cli.reproduce import reproduce

if __name__ == '__main__':
    sys.exit(run_main(lambda: reproduce(sys.argv[1:])))
