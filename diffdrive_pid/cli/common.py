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

"""Shared plumbing of the executables: argument parsing, one-line errors, exit codes."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
from typing import Any, Callable, NoReturn, Sequence, TextIO

from diffdrive_pid.core.errors import (EXIT_FAILED, EXIT_INTERRUPTED, EXIT_USAGE,  # noqa: F401
                                       RunFailure, UsageError)


def add_preset_option(parser: argparse.ArgumentParser, default: str | None = 'default',
                      what: str = 'scenario preset') -> None:
    """Add ``--preset`` naming the presets shipped in ``config/presets``."""
    from diffdrive_pid.core.scenario import presets
    shown = "the running graph's scenario" if default is None else default
    parser.add_argument('--preset', default=default, metavar='PRESET',
                        help=f'{what}: {" | ".join(presets())} (default: {shown})')


def one_prefix(message: str, label: str) -> str:
    """
    Return ``message`` without the prefixes its line already has: ``<prog>: <label>: ``.

    A node names itself in its messages (``controller: velocity.kp must be >= 0``, so that a
    renamed one, or one of three in a process, is told apart); under the executable of the
    same name that is the program's name again, as is a message that repeats ``error:``.
    """
    program = Path(sys.argv[0]).name
    own = {program, program.split()[-1] if program.split() else program, label}
    head, separator, rest = message.partition(': ')
    while separator and head in own:
        message = rest
        head, separator, rest = message.partition(': ')
    return message


def add_node_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--simulator-node``, ``--controller-node``, ``--trajectory-node``: renamed nodes."""
    from diffdrive_pid.records.names import NODES
    for role in NODES:
        parser.add_argument(f'--{role}-node', default=role, metavar='NAME',
                            help=f"the running {role} node's name, if renamed with -r "
                                 f'__node:=NAME (relative to -r __ns:=, or absolute; default: '
                                 f'{role})')


def node_arguments(args: argparse.Namespace) -> dict[str, str]:
    """Return the names ``add_node_arguments`` took, by role (``{'simulator': 'sim2', ...}``)."""
    from diffdrive_pid.records.names import NODES
    return {role: getattr(args, f'{role}_node') for role in NODES}


def print_error(message: str) -> None:
    """Print ``<prog>: error: message`` on stderr (each prefix once: ``one_prefix``)."""
    print(f'{Path(sys.argv[0]).name}: error: {one_prefix(message, "error")}',
          file=sys.stderr, flush=True)


def print_warning(message: str) -> None:
    """Print ``<prog>: warning: message`` on stderr (each prefix once: ``one_prefix``)."""
    print(f'{Path(sys.argv[0]).name}: warning: {one_prefix(message, "warning")}',
          file=sys.stderr, flush=True)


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


def _ros_usage_errors() -> tuple[type, ...]:
    """Return rclpy's exceptions for bad ``--ros-args`` and parameter values, if loaded."""
    if 'rclpy' not in sys.modules:
        return ()
    from rclpy.exceptions import ParameterException
    from rclpy.impl.implementation_singleton import rclpy_implementation
    return ParameterException, rclpy_implementation.RCLError


class ClosedStdout:
    """
    ``sys.stdout`` that outlives its reader: after a broken pipe it writes to /dev/null.

    A run whose stdout is a pipe the reader has closed (``tuner ... | head -1``) goes on to
    its end and writes its files; ``broken`` tells the exit that the output was cut.
    """

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.broken = False

    def _closed(self) -> None:
        self.broken = True
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, self.stream.fileno())  # the buffered rest goes there too
        finally:
            os.close(devnull)

    def write(self, text: str) -> int:
        """Write ``text``, or drop it once the reader has gone."""
        try:
            return self.stream.write(text)
        except BrokenPipeError:
            self._closed()
            return len(text)

    def flush(self) -> None:
        """Flush, or drop the buffered text once the reader has gone."""
        try:
            self.stream.flush()
        except BrokenPipeError:
            self._closed()
            self.stream.flush()

    def __getattr__(self, name: str) -> Any:
        """Return the wrapped stream's attribute (``encoding``, ``isatty``, ...)."""
        return getattr(self.stream, name)


def run_main(function: Callable[[], int | None]) -> int:
    """
    Call an executable's body and turn expected failures into one line on stderr.

    A ``UsageError`` or rclpy's rejection of ``--ros-args`` or of a parameter value exits 2;
    a ``RunFailure`` (e.g. the node graph stopped answering) exits 1; a Ctrl-C before the
    executable took over SIGINT (``stop.StopSignals``) exits 130 without a traceback.

    A stdout whose reader has gone (a broken pipe: ``tuner ... | head -1``) does not end the
    run: the rest of the output is dropped, the run writes its files, and an otherwise
    successful exit is 1 with one line on stderr. Not SIGPIPE's default (a silent death at the
    first line, with nothing written): a tuner's results are its files, not its stdout.
    """
    if sys.stdout is None or isinstance(sys.stdout, ClosedStdout):
        return _run_main(function)
    stdout = sys.stdout = ClosedStdout(sys.stdout)
    try:
        status = _run_main(function)
    finally:
        if not stdout.stream.closed:  # what print() buffered: a reader gone now is seen here
            stdout.flush()
        sys.stdout = stdout.stream
    if stdout.broken and status == 0:
        print_error('standard output was closed by its reader (broken pipe): the rest of the '
                    'output was dropped, the run went on to its end')
        return EXIT_FAILED
    return status


def _run_main(function: Callable[[], int | None]) -> int:
    try:
        return int(function() or 0)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except UsageError as error:
        fail(str(error))
    except RunFailure as error:
        print_error(str(error))
        return EXIT_FAILED
    except BrokenPipeError:  # stderr's reader has gone: nothing more can be said
        return EXIT_FAILED
    except Exception as error:
        if isinstance(error, _ros_usage_errors()):
            fail(str(error).split(', at /')[0])
        raise


def ros_args_split(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split ``argv`` into our arguments and the ``--ros-args ...`` tail."""
    argv = list(argv)
    if '--ros-args' in argv:
        index = argv.index('--ros-args')
        return argv[:index], argv[index:]
    return argv, []
