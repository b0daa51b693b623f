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

"""Shared by the optimizer tests: a problem wrapper that records what it is asked."""

from diffdrive_pid.tuning.optimizers import StopOptimization
import numpy as np


class RecordingProblem:
    """Wrap a problem: count and keep every candidate and cost; optionally stop after N."""

    def __init__(self, problem, stop_after: int | None = None, error=StopOptimization):
        self.problem = problem
        self.lower = problem.lower
        self.upper = problem.upper
        self.n_var = len(problem.lower)
        self.stop_after = stop_after
        self.error = error
        self.calls = 0
        self.candidates = []
        self.costs = []

    @property
    def evaluations(self) -> int:
        """Return the rows scored so far."""
        return sum(len(c) for c in self.costs)

    def evaluate(self, candidates):
        """Score a batch, or raise once ``stop_after`` evaluations are reached."""
        self.calls += 1
        if self.stop_after is not None and self.evaluations >= self.stop_after:
            if self.error is StopOptimization:
                raise StopOptimization('stopped', 'evaluation budget reached')
            raise self.error()
        candidates = np.array(candidates, copy=True)
        costs = self.problem.evaluate(candidates)
        self.candidates.append(candidates)
        self.costs.append(np.array(costs))
        return costs

    def all_candidates(self) -> np.ndarray:
        """Return every candidate scored, stacked."""
        return np.concatenate(self.candidates)

    def all_costs(self) -> np.ndarray:
        """Return every cost returned, in order."""
        return np.concatenate(self.costs)
