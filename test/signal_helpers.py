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

"""The stop signals for the process tests: a child starts with them at their default action."""

import contextlib
import signal
from typing import Iterator

from diffdrive_pid.tuning.stop import STOP_SIGNALS


@contextlib.contextmanager
def stop_signals_at_default(ignored: tuple = ()) -> Iterator[None]:
    """
    Start children inside this block with ``STOP_SIGNALS`` at their default, ``ignored`` not.

    A signal ignored here is ignored in a child too (``nohup`` ignores SIGHUP, a shell's
    background job SIGQUIT), and ``StopSignals`` leaves it so: the tests set what they test.
    Only the disposition of ignored signals is inherited, so only they are changed here.
    """
    saved = {}
    for number in STOP_SIGNALS:
        current = signal.getsignal(number)
        wanted = signal.SIG_IGN if number in ignored else signal.SIG_DFL
        if (current == signal.SIG_IGN) != (wanted == signal.SIG_IGN):
            saved[number] = signal.signal(number, wanted)
    try:
        yield
    finally:
        for number, handler in saved.items():
            signal.signal(number, handler)
