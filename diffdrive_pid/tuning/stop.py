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
Stopping on SIGINT and SIGTERM by a flag, not by an exception thrown into whatever runs.

rclpy's own handler raises ``KeyboardInterrupt`` wherever the main thread is, which can be
inside a callback's argument conversion of the executor (it then surfaces as an unrelated
error). Our executables instead init rclpy with ``SignalHandlerOptions.NO``, enter
``StopSignals`` and check ``requested`` between ``spin_once`` calls; a second signal ends the
process at once.
"""

from __future__ import annotations

import signal
from typing import Any, Sequence

from diffdrive_pid.tuning.optimizers import StopOptimization


class StopSignals:
    """
    While active, SIGINT and SIGTERM set ``requested`` (and ``signal``, ``reason``).

    ``final``: an executable's outermost use, around everything up to its exit. At the exit
    the signals are then ignored instead of restored, so one that lands after the results
    are written (while the interpreter shuts down) changes neither them nor the exit status;
    restored, the kernel's default action would end the process by the signal.
    """

    def __init__(self, signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM),
                 final: bool = False) -> None:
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
        """Return the shell's status for the signal received: 128 + its number (130, 143)."""
        return 128 + (self.signal or signal.SIGINT)

    def _handle(self, number: int, _frame: Any) -> None:
        self.signal = number
        self.request(f'stopped by {signal.Signals(number).name}')
        signal.signal(number, signal.SIG_DFL)  # a second signal ends the process

    def __enter__(self) -> 'StopSignals':
        """Install the handlers."""
        for number in self.signals:
            self._previous[number] = signal.signal(number, self._handle)
        return self

    def __exit__(self, *exc_info: Any) -> None:
        """Restore the previous handlers."""
        for number, previous in self._previous.items():
            signal.signal(number, signal.SIG_IGN if self.final else previous)
        self._previous.clear()
