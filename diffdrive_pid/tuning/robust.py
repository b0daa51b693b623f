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
Robust tuning: one cost over a set of scenarios, and stability-margin constraints.

``RobustProblem`` scores each candidate on every training scenario (on the core model all in
one call of the vectorised kernel, ``core.fast_episode``; on the node graph one per-scenario
view after another; per-scenario records always from the plain kernel), folds the candidates x
scenarios cost matrix with an ``Aggregate`` (``mean``, ``worst``, ``cvar:ALPHA``), and, with
``MarginConstraints``, ranks every candidate whose linearised loops (``core.margins``, about
each path's nominal scenario) miss a required phase or delay margin below every candidate
that meets them: its cost becomes ``CONSTRAINED_COST (1 + deficit)``, the deficit growing
with the shortfall, so an optimizer still sees a slope towards the feasible region.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence, TYPE_CHECKING

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.gains import GAIN_BOUNDS
from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.core.scenario_set import Aggregate, parse_aggregate
from diffdrive_pid.tuning.margins import (closed_loop_pole_modulus, loop_margins, min_margins,
                                          STABILITY_TOLERANCE)
from diffdrive_pid.tuning.search import lateral_search, problem_bounds, SearchSpace
import numpy as np

if TYPE_CHECKING:  # numba's import waits for the first use of the vectorised kernel
    from diffdrive_pid.core.fast_episode import FastRunner

CONSTRAINED_COST = 1.0e8  # above every diverged cost (< 2e6): violators rank last


@dataclass(frozen=True)
class MarginConstraints:
    """Required margins of both loops: phase (degrees) and delay (seconds); 0 = none."""

    min_phase_margin: float = 0.0
    min_delay_margin: float = 0.0

    @property
    def active(self) -> bool:
        """Tell whether any margin is required."""
        return self.min_phase_margin > 0 or self.min_delay_margin > 0


def margin_deficit(scenarios: Sequence[Scenario], gains: Sequence[float],
                   constraints: MarginConstraints) -> float:
    """
    Return how far ``gains`` miss the required margins on the worst of ``scenarios`` (0: met).

    An unstable loop gives ``2 + (pole modulus - 1)``, above any stable shortfall (each
    margin's relative shortfall is at most 1). The pole test (numpy) runs first, so
    the margin search runs only for stable loops.
    """
    deficit = 0.0
    for scenario in scenarios:
        modulus = closed_loop_pole_modulus(scenario, gains)
        if not modulus < 1.0 - STABILITY_TOLERANCE:
            return 2.0 + (modulus - 1.0)
        phase, delay = min_margins(loop_margins(scenario, gains))
        shortfall = 0.0
        if constraints.min_phase_margin > 0:
            shortfall += max(0.0, min(1.0, (constraints.min_phase_margin - phase)
                                      / constraints.min_phase_margin))
        if constraints.min_delay_margin > 0:
            shortfall += max(0.0, min(1.0, (constraints.min_delay_margin - delay)
                                      / constraints.min_delay_margin))
        deficit = max(deficit, shortfall)
    return deficit


class RobustProblem:
    """
    Six gains (or seven, ``k_lat`` last) in, one aggregate cost over the training scenarios out.

    ``problems`` are per-scenario problems (``evaluate(candidates) -> costs``, ``metrics``),
    in the order of ``labels``; ``nominal`` are the scenarios the margins are computed on.
    ``lower`` and ``upper`` are as ``TrackingProblem``'s: one bound, or arrays of 6 or 7.
    """

    def __init__(self, problems: Sequence, labels: Sequence[str],
                 aggregate: str | Aggregate = 'mean',
                 lower: float | np.ndarray = GAIN_BOUNDS[0],
                 upper: float | np.ndarray = GAIN_BOUNDS[1],
                 constraints: MarginConstraints | None = None,
                 nominal: Sequence[Scenario] = (), fast_runner=None, remote=None) -> None:
        self.problems = list(problems)
        self.fast_runner = fast_runner  # a FastRunner over the problems' scenarios, or None
        self.remote = remote  # an object whose cost_matrix runs elsewhere (a Ray cluster)
        self.labels = list(labels)
        self.aggregate = parse_aggregate(aggregate)
        self.lower, self.upper = problem_bounds(lower, upper)
        self.n_var = self.lower.size
        self.constraints = constraints or MarginConstraints()
        self.nominal = list(nominal)
        if self.constraints.active and not self.nominal:
            raise ValueError('margin constraints need the nominal scenarios')

    @classmethod
    def for_set(cls, scenario_set, aggregate: str | Aggregate = 'mean',
                constraints: MarginConstraints | None = None,
                bounds: tuple[float, float] | None = None,
                make_runner: Callable | None = None,
                tune_lateral: int = -1) -> 'RobustProblem':
        """
        Return the problem a ``ScenarioSet`` poses on the core model (or ``make_runner``'s).

        ``bounds`` (of the six PID gains) and ``constraints`` default to the set's own
        (``bounds``, ``constraints``), else the paper's ``GAIN_BOUNDS`` and none; ``k_lat`` is
        searched as ``search.lateral_search(tune_lateral, scenario_set.lateral_bounds)`` says
        (by default: when the set has ``bounds.lateral_gain``, within it).
        ``make_runner(scenario)`` gives another plant's runner (e.g.
        ``physics.runner_factory('mujoco')``); the vectorised kernel is the core's only.
        """
        from diffdrive_pid.tuning.problem import TrackingProblem
        space = SearchSpace(*(bounds or scenario_set.bounds or GAIN_BOUNDS),
                            lateral_search(tune_lateral, scenario_set.lateral_bounds))
        lower, upper = space.bounds()
        if constraints is None:
            constraints = MarginConstraints(**scenario_set.constraints)
        problems = [TrackingProblem(s, lower, upper,
                                    None if make_runner is None else make_runner(s))
                    for s in scenario_set.training]
        fast = fast_runner(scenario_set.training) if make_runner is None else None
        return cls(problems, scenario_set.training_labels, aggregate, lower, upper,
                   constraints, scenario_set.nominal, fast)

    def cost_matrix(self, candidates: np.ndarray) -> np.ndarray:
        """
        Return each candidate's cost on each scenario: ``(n_candidates, n_scenarios)``.

        With a ``fast_runner`` (the core model) every (candidate, scenario) pair runs in one
        call of the vectorised kernel (``core.fast_episode``); with ``remote`` (e.g.
        ``cluster.RayEvaluator``) its ``cost_matrix``; else each problem scores the batch in
        turn (the node graph).
        """
        if self.remote is not None:
            return self.remote.cost_matrix(candidates)
        if self.fast_runner is not None:
            lanes = len(candidates) * len(self.problems)
            from diffdrive_pid.core.fast_episode import BLOCK  # numba's import: on first use
            return self.fast_runner.run(candidates, parallel=lanes > BLOCK)['cost']
        return np.column_stack([problem.evaluate(candidates) for problem in self.problems])

    def deficits(self, candidates: np.ndarray) -> np.ndarray:
        """Return each candidate's margin deficit (0 where the constraints are met)."""
        if not self.constraints.active:
            return np.zeros(len(candidates))
        return np.array([margin_deficit(self.nominal, row, self.constraints)
                         for row in np.atleast_2d(candidates)])

    def evaluate(self, candidates: np.ndarray) -> np.ndarray:
        """Return the aggregate cost per row, constraint violators ranked last."""
        candidates = np.atleast_2d(np.asarray(candidates, dtype=float))
        costs = self.aggregate(self.cost_matrix(candidates))
        deficits = self.deficits(candidates)
        return np.where(deficits > 0, CONSTRAINED_COST * (1.0 + deficits), costs)

    def scenario_records(self, gains) -> list[dict]:
        """Return the metrics record of ``gains`` on every training scenario."""
        return [problem.metrics(gains) for problem in self.problems]

    def metrics(self, gains) -> dict:
        """Return the record of ``gains`` on the first training scenario (the summary's)."""
        return self.problems[0].metrics(gains)

    def close(self) -> None:
        """Close the per-scenario problems that hold resources (a node graph)."""
        for problem in self.problems + [self.remote]:
            close = getattr(problem, 'close', None)
            if close is not None:
                close()


def fast_runner(scenarios: Sequence[Scenario]) -> FastRunner | None:
    """Return a ``FastRunner`` over ``scenarios``, or ``None`` if they do not share its grid."""
    from diffdrive_pid.core.fast_episode import FastRunner  # numba's import: on first use
    try:
        return FastRunner(list(scenarios))
    except ValueError:  # different dt, substeps or t_end: one plain kernel call each
        return None


def labelled_results(labels: Sequence[str], overrides: Sequence[dict],
                     records: Sequence[dict]) -> list[dict]:
    """Return ``[{'label', 'overrides', 'record'}, ...]``: a set's per-scenario results."""
    return [{'label': label, 'overrides': values, 'record': record}
            for label, values, record in zip(labels, overrides, records)]


def evaluate_scenarios(scenarios: Sequence[Scenario], gains: Sequence[float],
                       make_runner: Callable = EpisodeRunner) -> list[dict]:
    """Return the metrics record of ``gains`` on each scenario (the core's, by default)."""
    return [make_runner(scenario).run([gains]).record(0) for scenario in scenarios]
