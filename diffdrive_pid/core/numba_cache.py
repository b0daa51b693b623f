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
Numba's on-disk cache of the core's kernels, in a folder keyed by the core's sources.

Numba invalidates a cached kernel only when the file defining it changes, but the kernels
inline functions from other core files; a cache keyed by all of them can never be stale.
Numba picks a function's cache folder when ``@njit(cache=True)`` wraps it, so each module that
defines cached kernels calls ``use_source_keyed_numba_cache()`` before its first one (the
work is done once per process; the later calls return what it chose). ``fast_episode`` gets
the folder from the modules it imports first (``model``, ``metrics``); a test checks that
every cached kernel of the core is cached in the keyed folder. Importing ``diffdrive_pid.core``
or reading a scenario does not import numba.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

CORE = Path(__file__).resolve().parent


@functools.lru_cache(maxsize=None)
def use_source_keyed_numba_cache() -> str | None:
    """
    Point numba's on-disk cache at a folder named by a hash of the core's sources.

    The folder is ``$XDG_CACHE_HOME/diffdrive_pid/numba/<16 hex digits>`` (``~/.cache`` without
    ``XDG_CACHE_HOME``); returns it, or ``None`` if numba's choice is kept: an explicit
    ``NUMBA_CACHE_DIR`` wins, and if the folder cannot be made numba's default (beside the
    sources) stays.
    """
    if os.environ.get('NUMBA_CACHE_DIR'):
        return None
    digest = hashlib.sha256()
    for source in sorted(CORE.rglob('*.py')):
        digest.update(source.name.encode() + source.read_bytes())
    base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    folder = base / 'diffdrive_pid' / 'numba' / digest.hexdigest()[:16]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    import numba
    numba.config.CACHE_DIR = str(folder)
    return str(folder)
