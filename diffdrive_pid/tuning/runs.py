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
The tuning run, ROS-free: algorithm settings, progress, stopping and the result files.

``TuningRun`` wires an optimizer (any of ``ALGORITHMS``) to a problem (any object with
``lower``, ``upper`` and ``evaluate``), reports progress to callbacks, honours a stop request
within one iteration (or one evaluation, for problems that check it) and writes
``gains.yaml`` and ``summary.json`` atomically. ``summary.json`` gives the seven gains the
controller runs with (``best_gains``, named by ``gain_names``; ``k_lat`` is the searched one
or the scenario's ``controller.lateral_gain``) and the ``search`` (variables and bounds).
"""

from __future__ import annotations

from dataclasses import asdict, replace
import datetime
import fcntl
import json
import os
from pathlib import Path
import platform
import time
from typing import Any, Callable, Sequence

from diffdrive_pid import __version__
from diffdrive_pid.core.control import ALL_GAIN_NAMES
from diffdrive_pid.core.errors import RunFailure, UsageError
from diffdrive_pid.core.files import write_files_atomic
from diffdrive_pid.core.gains import gains_parameters
from diffdrive_pid.core.scenario import config_dir, read_yaml, Scenario
from diffdrive_pid.tuning.optimizers import ALGORITHMS, IterationRecord, OptimizationResult
from diffdrive_pid.tuning.optimizers.base import settings_from_dict
from diffdrive_pid.tuning.search import full_gains
from diffdrive_pid.tuning.stop import StopSignals
import numpy as np
import yaml

BACKENDS = ('model', 'graph')
LOCK_FILE = '.diffdrive_pid.lock'  # in an output folder while a run writes there (its pid)
RUN_FILES = ('gains.yaml', 'gains.uncertified.yaml', 'summary.json', 'run.mcap',
             'certificate.json', 'certificate.md', 'certificate.html')  # a run's files
# The setting that --iterations and --population set, per algorithm (none: not applicable).
ITERATION_KEYS = {'ga': 'generations', 'abc': 'cycles'}
POPULATION_KEYS = {'ga': 'population', 'abc': 'colony_size', 'cmaes': 'popsize',
                   'de': 'popsize', 'pso': 'popsize', 'random': 'batch_size'}


def algorithm_settings(algorithm: str, config_file: str | None = None,
                       iterations: int | None = None, population: int | None = None,
                       evaluations: int | None = None,
                       warm_start: Sequence[float] | None = None) -> Any:
    """
    Return the settings of ``algorithm`` from ``config/<algo>.yaml`` (or a file) and flags.

    ``iterations`` (GA and ABC only) and ``population`` set the algorithm's own key (see
    ``ITERATION_KEYS``, ``POPULATION_KEYS``); ``evaluations`` is the exact budget (0: the
    algorithm's default) and ``warm_start`` the six (or seven, ``k_lat`` last) gains to start
    from. ``None`` keeps the file's value. Raises ``UsageError`` for a flag the algorithm has
    no use for, or a value it cannot run with.
    """
    if algorithm not in ALGORITHMS:
        raise UsageError(f'unknown algorithm {algorithm!r} (known: {", ".join(ALGORITHMS)})')
    _, settings_class = ALGORITHMS[algorithm]
    path = Path(config_file) if config_file else config_dir() / f'{algorithm}.yaml'
    settings = settings_from_dict(settings_class, read_yaml(path), str(path))
    if iterations is not None:
        if algorithm not in ITERATION_KEYS:
            raise UsageError(f'--iterations is for {" and ".join(ITERATION_KEYS)}; {algorithm} '
                             'has a budget in episodes: use --evaluations')
        if evaluations:
            raise UsageError('--iterations and --evaluations do not mix: with a budget in '
                             'episodes the iterations do not end the run')
        settings = replace(settings, **{ITERATION_KEYS[algorithm]: int(iterations)})
    if population is not None:
        if algorithm not in POPULATION_KEYS:
            raise UsageError(f'--population does not apply to {algorithm}')
        settings = replace(settings, **{POPULATION_KEYS[algorithm]: int(population)})
    if evaluations is not None:
        settings = replace(settings, evaluations=int(evaluations))
    if warm_start is not None:
        settings = replace(settings, warm_start=tuple(float(g) for g in warm_start))
    settings.check()
    return settings


def default_output_dir(*words: str) -> Path:
    """
    Return a new ``runs/<date-time>-<words>`` folder name under the current directory.

    A folder of that name that already exists gets a ``-2``, ``-3``, ... suffix instead, so
    runs started within the same second never share a folder.
    """
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    base = Path('runs') / '-'.join((stamp,) + words)
    candidate, number = base, 1
    while candidate.exists():
        number += 1
        candidate = base.with_name(f'{base.name}-{number}')
    return candidate


def prepare_output_dir(path: str | os.PathLike) -> Path:
    """Create the output folder and prove it is writable, or raise ``UsageError``."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f'output folder {path} exists and is not a folder')
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / '.write-test'
        probe.write_text('')
        probe.unlink()
    except OSError as error:
        raise UsageError(f'output folder {path} is not writable: {error.strerror}') from None
    return path


def prepare_run_dir(path: str | os.PathLike, overwrite: bool = False,
                    files: Sequence[str] = RUN_FILES, what: str = 'a run') -> Path:
    """
    Return a writable folder for a run (``prepare_output_dir``), locked, or raise ``UsageError``.

    The folder is locked for this process (``lock_output_dir``) until ``release_output_dir``
    or its exit: a second run on it is refused while the first one runs. A folder that holds
    a previous run's ``files`` is refused, unless ``overwrite``: then those files are removed
    now, so that no file of the previous run is left beside this run's. A directory in the
    place of one of them is always refused. ``what`` names the previous run in the error.
    """
    path = Path(path)
    in_the_way = [name for name in files if (path / name).is_dir()]
    if in_the_way:
        raise UsageError(f'output folder {path} holds a directory named '
                         f'{", ".join(in_the_way)}, where the run writes a file')
    prepare_output_dir(path)
    lock_output_dir(path)
    try:
        previous = [name for name in files if (path / name).exists()]
        if previous and not overwrite:
            raise UsageError(f'output folder {path} already holds {what} '
                             f'({", ".join(previous)}): choose another --output, or pass '
                             '--overwrite to replace it')
        try:
            for name in previous:
                (path / name).unlink()
        except OSError as error:
            raise UsageError(f'cannot remove the previous run in {path}: '
                             f'{error.strerror}') from None
    except UsageError:
        release_output_dir(path)
        raise
    return path


_LOCKS: dict[Path, int] = {}  # folder (resolved) -> the open lock file this process holds


def lock_output_dir(path: str | os.PathLike) -> None:
    """
    Lock the output folder ``path`` for this process, or raise ``UsageError`` naming the holder.

    ``fcntl.flock`` on ``LOCK_FILE`` in the folder, which holds the holder's pid: the kernel
    drops the lock with the process that holds it, so a killed run leaves no lock (only the
    file, which the next run takes over). Locking a folder this process holds is a no-op.
    """
    folder = Path(path).resolve()
    if folder in _LOCKS:
        return
    lock = folder / LOCK_FILE
    while True:
        try:
            descriptor = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            raise UsageError(f'output folder {path}: cannot create its lock file: '
                             f'{error.strerror}') from None
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            holder = os.pread(descriptor, 32, 0).decode(errors='replace').strip()
            os.close(descriptor)
            if isinstance(error, BlockingIOError):
                who = f'pid {holder}' if holder.isdigit() else 'a process that is starting'
                raise UsageError(f'output folder {path} is in use by another run ({who}): '
                                 'wait for it to end, or choose another --output') from None
            raise UsageError(f'output folder {path}: cannot lock it: {error.strerror}') from None
        try:  # the file we locked may have been removed by a holder that just ended
            here = os.stat(lock)
            mine = os.fstat(descriptor)
            if (here.st_dev, here.st_ino) == (mine.st_dev, mine.st_ino):
                break
        except FileNotFoundError:
            pass
        os.close(descriptor)
    os.ftruncate(descriptor, 0)
    os.pwrite(descriptor, f'{os.getpid()}\n'.encode(), 0)
    _LOCKS[folder] = descriptor


def release_output_dir(path: str | os.PathLike) -> None:
    """Remove the lock file of ``path`` and release its lock, if this process holds it."""
    folder = Path(path).resolve()
    descriptor = _LOCKS.pop(folder, None)
    if descriptor is None:
        return
    try:
        os.unlink(folder / LOCK_FILE)  # while locked: no other run holds this file
    except OSError:
        pass
    os.close(descriptor)


ProgressCallback = Callable[[IterationRecord, np.ndarray, float], None]


class TuningRun:
    """One optimizer run over one problem, with progress callbacks and a stop flag."""

    def __init__(self, algorithm: str, settings: Any, seed: int, problem: Any,
                 stop: StopSignals | None = None) -> None:
        optimizer_class, _ = ALGORITHMS[algorithm]
        self.algorithm = algorithm
        self.settings = settings
        self.seed = int(seed)
        self.problem = problem
        self.optimizer = optimizer_class(settings, seed=self.seed)
        self.stop = stop or StopSignals()
        self.progress: list[ProgressCallback] = []
        self.wall_time = 0.0

    def run(self) -> OptimizationResult:
        """Run the optimizer; a stop request ends it with the best point so far."""
        start = time.perf_counter()

        def callback(record: IterationRecord, best_x: np.ndarray) -> None:
            elapsed = time.perf_counter() - start
            for report in self.progress:
                report(record, best_x, elapsed)
            self.stop.check()

        result = self.optimizer.minimize(self.problem, callback)
        if self.stop.requested and result.status != 'failed':
            result.status, result.message = 'interrupted', self.stop.reason
        self.wall_time = time.perf_counter() - start
        return result


def summary(run: TuningRun, result: OptimizationResult, scenario: Scenario, backend: str,
            metrics: dict | None, extra: dict | None = None) -> dict:
    """
    Return the ``summary.json`` object of a finished (or stopped) run.

    ``best_gains`` are the seven ``gain_names`` (``k_lat`` the scenario's unless searched);
    ``search`` names the searched variables and their bounds (the problem's).
    """
    finite = bool(np.all(np.isfinite(result.best_x)))
    lower = np.asarray(run.problem.lower, dtype=float)
    upper = np.asarray(run.problem.upper, dtype=float)
    data = {
        'algorithm': run.algorithm,
        'backend': backend,
        'seed': run.seed,
        'status': result.status,
        'interrupted': result.status == 'interrupted',
        'message': result.message,
        'evaluations': result.evaluations,
        'wall_time_s': run.wall_time,
        'best_gains': (full_gains(result.best_x, scenario.controller.lateral_gain)
                       if finite else None),
        'gain_names': list(ALL_GAIN_NAMES),
        'search': {'variables': list(ALL_GAIN_NAMES[:lower.size]), 'lower': lower.tolist(),
                   'upper': upper.tolist()},
        'best_cost': result.best_cost if np.isfinite(result.best_cost) else None,
        'metrics': metrics,
        'scenario': scenario.to_dict(),
        'settings': asdict(run.settings),
        'history': [asdict(record) for record in result.history],
        'versions': {'diffdrive_pid': __version__, 'python': platform.python_version(),
                     'numpy': np.__version__},
    }
    if extra:
        data.update(extra)
    return data


def write_results(output: Path, gains: np.ndarray, summary_data: dict,
                  controller: dict, more_files: dict | None = None) -> None:
    """
    Write the gains file (when there are gains), ``summary.json`` and ``more_files``: all or none.

    The gains file is ``summary_data['gains_file']``: ``gains.yaml``, or
    ``gains.uncertified.yaml`` (with the failed checks in its header) when the run was asked
    to certify its gains and they did not pass. A failure (e.g. a full disk) leaves none and
    raises ``RunFailure`` with one line.
    """
    files = {}
    if summary_data['best_gains'] is not None:
        name = summary_data.get('gains_file') or 'gains.yaml'
        text = ('# Best gains of a diffdrive_pid tuner run; load with\n'
                f'#   --ros-args --params-file {name}\n')
        certificate = summary_data.get('certificate')
        if certificate is not None and certificate['verdict'] != 'pass':
            text += ''.join(f'# NOT CERTIFIED: {line}\n' for line in certificate['failed'])
        metrics = summary_data.get('metrics')
        if metrics is not None and metrics['diverged']:
            text += ('# WARNING: every candidate diverged; these are the least bad gains, and '
                     f'they diverge at t = {metrics["t_diverged"]:g} s.\n')
        text += yaml.safe_dump(gains_parameters(gains, controller), sort_keys=False)
        files[output / name] = text
    files[output / 'summary.json'] = json.dumps(summary_data, indent=2, allow_nan=False) + '\n'
    files.update({output / key: value for key, value in (more_files or {}).items()})
    try:
        write_files_atomic(files)
    except OSError as error:
        raise RunFailure(f'cannot write the results to {output}: '
                         f'{error.strerror or error}; none of '
                         f'{", ".join(path.name for path in files)} was written') from None
