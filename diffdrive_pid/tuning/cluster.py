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
Episodes on a Ray cluster: a batch of (candidate x scenario) episodes split into tasks.

``RayCluster`` joins a running cluster (``address`` ``auto`` or ``HOST:PORT``) or starts a
local Ray instance sized to this machine. ``RayEvaluator`` scores a batch the way the local
problem would, chunk by chunk on the cluster's workers: on the core model the vectorised
kernel over all scenarios for a chunk of candidates (what ``RobustProblem`` runs locally) or
the plain kernel for one scenario; on MuJoCo one ``PlantEpisodeRunner`` per (scenario,
chunk). Every episode depends only on its gains and scenario, so the results are the local
ones bit for bit (tested). A worker keeps its runners between tasks (keyed by the
evaluator), so the scenarios and the compiled MJCF are sent and built once per worker.

A task whose worker dies is retried by Ray (``max_retries``); when the retries are spent the
batch raises ``StopOptimization('failed', ...)``, and the tuner writes the best result so far
and exits 1. ``stop.requested`` (SIGINT, SIGTERM, ...: ``stop.StopSignals``) is checked while
waiting; ``ray.init`` runs in ``stop.keep_handlers``, which puts back the handlers it replaced.
"""

from __future__ import annotations

import logging
import math
import os
import socket
from typing import Any, Sequence
import uuid

from diffdrive_pid.core.episode import EpisodeBatch
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.extras import import_extra
from diffdrive_pid.core.scenario import quote, Scenario
from diffdrive_pid.tuning.optimizers import StopOptimization
from diffdrive_pid.tuning.stop import keep_handlers
import numpy as np

CLUSTERS = ('none', 'ray')
DEFAULT_RETRIES = 3
CONNECT_TIMEOUT = 5.0  # s to reach --ray-address before saying nobody answers
WAIT_SLICE = 0.2  # s between stop checks while waiting for tasks
# Test hook: 'always' kills every task's worker; a file path kills the first task's worker
# only (the task creates the file), so Ray's retry can be seen to succeed.
_WORKER_RUNNERS: dict[tuple, Any] = {}  # in each worker: (evaluator id, index) -> runner


def add_cluster_arguments(parser, what: str) -> None:
    """Add ``--cluster none|ray`` and ``--ray-address`` to an executable's parser."""
    parser.add_argument('--cluster', default='none', metavar='none|ray',
                        help=f'ray: {what} as Ray tasks (default: none)')
    parser.add_argument('--ray-address', default='', metavar='auto|HOST:PORT',
                        help='with --cluster ray: join this cluster (default: start a local '
                             'Ray instance sized to the machine)')


def check_cluster(name: str, address: str = '') -> str:
    """Return ``name`` if it is ``none`` or ``ray`` and fits ``address``, else UsageError."""
    if name not in CLUSTERS:
        raise UsageError(f'unknown cluster {quote(name)} (known: {", ".join(CLUSTERS)})')
    if address and name != 'ray':
        raise UsageError('--ray-address needs --cluster ray')
    if name == 'ray':
        import_extra('ray')  # missing: one line before any output is made
    return name


class RayCluster:
    """A connection to Ray: joined (``address``) or a local instance started here."""

    def __init__(self, address: str = '', num_cpus: int | None = None,
                 max_retries: int = DEFAULT_RETRIES) -> None:
        ray = import_extra('ray')
        self.ray = ray
        self.max_retries = int(max_retries)
        self.address = address
        self._started = False
        if not ray.is_initialized():
            options: dict[str, Any] = {'include_dashboard': False, 'log_to_driver': False,
                                       'logging_level': logging.ERROR,
                                       'configure_logging': True}
            if address:
                _check_reachable(address)
                options['address'] = address
            else:  # 'local': a new instance even when a `ray start` cluster runs here
                options['address'] = 'local'
                options['num_cpus'] = num_cpus or os.cpu_count() or 1
            try:
                with keep_handlers():  # ray.init's SIGTERM handler would exit 15, unsaved
                    ray.init(**options)
            except ConnectionError as error:
                raise UsageError(f'--ray-address {quote(address)}: {str(error)[:160]}') from None
            self._started = True
        self.cpus = max(1, int(ray.cluster_resources().get('CPU', 1)))
        self._remote: dict = {}  # function -> its Ray remote function

    def close(self) -> None:
        """Disconnect (and stop the local instance if this object started it)."""
        if self._started and self.ray.is_initialized():
            self.ray.shutdown()
        self._started = False

    def nodes(self) -> int:
        """Return how many live nodes the cluster has."""
        return sum(1 for node in self.ray.nodes() if node.get('Alive'))

    def run_tasks(self, calls: Sequence[tuple], stop=None, function=None) -> list:
        """
        Run ``function(*call)`` (default ``_run_chunk``) for each call as a task.

        Results come back in the order of ``calls``; the function must be importable by the
        workers (a module-level function of the package).
        """
        ray = self.ray
        function = function or _run_chunk
        remote = self._remote.get(function)
        if remote is None:
            remote = self._remote[function] = ray.remote(max_retries=self.max_retries)(function)
        refs = [remote.remote(*call) for call in calls]
        pending = list(refs)
        try:
            while pending:
                if stop is not None and stop.requested:
                    raise _stopped(stop)
                _, pending = ray.wait(pending, num_returns=len(pending), timeout=WAIT_SLICE)
            return ray.get(refs)
        except (ray.exceptions.RayError, OSError) as error:
            if stop is not None and stop.requested:  # the signal reached Ray's processes too
                raise _stopped(stop) from None
            raise StopOptimization('failed', f'a Ray task failed after {self.max_retries} '
                                   f'retries: {_one_line(error)}') from None
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)


class RayEvaluator:
    """
    Scores batches on a ``RayCluster`` as the local problem would.

    ``scenarios`` with ``plant`` ``model`` and ``vectorised`` True: tasks of candidate chunks,
    each the vectorised kernel over every scenario; otherwise tasks of (scenario, chunk) on
    the plain kernel or MuJoCo. ``chunk`` candidates per task (default: the batch spread
    over twice the cluster's CPUs).
    """

    def __init__(self, cluster: RayCluster, scenarios: Sequence[Scenario], plant: str = 'model',
                 vectorised: bool = False, chunk: int | None = None, stop=None) -> None:
        self.cluster = cluster
        self.scenarios = list(scenarios)
        self.plant = plant
        self.vectorised = vectorised and plant == 'model'
        self.chunk = chunk
        self.stop = stop
        self.key = uuid.uuid4().hex
        self._scenarios_ref = cluster.ray.put(self.scenarios)
        self.tasks = 0

    def _chunks(self, n: int, per_row: int) -> list[slice]:
        size = self.chunk or max(1, math.ceil(n * per_row / (2 * self.cluster.cpus) / per_row))
        return [slice(start, min(n, start + size)) for start in range(0, n, size)]

    def cost_matrix(self, candidates) -> np.ndarray:
        """Return the (n_candidates, n_scenarios) costs (a batch of the search: stoppable)."""
        candidates = np.ascontiguousarray(np.atleast_2d(np.asarray(candidates, dtype=float)))
        n, n_scenarios = len(candidates), len(self.scenarios)
        out = np.empty((n, n_scenarios))
        if self.vectorised:
            chunks = self._chunks(n, n_scenarios)
            calls = [(self.key, self._scenarios_ref, -1, self.plant, candidates[c])
                     for c in chunks]
            for part, result in zip(chunks, self.run(calls)):
                out[part] = result['cost']
        else:
            chunks = self._chunks(n, 1)
            pairs = [(s, c) for s in range(n_scenarios) for c in chunks]
            calls = [(self.key, self._scenarios_ref, s, self.plant, candidates[c])
                     for s, c in pairs]
            for (s, part), result in zip(pairs, self.run(calls)):
                out[part, s] = result['cost']
        return out

    def records(self, gains) -> list[dict]:
        """Return the metrics record of one gain vector on every scenario (one task each)."""
        row = np.ascontiguousarray(np.atleast_2d(np.asarray(gains, dtype=float)))
        calls = [(self.key, self._scenarios_ref, s, self.plant, row)
                 for s in range(len(self.scenarios))]
        results = self.run(calls, stoppable=False)
        return [EpisodeBatch(metrics=metrics, traces=None).record(0) for metrics in results]

    def run(self, calls: Sequence[tuple], stoppable: bool = True) -> list:
        """
        Return ``_run_chunk(*call)`` of each call: Ray tasks, or here once a stop was asked.

        A stop (``self.stop.requested``) ends a ``stoppable`` call (a batch of the search)
        with ``StopOptimization('interrupted')``; any other call (the records of the best
        gains) is then scored in this process, the same bit for bit: the signal may have
        reached Ray's local processes too (a SIGTERM to the process group ends its GCS, and
        a call to a dead GCS blocks for a minute before Ray ends the process).
        """
        stop = self.stop
        if stop is None or not stop.requested:
            try:
                results = self.cluster.run_tasks(calls, stop)
                self.tasks += len(calls)
                return results
            except StopOptimization as stopped:
                if stoppable or stopped.reason != 'interrupted':
                    raise
        elif stoppable:
            raise _stopped(stop)
        return [_run_chunk(key, self.scenarios, index, plant, gains)
                for key, _, index, plant, gains in calls]

    def summary(self) -> dict:
        """Return what the summary records of the cluster's part in a run."""
        return {'kind': 'ray', 'cpus': self.cluster.cpus, 'tasks': self.tasks,
                'address': self.cluster.address or 'local'}

    def close(self) -> None:
        """Close the cluster connection (a local instance stops)."""
        self.cluster.close()

    def runner(self, index: int = 0) -> 'RayRunner':
        """Return an ``EpisodeRunner``-like runner of scenario ``index`` on the cluster."""
        return RayRunner(self, index)


class RayRunner:
    """``run(gains) -> EpisodeBatch`` of one scenario, its chunks as tasks (no traces)."""

    def __init__(self, evaluator: RayEvaluator, index: int) -> None:
        self.evaluator = evaluator
        self.index = index
        self.scenario = evaluator.scenarios[index]

    def run(self, gains, traces: bool = False, parallel: bool | None = None) -> EpisodeBatch:
        """Run one episode per row of ``gains`` on the cluster; ``traces`` must be False."""
        if traces:
            raise ValueError('RayRunner returns metrics only; run traces locally')
        evaluator = self.evaluator
        gains = np.ascontiguousarray(np.atleast_2d(np.asarray(gains, dtype=float)))
        chunks = evaluator._chunks(len(gains), 1)
        calls = [(evaluator.key, evaluator._scenarios_ref, self.index, evaluator.plant,
                  gains[c]) for c in chunks]
        # one row is a final record (the best gains of a stopped run too): not stoppable
        results = evaluator.run(calls, stoppable=len(gains) > 1)
        metrics = {key: np.concatenate([r[key] for r in results]) for key in results[0]}
        return EpisodeBatch(metrics=metrics, traces=None)

    def close(self) -> None:
        """Close the evaluator's cluster connection."""
        self.evaluator.close()


def _run_chunk(key: str, scenarios: list, index: int, plant: str, gains: np.ndarray) -> dict:
    """
    Score ``gains`` in a Ray worker (a task), keeping the runners per worker.

    Returns scenario ``index``'s metrics, or (``index`` -1) the cost matrix of the vectorised
    kernel over every scenario.
    """
    runner = _WORKER_RUNNERS.get((key, index))
    if runner is None:
        if index < 0:
            from diffdrive_pid.core.fast_episode import FastRunner
            runner = FastRunner(scenarios)
        else:
            from diffdrive_pid.physics import episode_runner
            runner = episode_runner(scenarios[index], plant, threads=1)
        if len(_WORKER_RUNNERS) > 64:  # runs come and go: forget the oldest
            _WORKER_RUNNERS.pop(next(iter(_WORKER_RUNNERS)))
        _WORKER_RUNNERS[(key, index)] = runner
    if index < 0:
        return {'cost': runner.run(gains, parallel=False)['cost']}
    return dict(runner.run(gains, parallel=False).metrics)


def node_id() -> str:
    """Return the Ray node this worker runs on (Ray's own id), or '' outside Ray."""
    try:
        import ray
        return ray.get_runtime_context().get_node_id() if ray.is_initialized() else ''
    except (ImportError, AttributeError, RuntimeError):
        return ''


def _check_reachable(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """
    Raise ``UsageError`` unless ``HOST:PORT`` accepts a TCP connection within ``timeout``.

    ``ray.init`` retries an unreachable address for ever; ``auto`` is left to Ray (it fails
    at once when no cluster runs on this machine).
    """
    if address == 'auto' or address.startswith('ray://'):
        return
    host, _, port = address.rpartition(':')
    if not host or not port.isdigit():
        raise UsageError(f'--ray-address must be auto or HOST:PORT, got {quote(address)}')
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as error:
        raise UsageError(f'--ray-address {quote(address)}: no Ray cluster answers there '
                         f'({error.strerror or error})') from None


def _stopped(stop) -> StopOptimization:
    """Return the ``StopOptimization`` of a stop request (``stop.StopSignals``)."""
    return StopOptimization('interrupted', getattr(stop, 'reason', None) or 'interrupted')


def _one_line(error: Exception) -> str:
    text = ' '.join(str(error).split())
    return text[:200] if text else type(error).__name__
