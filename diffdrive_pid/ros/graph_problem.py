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
The tuning problem on the live node graph: each candidate is one episode through ROS.

For every gain vector the ``EpisodeClient`` sets the controller's gains, resets controller and
simulator and scores the episode from ``/tracking_error``; the cost is the core's
``record_cost``, so a candidate costs the same (to 1e-9 relative) on the graph as on the model.
``inprocess=True`` starts the simulator, controller and trajectory nodes in this process on
one executor with the tuner node, under a namespace of their own; otherwise any running graph
that speaks the same topics and services is used.
"""

from __future__ import annotations

import itertools
import os
import sys
from typing import Any, Mapping, Sequence

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import GAIN_BOUNDS
from diffdrive_pid.core.metrics import record_cost
from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.ros.graph import (DuplicateGraph, EpisodeClient, EpisodeInterrupted, GraphError,
                                     InProcessGraph, namespace_options)
from diffdrive_pid.ros.node_support import make_executor
from diffdrive_pid.tuning.backends import Backend
from diffdrive_pid.tuning.optimizers import StopOptimization
from diffdrive_pid.tuning.search import problem_bounds
import numpy as np
import rclpy

MAX_NOTES = 10  # distinct episode notes kept for the summary
START_TIMEOUT = 10.0  # seconds to find the graph's nodes before naming the missing one
# An in-process graph lives under a namespace of its own (``/clock`` included), so it cannot
# talk to another graph on the same ROS domain.
INPROCESS_NAMESPACE = f'/diffdrive_pid_tuner_{os.getpid()}'
_CLIENTS = itertools.count()  # numbers the client nodes this process makes


class GraphProblem:
    """
    Scores gain vectors ``[kp1, ki1, kd1, kp2, ki2, kd2]`` by episodes on node graphs.

    A candidate may have a seventh gain, ``k_lat`` (the controller's ``lateral_gain``,
    ``EpisodeClient.set_gains``); with six the scenario's is used.

    One graph by default: the running one (root names), or with ``inprocess`` one started
    here. ``namespaces`` names several running graphs (each under its own namespace, its
    ``/clock`` remapped there, or on its own machine: DDS carries it), and ``inprocess`` with
    ``count`` K starts K graphs here; a batch is then scored in waves of one candidate per
    graph, the episodes of a wave running at once. Each episode depends only on its gains and
    scenario, so the costs are those of one graph. ``abort_cross_track`` (m): episodes are
    ended where their cross-track error passes it (``EpisodeClient``; safe tuning). ``nodes``:
    the running graphs' node names by role where renamed (``EpisodeClient``).
    """

    def __init__(self, node, scenario: Scenario, lower: float | np.ndarray = GAIN_BOUNDS[0],
                 upper: float | np.ndarray = GAIN_BOUNDS[1],
                 stop: Any = None, inprocess: bool = False, episode_timeout: float = 60.0,
                 stall_timeout: float = 5.0, plant: str = 'model',
                 namespaces: Sequence[str] = (), count: int = 1,
                 abort_cross_track: float | None = None,
                 nodes: Mapping[str, str] | None = None) -> None:
        self.scenario = scenario
        self.lower, self.upper = problem_bounds(lower, upper)  # 6, or 7 with k_lat
        self.n_var = self.lower.size
        self.stop = stop
        self.graphs: list[InProcessGraph] = []
        self.clients: list[EpisodeClient] = []
        self._client_nodes = []
        options = {'timeout': episode_timeout, 'stall_timeout': stall_timeout, 'stop': stop,
                   'abort_cross_track': abort_cross_track}
        if inprocess:
            self.executor = make_executor()
            self.executor.add_node(node)
            for k in range(max(1, count)):
                suffix = f'_{k}' if count > 1 else ''
                graph = InProcessGraph(scenario, quiet=True, executor=self.executor,
                                       namespace=INPROCESS_NAMESPACE + suffix, plant=plant)
                self.graphs.append(graph)
                self.clients.append(graph.client(**options))
        else:
            self.executor = make_executor()
            self.executor.add_node(node)
            options['nodes'] = nodes  # renamed nodes of the running graphs
            if not namespaces:
                self.clients.append(EpisodeClient(node, scenario, executor=self.executor,
                                                  **options))
            for k, namespace in enumerate(namespaces):
                # a name of its own: a client node named as one that just left the graph
                # lost samples on it (measured with bench_cluster.py (d))
                client_node = rclpy.create_node(f'tuner_client_{os.getpid()}_{next(_CLIENTS)}',
                                                context=node.context,
                                                **namespace_options(namespace))
                self._client_nodes.append(client_node)
                self.clients.append(EpisodeClient(client_node, scenario,
                                                  executor=self.executor, **options))
        self.graph = self.graphs[0] if self.graphs else None
        self.client = self.clients[0]
        self.final_gains = None  # what close() leaves on running graphs' controllers
        self.samples = 0
        self.seconds = 0.0
        self.notes: list[str] = []  # what episodes received that the metrics do not show
        self.noted_episodes = 0
        self._best_cost = np.inf
        self._best_records: dict[tuple, dict] = {}  # the records of the lowest cost so far
        for k, client in enumerate(self.clients):
            try:
                client.wait_for_graph(timeout=START_TIMEOUT)
            except EpisodeInterrupted as error:  # SIGINT or SIGTERM while waiting: not bad input
                self.close()
                raise StopOptimization('interrupted', str(error)) from None
            except GraphError as error:
                self.close()
                where = f' (graph {namespaces[k]})' if namespaces else ''
                raise UsageError(f'--backend graph{where}: {error}') from None

    def _account(self, client: EpisodeClient) -> None:
        self.samples += len(client.last_traces['t'])
        self.seconds += client.last_episode['wall_time']
        for note in client.last_episode.get('notes', ()):
            self.noted_episodes += 1
            if len(self.notes) < MAX_NOTES and note not in self.notes:
                self.notes.append(note)

    def episode(self, gains, check_stop: bool = True) -> dict:
        """Run one episode; a graph fault stops the optimizer with status ``failed``."""
        return self.wave([gains], check_stop)[0]

    def wave(self, candidates, check_stop: bool = True) -> list[dict]:
        """Run at most one episode per graph at once; returns their records in order."""
        if check_stop and self.stop is not None:
            self.stop.check()
        clients = self.clients[:len(candidates)]
        try:
            for client, gains in zip(clients, candidates):
                client.start([float(g) for g in gains])
            records = [client.finish() for client in clients]
        except EpisodeInterrupted as error:  # SIGINT or SIGTERM during the episode
            raise StopOptimization('interrupted', str(error)) from None
        except DuplicateGraph as error:  # found late: the episodes so far may be mixed too
            raise UsageError(f'--backend graph: {error}; nothing written, since the episodes '
                             'so far may have mixed two graphs') from None
        except GraphError as error:
            raise StopOptimization('failed', str(error)) from None
        for client in clients:
            self._account(client)
        return records

    def evaluate(self, candidates: np.ndarray) -> np.ndarray:
        """Cost per row: waves of one episode per graph."""
        t_end = self.scenario.trajectory.t_end
        costs = []
        width = len(self.clients)
        for start in range(0, len(candidates), width):
            wave = candidates[start:start + width]
            for gains, record in zip(wave, self.wave(wave)):
                costs.append(record_cost(record, t_end))
                if costs[-1] < self._best_cost:
                    self._best_cost, self._best_records = costs[-1], {}
                if costs[-1] == self._best_cost:
                    self._best_records[tuple(float(g) for g in gains)] = record
        return np.array(costs)

    def metrics(self, gains) -> dict:
        """
        Return the ``evaluate --json`` object of ``gains``.

        The record of the episode that scored them when they are among the best so far (so a
        stopped run needs no more episodes), else that of one more episode, run even after a
        stop request.
        """
        record = self._best_records.get(tuple(float(g) for g in gains))
        return dict(record) if record is not None else self.episode(gains, check_stop=False)

    def use(self, scenario: Scenario) -> None:
        """Run the next episodes on ``scenario`` (pushed to the graph's nodes if it changed)."""
        if scenario == self.scenario:
            return
        try:
            for client in self.clients:
                client.configure(scenario)
        except GraphError as error:
            raise StopOptimization('failed', str(error)) from None
        self.scenario = scenario
        self._best_cost, self._best_records = np.inf, {}  # the records are per scenario

    def views(self, scenarios) -> list['GraphScenarioView']:
        """Return one per-scenario problem for each of ``scenarios``, all on this graph."""
        return [GraphScenarioView(self, scenario) for scenario in scenarios]

    @property
    def steps_per_second(self) -> float | None:
        """Return the samples collected per wall second of episodes so far (the lockstep rate)."""
        return self.samples / self.seconds if self.seconds > 0 else None

    def close(self) -> None:
        """
        Stop the clients, the in-process graphs and the executor made here (once).

        Running graphs get their controllers' gains back (the gains they had before the first
        episode), or ``final_gains`` when they are set (``tuner --set-best``); a controller
        that cannot be reached any more is a warning on stderr.
        """
        if getattr(self, '_closed', False):
            return
        self._closed = True
        if not self.graphs:
            for client in self.clients:
                if client.original_gains is None:
                    continue
                where = client.controller_name
                try:
                    gains = client.restore_gains(self.final_gains)
                    what = 'the best' if self.final_gains is not None else 'its own'
                    print(f'tuner: {where} has {what} gains again: '
                          f'{" ".join(f"{g:g}" for g in gains)}', file=sys.stderr, flush=True)
                except (GraphError, ValueError) as error:
                    print(f'tuner: warning: could not set the gains of {where} back: {error}',
                          file=sys.stderr, flush=True)
        for client in self.clients:
            client.close()
        for graph in self.graphs:
            graph.close()
        for node in self._client_nodes:
            node.destroy_node()
        self.graphs, self.graph = [], None
        self.executor.shutdown()


class GraphScenarioView:
    """One scenario of a set on a shared ``GraphProblem``: the graph is reconfigured first."""

    def __init__(self, graph: GraphProblem, scenario: Scenario) -> None:
        self.graph = graph
        self.scenario = scenario

    def evaluate(self, candidates: np.ndarray) -> np.ndarray:
        """Return the cost per row on this view's scenario."""
        self.graph.use(self.scenario)
        return self.graph.evaluate(candidates)

    def metrics(self, gains) -> dict:
        """Return the ``evaluate --json`` object of ``gains`` on this view's scenario."""
        self.graph.use(self.scenario)
        return self.graph.metrics(gains)

    def close(self) -> None:
        """Close the shared graph problem."""
        self.graph.close()


class GraphBackend(Backend):
    """The node-graph backend: candidates scored by episodes on one or several graphs."""

    name = 'graph'

    def __init__(self, problem, graph: GraphProblem) -> None:
        super().__init__(problem, resources=[graph])
        self.graph = graph

    def summary(self) -> dict:
        """Return the graph's lockstep rate (one scenario) and its episodes' notes."""
        out = super().summary()
        if self.problem is self.graph:
            out['graph_samples_per_second'] = self.graph.steps_per_second
        if self.graph.notes:
            out['graph_notes'] = {'episodes': self.graph.noted_episodes,
                                  'notes': list(self.graph.notes)}
        return out

    def episode_client(self):
        """Return the graph's own client (one scenario; a set records on a graph of its own)."""
        if self.problem is not self.graph:
            return None
        return self.graph.client, self.graph.executor

    def put_back(self, gains) -> None:
        """Leave ``gains`` on the running graphs' controllers when the backend closes."""
        self.graph.final_gains = list(gains)


__all__ = ['GraphBackend', 'GraphProblem', 'GraphScenarioView']
