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
Stopping on a signal by a flag, not by an exception thrown into whatever runs.

rclpy's own handler raises ``KeyboardInterrupt`` wherever the main thread is, which can be
inside a callback's argument conversion of the executor (it then surfaces as an unrelated
error). Our executables instead init rclpy with ``SignalHandlerOptions.NO``, enter
``StopSignals`` and check ``requested`` between ``spin_once`` calls; a second signal ends the
process at once.

Which signals stop a run, keeping what it has (``STOP_SIGNALS``): every signal a user or a
supervisor sends to end a process, whose default action would end the run with nothing
written. SIGINT (Ctrl-C) and SIGTERM (``kill``, a supervisor); SIGHUP (the terminal went
away); SIGQUIT (the terminal's quit key: its default, a core dump of the interpreter, is of
no use to our users, and a second SIGQUIT still dumps core); SIGUSR1 and SIGUSR2 (no meaning
for us). A signal that is ignored when ``StopSignals`` is entered stays ignored: ``nohup``
ignores SIGHUP, a shell's background job SIGQUIT. A library that takes a signal over
(``ray.init`` sets SIGTERM's handler to one that exits 15) is undone with ``keep_handlers``.
"""

from __future__ import annotations

import contextlib
import signal
from typing import Any, Iterator, Sequence

from diffdrive_pid.tuning.optimizers import StopOptimization

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1,
                signal.SIGUSR2)
_IGNORED_HERE: set[int] = set()  # ignored by a final StopSignals' exit, not by our parent


class StopSignals:
    """
    While active, each of ``signals`` sets ``requested`` (and ``signal``, ``reason``).

    ``signals`` default to ``STOP_SIGNALS``; one ignored at the entry (``nohup``) is left so.

    ``final``: an executable's outermost use, around everything up to its exit. At the exit
    the signals are then ignored instead of restored, so one that lands after the results
    are written (while the interpreter shuts down) changes neither them nor the exit status;
    restored, the kernel's default action would end the process by the signal.
    """

    def __init__(self, signals: Sequence[int] = STOP_SIGNALS, final: bool = False) -> None:
        self.signals = tuple(signals)
        self.final = final
        self.requested = False
        self.signal: int | None = None
        self.reason: str | None = None
        self._previous: dict[int, Any] = {}

    def request(self, reason: str) -> None:
        """Ask the loops to stop as soon as they can."""
        self.requested = True
        self.reason = reason

    def check(self) -> None:
        """Raise ``StopOptimization('interrupted')`` if a stop was requested."""
        if self.requested:
            raise StopOptimization('interrupted', self.reason or 'interrupted')

    @property
    def exit_status(self) -> int:
        """Return the shell's status for the signal received: 128 + its number (130, 143...)."""
        return 128 + (self.signal or signal.SIGINT)

    def _handle(self, number: int, _frame: Any) -> None:
        self.signal = number
        self.request(f'stopped by {signal.Signals(number).name}')
        signal.signal(number, signal.SIG_DFL)  # a second signal ends the process

    def __enter__(self) -> 'StopSignals':
        """Install the handlers (not for a signal that is ignored now)."""
        for number in self.signals:
            if signal.getsignal(number) != signal.SIG_IGN or number in _IGNORED_HERE:
                self._previous[number] = signal.signal(number, self._handle)
        return self

    def __exit__(self, *exc_info: Any) -> None:
        """Restore the previous handlers."""
        for number, previous in self._previous.items():
            signal.signal(number, signal.SIG_IGN if self.final else previous)
            if self.final:
                _IGNORED_HERE.add(number)
        self._previous.clear()


@contextlib.contextmanager
def keep_handlers(signals: Sequence[int] = STOP_SIGNALS) -> Iterator[None]:
    """
    Put back the handlers of ``signals`` as they were, after the block (a library's start).

    ``ray.init`` sets SIGTERM's to one that exits 15 (and Ray's C++ core installs its own
    below Python's): a run on Ray would end with nothing written instead of stopping.
    """
    saved = {number: signal.getsignal(number) for number in signals}
    try:
        yield
    finally:
        for number, handler in saved.items():
            if handler is not None:  # None: not set from Python, nothing to put back
                signal.signal(number, handler)
