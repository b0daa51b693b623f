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
Numba's on-disk cache of the core's kernels, in a folder keyed by the core's sources; ``njit``.

Numba invalidates a cached kernel only when the file defining it changes, but the kernels
inline functions from other core files; a cache keyed by all of them can never be stale.
Numba picks a function's cache folder when ``@njit(cache=True)`` wraps it, so each module that
defines cached kernels calls ``use_source_keyed_numba_cache()`` before its first one (the
work is done once per process; the later calls return what it chose). ``fast_episode`` gets
the folder from the modules it imports first (``model``, ``metrics``); a test checks that
every cached kernel of the core is cached in the keyed folder. Importing ``diffdrive_pid.core``
or reading a scenario does not import numba.

``njit`` here is numba's, made when a kernel is first used rather than when its module is
imported: importing numba takes 0.4-0.6 s, which every executable's ``--help`` paid through
the core's imports (issue 24). A module's ``@njit(...)`` gives a ``LazyKernel``; the first
call of any (or ``jit_all()``) imports numba, points its cache here, makes every kernel
registered so far with numba's ``njit`` and puts each dispatcher in place of its
``LazyKernel`` in the globals of the package's loaded modules, so kernels compile against
each other as numba dispatchers; modules imported afterwards get dispatchers at once.
``prange`` is numba's ``prange`` in the same way. numba has no deferred decorator of its
own, hence this.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path
import sys
import threading
from typing import Any, Callable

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


_PACKAGE = __name__.split('.')[0]
_pending: list['LazyKernel'] = []
_numba: Any = None
_lock = threading.RLock()


class LazyKernel:
    """A kernel whose numba dispatcher is made at first use (module docstring)."""

    def __init__(self, py_func: Callable, options: dict) -> None:
        self.py_func = py_func
        self.options = options
        self._dispatcher: Any = None
        functools.update_wrapper(self, py_func)

    @property
    def dispatcher(self) -> Any:
        """Return numba's dispatcher of the kernel (making every pending one)."""
        if self._dispatcher is None:
            jit_all()
        return self._dispatcher

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        """Call the kernel (its dispatcher)."""
        return self.dispatcher(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        """Return the dispatcher's attribute (``signatures``, ``stats``, ...)."""
        if name.startswith('__') or name in ('py_func', 'options', '_dispatcher'):
            raise AttributeError(name)
        return getattr(self.dispatcher, name)


class _LazyPrange:
    """Stands for ``numba.prange`` until ``jit_all`` replaces it (a plain range before)."""

    def __call__(self, *args: int) -> range:
        return range(*args)


prange = _LazyPrange()


def njit(*args: Any, **options: Any) -> Any:
    """Return numba's just-in-time decorator, bare or with options, made at first use."""
    def wrap(function: Callable) -> Any:
        if _numba is not None:
            return _numba.njit(**options)(function)
        kernel = LazyKernel(function, options)
        _pending.append(kernel)
        return kernel
    if args and callable(args[0]) and not options:
        return wrap(args[0])
    return wrap


def jit_all() -> None:
    """Import numba, make every pending kernel and put the dispatchers in place."""
    global _numba
    with _lock:
        import numba
        use_source_keyed_numba_cache()
        _numba = numba
        for kernel in _pending:
            kernel._dispatcher = numba.njit(**kernel.options)(kernel.py_func)
        _pending.clear()
        for name, module in list(sys.modules.items()):
            if module is None or not (name == _PACKAGE or name.startswith(_PACKAGE + '.')):
                continue
            namespace = vars(module)
            for key, value in list(namespace.items()):
                if isinstance(value, LazyKernel):
                    namespace[key] = value._dispatcher
                elif isinstance(value, _LazyPrange):
                    namespace[key] = numba.prange
