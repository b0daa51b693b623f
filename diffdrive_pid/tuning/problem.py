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

"""The tuning problem: six gains (or seven, ``k_lat`` last) in, eq 12's cost out, per batch."""

from __future__ import annotations

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.gains import GAIN_BOUNDS
from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.tuning.search import problem_bounds
import numpy as np


class TrackingProblem:
    """
    Scores gain vectors ``[kp1, ki1, kd1, kp2, ki2, kd2]`` (and ``k_lat``) by episodes.

    ``lower`` and ``upper`` are one bound for six gains, or per-dimension arrays of 6 or 7
    (``search.SearchSpace.bounds``: 7 searches ``k_lat`` too). ``runner`` (default
    ``EpisodeRunner(scenario)``, the core model) may be any object with its ``run`` of
    (N, 6 or 7) gains, such as ``physics.episode_runner(scenario, 'mujoco')``.
    """

    def __init__(self, scenario: Scenario, lower: float | np.ndarray = GAIN_BOUNDS[0],
                 upper: float | np.ndarray = GAIN_BOUNDS[1], runner=None) -> None:
        self.scenario = scenario
        self.runner = runner if runner is not None else EpisodeRunner(scenario)
        self.lower, self.upper = problem_bounds(lower, upper)
        self.n_var = self.lower.size

    def evaluate(self, candidates: np.ndarray) -> np.ndarray:
        """Cost per row: the MSE, or the diverged ranking cost."""
        return self.runner.run(candidates).cost

    def metrics(self, gains) -> dict:
        """Return the ``evaluate --json`` object of one gain vector."""
        return self.runner.run([gains]).record(0)

    def close(self) -> None:
        """Close the runner if it holds resources (a cluster connection)."""
        close = getattr(self.runner, 'close', None)
        if close is not None:
            close()
