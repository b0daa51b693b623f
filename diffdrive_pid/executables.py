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
about half a second), before it takes over the signals (``stop.StopSignals``), exits 130 or
143 without a traceback.
"""

import importlib
import os
from pathlib import Path
import signal
import sys

EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


class _Terminated(BaseException):
    """SIGTERM before the executable took over the signals."""


_SIGNALLED: list[int] = []  # the signals that arrived before the executable took them over


def _terminate(number, _frame) -> None:
    _SIGNALLED.append(number)
    raise _Terminated()


def _interrupt(number, _frame) -> None:
    _SIGNALLED.append(number)
    raise KeyboardInterrupt


EXECUTABLES = {
    'evaluate': 'diffdrive_pid.cli.evaluate:main',
    'tuner': 'diffdrive_pid.cli.tuner:main',
    'recorder': 'diffdrive_pid.records.recorder:main',
    'replay': 'diffdrive_pid.records.replay:main',
    'reproduce': 'diffdrive_pid.cli.reproduce:main',
    'simulator': 'diffdrive_pid.nodes.simulator:main',
    'mujoco_simulator': 'diffdrive_pid.nodes.mujoco_simulator:main',
    'validate': 'diffdrive_pid.cli.validate:main',
    'controller': 'diffdrive_pid.nodes.controller:main',
    'trajectory': 'diffdrive_pid.nodes.trajectory:main',
    'episode': 'diffdrive_pid.cli.episode:main',
}


def run(name: str) -> int:
    """Import and call executable ``name``'s function; returns its exit status."""
    try:
        signal.signal(signal.SIGTERM, _terminate)
        signal.signal(signal.SIGINT, _interrupt)
        module, function = EXECUTABLES[name].split(':')
        return int(getattr(importlib.import_module(module), function)() or 0)
    except KeyboardInterrupt:  # before the executable took over SIGINT
        return EXIT_INTERRUPTED
    except _Terminated:
        return EXIT_TERMINATED
    except ImportError:
        if not _SIGNALLED:
            raise
        # The signal landed while a C extension initialised (matplotlib's ft2font, measured):
        # Python reports that as an ImportError, and the half-made module can crash the
        # interpreter's finalisation, so leave at once: nothing has been written yet.
        sys.stderr.flush()
        os._exit(EXIT_INTERRUPTED if _SIGNALLED[0] == signal.SIGINT else EXIT_TERMINATED)


def launch() -> int:
    """Run the executable named by the script's file name (the console-script entry point)."""
    name = Path(sys.argv[0]).name
    if name not in EXECUTABLES:
        print(f'diffdrive_pid: unknown executable {name!r}', file=sys.stderr)
        return 2
    return run(name)
