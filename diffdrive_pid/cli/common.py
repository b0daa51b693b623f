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

"""Shared plumbing of the executables: argument errors and exit codes, atomic writes."""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import sys
import tempfile
from typing import Any, Callable, NoReturn, Sequence

from diffdrive_pid.core.control import GAIN_NAMES
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.scenario import config_dir, read_yaml

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


def print_error(message: str) -> None:
    """Print ``<prog>: error: message`` on stderr."""
    print(f'{Path(sys.argv[0]).name}: error: {message}', file=sys.stderr, flush=True)


def fail(message: str) -> NoReturn:
    """Print ``<prog>: error: message`` on stderr and exit with status 2."""
    print_error(message)
    sys.exit(EXIT_USAGE)


class ArgumentParser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line and exit status 2."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        """Take the usual arguments; reST literals in the texts are shown plain."""
        for key in ('description', 'epilog'):
            if kwargs.get(key):
                kwargs[key] = kwargs[key].replace('``', '')
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        """Report a bad command line in one line."""
        fail(message)


def run_main(function: Callable[[], int | None]) -> int:
    """Call an executable's body; a ``UsageError`` becomes one line on stderr and exit 2."""
    try:
        return int(function() or 0)
    except UsageError as error:
        fail(str(error))
    except BrokenPipeError:
        return 1


def ros_args_split(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split ``argv`` into our arguments and the ``--ros-args ...`` tail."""
    argv = list(argv)
    if '--ros-args' in argv:
        index = argv.index('--ros-args')
        return argv[:index], argv[index:]
    return argv, []


def check_gains(values: Sequence[Any], where: str = 'gains') -> list[float]:
    """Return six finite, non-negative gains or raise ``UsageError``."""
    if len(values) != len(GAIN_NAMES):
        raise UsageError(f'{where}: expected 6 gains ({" ".join(GAIN_NAMES)}), got {len(values)}')
    gains = []
    for name, value in zip(GAIN_NAMES, values):
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise UsageError(f'{where}: {name} is not a number: {value!r}') from None
        if not math.isfinite(number):
            raise UsageError(f'{where}: {name} must be finite, got {value}')
        if number < 0:
            raise UsageError(f'{where}: {name} must be >= 0, got {value}')
        gains.append(number)
    return gains


def paper_gains(which: str) -> list[float]:
    """Return the published gains: ``ga`` (Table 3) or ``abc`` (Table 5)."""
    table = read_yaml(config_dir() / 'paper_gains.yaml')
    if which not in table:
        raise UsageError(f'unknown published gains {which!r} (known: {", ".join(table)})')
    return check_gains(table[which], f'paper gains {which}')


def gains_from_parameter_file(path: str | os.PathLike) -> list[float]:
    """Read the six gains from a controller parameter file (as the tuner writes it)."""
    data = read_yaml(path)
    try:
        params = data['controller']['ros__parameters']
        values = [params['velocity'][g] for g in ('kp', 'ki', 'kd')]
        values += [params['azimuth'][g] for g in ('kp', 'ki', 'kd')]
    except (KeyError, TypeError):
        raise UsageError(f'{path}: not a controller parameter file (expected controller: '
                         'ros__parameters: velocity/azimuth: {kp, ki, kd})') from None
    return check_gains(values, str(path))


def gains_parameters(gains: Sequence[float], distance_error: str | None = None) -> dict:
    """Return the controller parameter file structure for ``gains``."""
    params: dict[str, Any] = {
        'velocity': dict(zip(('kp', 'ki', 'kd'), map(float, gains[:3]))),
        'azimuth': dict(zip(('kp', 'ki', 'kd'), map(float, gains[3:]))),
    }
    if distance_error is not None:
        params['distance_error'] = distance_error
    return {'controller': {'ros__parameters': params}}


def write_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.')
    try:
        with os.fdopen(descriptor, 'w') as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # mkstemp makes it private; use the usual mode
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def write_json_atomic(path: str | os.PathLike, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically."""
    write_atomic(path, json.dumps(data, indent=2, allow_nan=False) + '\n')
