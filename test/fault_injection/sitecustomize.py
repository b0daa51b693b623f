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
Loaded at start-up by every Python process of a test that puts this folder on ``PYTHONPATH``.

With ``DIFFDRIVE_PID_TEST_RAY_FAULT`` set, the Ray task function ``cluster._run_chunk`` is
wrapped so that its worker process dies in the task: ``always``, or once (the value is a
marker file's path; the first task writes it and dies, the others run). Ray pickles the task
function by reference, so its workers, which load this file too, run the wrapper. With
``DIFFDRIVE_PID_TEST_MARGINS_FAULT`` set, ``margins.loop_margins`` raises numpy's
``LinAlgError`` (what the margins of absurd gains raise), for a failure after the search. The
faults live here, not in the package: production code has no test hook.
"""

import os

FAULT_ENV = 'DIFFDRIVE_PID_TEST_RAY_FAULT'
MARGINS_FAULT_ENV = 'DIFFDRIVE_PID_TEST_MARGINS_FAULT'
_fault = os.environ.get(FAULT_ENV)

if os.environ.get(MARGINS_FAULT_ENV):
    import numpy as np

    from diffdrive_pid.tuning import margins

    def _loop_margins(*args, **kwargs):
        raise np.linalg.LinAlgError('Array must not contain infs or NaNs (injected)')

    margins.loop_margins = _loop_margins

if _fault:
    import functools

    from diffdrive_pid.tuning import cluster

    _original = cluster._run_chunk

    @functools.wraps(_original)
    def _run_chunk(*args):
        if _fault == 'always' or not os.path.exists(_fault):
            if _fault != 'always':
                with open(_fault, 'w') as stream:
                    stream.write(f'{os.getpid()}\n')
            os._exit(1)
        return _original(*args)

    cluster._run_chunk = _run_chunk
