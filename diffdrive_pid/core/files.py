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
Result files written atomically: a temporary file in the same folder, then a rename.

``write_files_atomic`` does it for several files that belong together (a run's
``gains.yaml`` and ``summary.json``): every file or none of them.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import tempfile
from typing import Any, Mapping


def _temporary_copy(path: Path, content: str | bytes) -> str:
    """Write ``content`` to a synced temporary file beside ``path``; returns its name."""
    descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.')
    try:
        with os.fdopen(descriptor, 'wb' if isinstance(content, bytes) else 'w') as stream:
            stream.write(content)
            stream.flush()
            os.fsync(stream.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # mkstemp makes it private; use the usual mode
    except BaseException:
        _remove(temporary)
        raise
    return temporary


def _remove(name: str | os.PathLike) -> None:
    try:
        os.unlink(name)
    except FileNotFoundError:
        pass


def write_atomic(path: str | os.PathLike, content: str | bytes) -> None:
    """Write ``content`` (text or bytes) to ``path`` through a temporary file and a rename."""
    write_files_atomic({path: content})


def write_files_atomic(files: Mapping[str | os.PathLike, str | bytes]) -> None:
    """
    Write every ``{path: content}`` or none: all temporary files first, then the renames.

    A failure (a full disk, a directory in the way) removes the temporary files and any file
    already renamed into place, and re-raises the ``OSError``.
    """
    temporaries: dict[Path, str] = {}
    done: list[Path] = []
    try:
        for path, content in files.items():
            path = Path(path)
            if path.is_dir():
                raise IsADirectoryError(21, 'Is a directory', str(path))
            temporaries[path] = _temporary_copy(path, content)
        for path, temporary in temporaries.items():
            os.replace(temporary, path)
            done.append(path)
    except BaseException:
        for temporary in temporaries.values():
            _remove(temporary)
        for path in done:
            _remove(path)
        raise


def write_json_atomic(path: str | os.PathLike, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically."""
    write_atomic(path, json.dumps(data, indent=2, allow_nan=False) + '\n')
