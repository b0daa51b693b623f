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
The ROS-free core: model, references, controllers, episodes, metrics and optimizers.

Nothing in this package imports rclpy. Every formula of docs/model.md lives here
once, written for a batch of N robots or N gain vectors.
"""

import hashlib
import os
from pathlib import Path


def _use_source_keyed_numba_cache() -> None:
    """
    Point numba's on-disk cache at a folder named by a hash of the core's sources.

    Numba invalidates a cached kernel only when the file defining it changes, but the kernels
    inline functions from other core files; a cache keyed by all of them can never be stale.
    An explicit ``NUMBA_CACHE_DIR`` wins; if no cache folder can be made, numba's default
    (beside the sources) is kept.
    """
    if os.environ.get('NUMBA_CACHE_DIR'):
        return
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for source in sorted(here.rglob('*.py')):
        digest.update(source.name.encode() + source.read_bytes())
    base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    folder = base / 'diffdrive_pid' / 'numba' / digest.hexdigest()[:16]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    import numba
    numba.config.CACHE_DIR = str(folder)


_use_source_keyed_numba_cache()
