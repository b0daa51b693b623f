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
The tuner's backends: what scores the candidates, what it says of the run, what it holds.

pymoo's problem/evaluator split: an optimizer asks a ``problem`` to evaluate a batch and
never knows which backend answers. A ``Backend`` pairs that problem with what the run needs
of the backend afterwards (its summary keys, the graph a final episode can be recorded
through, gains to leave on a running graph's controllers) and with the resources it must
close (a Ray connection, node graphs), so the tuner never probes a problem for them. The
graph backend (``ros.graph_problem.GraphBackend``) lives with the nodes.
"""

from __future__ import annotations

from typing import Any, Sequence


class Backend:
    """An in-process backend: the core's kernels or MuJoCo, with or without Ray."""

    name = 'model'

    def __init__(self, problem, cluster=None, resources: Sequence[Any] = ()) -> None:
        self.problem = problem
        self.cluster = cluster  # the tuning.cluster.RayEvaluator the problem runs on, or None
        self._resources = [r for r in (*resources, cluster) if r is not None]

    def summary(self) -> dict[str, Any]:
        """Return the backend's keys of ``summary.json``."""
        return {'cluster': self.cluster.summary() if self.cluster is not None else None,
                'graph_samples_per_second': None, 'graph_notes': None}

    def episode_client(self):
        """Return ``(client, executor)`` of a graph to record on, or None."""
        return None

    def put_back(self, gains: Sequence[float]) -> None:
        """Leave ``gains`` on a running graph's controllers at the close (none here)."""

    def close(self) -> None:
        """Close what the backend holds (once)."""
        resources, self._resources = self._resources, []
        for resource in resources:
            resource.close()
