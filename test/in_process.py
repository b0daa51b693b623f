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
Run an executable's ``main()`` in the test's own process, as a ``CompletedProcess``.

For the tables of bad input that an executable refuses before it starts any work: each case
was a whole interpreter (1-1.5 s of CPU, mostly imports) for one line on stderr. Here the
executable's ``main`` runs as ``executables.run`` calls it, with ``sys.argv``, stdout and
stderr its own; ``SystemExit`` gives the status and an exception that escapes is a
traceback on stderr and status 1, as the interpreter would make them. The signal handlers
(every stop signal's, and ``tuning.stop``'s record of the ones a final ``StopSignals`` left
ignored: another process's exit, not this one's), ``sys.argv`` and the environment are put
back afterwards, and the call fails if it left rclpy initialised or shut down (or finds Ray up
in the process, which an executable would join). Each executable still has real-process tests
of its own.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import os
import signal
import subprocess
import sys
import traceback

from diffdrive_pid.executables import EXECUTABLES

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1,
           signal.SIGUSR2)  # tuning.stop.STOP_SIGNALS


def rclpy_ok() -> bool | None:
    """Return whether rclpy's default context is initialised (``None``: rclpy not loaded)."""
    rclpy = sys.modules.get('rclpy')
    return None if rclpy is None else bool(rclpy.ok())


def ignored_here() -> set[int]:
    """Return ``tuning.stop._IGNORED_HERE``, what a final ``StopSignals`` left ignored."""
    stop = sys.modules.get('diffdrive_pid.tuning.stop')  # not loaded: nothing left ignored
    return stop._IGNORED_HERE if stop is not None else set()


def run_cli(name: str, *args: str) -> subprocess.CompletedProcess:
    """Run executable ``name`` with ``args`` in this process; its status, stdout, stderr."""
    module, function = EXECUTABLES[name].split(':')
    main = getattr(importlib.import_module(module), function)
    saved = sys.argv, {s: signal.getsignal(s) for s in SIGNALS}, dict(os.environ)
    ignored = set(ignored_here())
    ray = sys.modules.get('ray')
    assert ray is None or not ray.is_initialized(), f'{name}: Ray is up in this process'
    ros_before = rclpy_ok()
    stdout, stderr = io.StringIO(), io.StringIO()
    sys.argv = [f'diffdrive_pid {name}', *map(str, args)]
    try:
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            try:
                status = int(main() or 0)
            except SystemExit as done:
                if isinstance(done.code, int) or done.code is None:
                    status = done.code or 0
                else:
                    print(done.code, file=sys.stderr)
                    status = 1
            except BaseException:  # what the interpreter would print
                traceback.print_exc()
                status = 1
    finally:
        sys.argv = saved[0]
        for number, handler in saved[1].items():
            signal.signal(number, handler)
        os.environ.clear()
        os.environ.update(saved[2])
        ignored_here().clear()
        ignored_here().update(ignored)
    ros_after = rclpy_ok()
    assert ros_after == ros_before or (ros_before is None and not ros_after), \
        f'{name} left rclpy {"initialised" if ros_after else "shut down"}'
    return subprocess.CompletedProcess([name, *args], status, stdout.getvalue(),
                                       stderr.getvalue())
