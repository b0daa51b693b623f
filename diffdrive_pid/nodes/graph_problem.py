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

import os
import sys
from typing import Any

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.metrics import record_cost
from diffdrive_pid.core.optimizers import StopOptimization
from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.nodes.graph import (EpisodeClient, EpisodeInterrupted, GraphError,
                                       InProcessGraph)
from diffdrive_pid.nodes.node_support import make_executor
import numpy as np

START_TIMEOUT = 10.0  # seconds to find the graph's nodes before naming the missing one
# An in-process graph lives under a namespace of its own (``/clock`` included), so it cannot
# talk to another graph on the same ROS domain.
INPROCESS_NAMESPACE = f'/diffdrive_pid_tuner_{os.getpid()}'


class GraphProblem:
    """Scores gain vectors ``[kp1, ki1, kd1, kp2, ki2, kd2]`` by episodes on the node graph."""

    n_var = 6

    def __init__(self, node, scenario: Scenario, lower: float = 0.0, upper: float = 200.0,
                 stop: Any = None, inprocess: bool = False, episode_timeout: float = 60.0,
                 stall_timeout: float = 5.0) -> None:
        self.scenario = scenario
        self.lower = np.full(self.n_var, float(lower))
        self.upper = np.full(self.n_var, float(upper))
        self.stop = stop
        self.graph = None
        if inprocess:
            self.graph = InProcessGraph(scenario, quiet=True, namespace=INPROCESS_NAMESPACE)
            self.graph.add_node(node)
            self.executor = self.graph.executor
            self.client = self.graph.client(timeout=episode_timeout,
                                            stall_timeout=stall_timeout, stop=stop)
        else:
            self.executor = make_executor()
            self.executor.add_node(node)
            self.client = EpisodeClient(node, scenario, executor=self.executor,
                                        timeout=episode_timeout, stall_timeout=stall_timeout,
                                        stop=stop)
        self.final_gains = None  # what close() leaves on a running graph's controller
        self.samples = 0
        self.seconds = 0.0
        self._best_cost = np.inf
        self._best_records: dict[tuple, dict] = {}  # the records of the lowest cost so far
        try:
            self.client.wait_for_graph(timeout=START_TIMEOUT)
        except EpisodeInterrupted as error:  # SIGINT or SIGTERM while waiting: not bad input
            self.close()
            raise StopOptimization('interrupted', str(error)) from None
        except GraphError as error:
            self.close()
            raise UsageError(f'--backend graph: {error}') from None

    def episode(self, gains, check_stop: bool = True) -> dict:
        """Run one episode; a graph fault stops the optimizer with status ``failed``."""
        if check_stop and self.stop is not None:
            self.stop.check()
        try:
            record = self.client.run([float(g) for g in gains])
        except EpisodeInterrupted as error:  # SIGINT or SIGTERM during the episode
            raise StopOptimization('interrupted', str(error)) from None
        except GraphError as error:
            raise StopOptimization('failed', str(error)) from None
        self.samples += len(self.client.last_traces['t'])
        self.seconds += self.client.last_episode['wall_time']
        return record

    def evaluate(self, candidates: np.ndarray) -> np.ndarray:
        """Cost per row, one episode after another."""
        t_end = self.scenario.trajectory.t_end
        costs = []
        for gains in candidates:
            record = self.episode(gains)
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
            self.client.configure(scenario)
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
        Stop the client, and the in-process graph or the executor made here (once).

        A graph that was running before gets its controller's gains back (the gains it had
        before the first episode), or ``final_gains`` when they are set (``tuner --set-best``);
        a controller that cannot be reached any more is a warning on stderr.
        """
        if getattr(self, '_closed', False):
            return
        self._closed = True
        if self.graph is None and self.client.original_gains is not None:
            try:
                gains = self.client.restore_gains(self.final_gains)
                what = 'the best' if self.final_gains is not None else 'its own'
                print(f'tuner: /controller has {what} gains again: '
                      f'{" ".join(f"{g:g}" for g in gains)}', file=sys.stderr, flush=True)
            except (GraphError, ValueError) as error:
                print(f'tuner: warning: could not set the gains of /controller back: {error}',
                      file=sys.stderr, flush=True)
        self.client.close()
        if self.graph is not None:
            self.graph.close()
            self.graph = None
        else:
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


def graph_problem_of(problem) -> GraphProblem | None:
    """Return the ``GraphProblem`` behind a problem (itself, or a set's shared one), or None."""
    if isinstance(problem, GraphProblem):
        return problem
    for part in getattr(problem, 'problems', ()):
        if isinstance(part, GraphScenarioView):
            return part.graph
    return None


__all__ = ['graph_problem_of', 'GraphProblem', 'GraphScenarioView']
