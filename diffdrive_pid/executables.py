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
The package's executables: ``name -> module:function``.

``setup.py`` installs each as a script under ``lib/diffdrive_pid`` (what ``ros2 run`` runs)
that calls ``launch``; ``python -m diffdrive_pid <name>`` calls ``run`` the same way. This file
holds the table and those two small functions: an executable's module is imported only once
its name is known, and a SIGINT or SIGTERM while it is imported (numpy, numba and rclpy take
about half a second), before it takes over the signals (``stop.StopSignals``), ends the
process by the signal's default action: the shell's 130 or 143, no traceback.
"""

import importlib
from pathlib import Path
import signal
import sys

EXECUTABLES = {
    'evaluate': 'diffdrive_pid.cli.evaluate:main',
    'tuner': 'diffdrive_pid.cli.tuner:main',
    'recorder': 'diffdrive_pid.cli.recorder:main',
    'replay': 'diffdrive_pid.cli.replay:main',
    'reproduce': 'diffdrive_pid.cli.reproduce:main',
    'simulator': 'diffdrive_pid.cli.simulator:main',
    'mujoco_simulator': 'diffdrive_pid.cli.mujoco_simulator:main',
    'validate': 'diffdrive_pid.cli.validate:main',
    'controller': 'diffdrive_pid.cli.controller:main',
    'trajectory': 'diffdrive_pid.cli.trajectory:main',
    'episode': 'diffdrive_pid.cli.episode:main',
    'excite': 'diffdrive_pid.cli.excite:main',
    'identify': 'diffdrive_pid.cli.identify:main',
    'certify': 'diffdrive_pid.cli.certify:main',
}


def run(name: str) -> int:
    """Import and call executable ``name``'s function; returns its exit status."""
    # Until the executable takes the signals over (``stop.StopSignals``), SIGINT and SIGTERM
    # keep the kernel's default action: the process ends at once, killed by the signal (the
    # shell's 130 or 143). A Python handler that raised instead could land inside importlib's
    # module lock or a finaliser, where Python prints "Exception ignored ..." and carries on
    # with the signal lost (seen in CI); nothing has been written before the takeover.
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    from diffdrive_pid.core.errors import EXIT_USAGE, UsageError  # after the signals

    module, function = EXECUTABLES[name].split(':')
    try:
        main = getattr(importlib.import_module(module), function)
    except UsageError as error:  # an optional part it needs is missing (core.extras)
        print(f'diffdrive_pid {name}: error: {error}', file=sys.stderr)
        return EXIT_USAGE
    return int(main() or 0)


def launch() -> int:
    """Run the executable named by the script's file name (the console-script entry point)."""
    name = Path(sys.argv[0]).name
    if name not in EXECUTABLES:
        print(f'diffdrive_pid: unknown executable {name!r}', file=sys.stderr)
        return 2
    return run(name)
