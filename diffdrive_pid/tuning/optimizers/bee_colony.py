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
Karaboga's artificial bee colony (Table 4): employed, onlooker and scout phases.

Colony 40 = 20 employed + 20 onlookers over 20 food sources, 100 cycles, limit 5. A move
changes one random dimension ``j`` of source ``i`` against a random partner ``k != i``:
``v_ij = x_ij + phi (x_ij - x_kj)``, ``phi ~ U(-1, 1)`` (eq 13), clipped to the bounds, kept if
better (greedy). Onlookers pick sources with ``P_i = fit_i / sum fit``, ``fit = 1/(1 + f)``
(eq 14). At most ``max_scouts`` per cycle: the sources whose failures exceed ``limit`` (most
failures first) are re-drawn uniformly (the second eq 13).

``variant: sequential`` (default) evaluates one candidate after another, as Karaboga does.
``variant: batched`` draws each phase's moves from one snapshot and evaluates them as one
batch; it is a different algorithm, named as such.

``evaluations: N > 0`` replaces the cycle budget by exactly ``N`` evaluations: the run stops at
the ``N``-th (the sequential variant mid-phase, the batched one by cutting its last batch). A
warm start is the first food source.
"""

from __future__ import annotations

from dataclasses import dataclass
import itertools

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import GAIN_BOUNDS
from diffdrive_pid.tuning.optimizers.base import (check_bounds, check_budget, check_population,
                                                  check_positive, Optimizer)
import numpy as np

VARIANTS = ('sequential', 'batched')


@dataclass(frozen=True)
class ABCSettings:
    """Table 4: colony 40, 100 cycles, limit 5; one scout at most per cycle."""

    colony_size: int = 40
    cycles: int = 100
    limit: int = 5
    max_scouts: int = 1
    variant: str = 'sequential'
    target_cost: float = 0.0
    lower: float = GAIN_BOUNDS[0]
    upper: float = GAIN_BOUNDS[1]
    evaluations: int = 0  # 0: the cycle budget; N > 0: exactly N evaluations
    warm_start: tuple[float, ...] = ()

    @property
    def food_sources(self) -> int:
        """``SN``: half the colony (the employed bees)."""
        return self.colony_size // 2

    def check(self) -> None:
        """Raise ``UsageError`` for a setting the algorithm cannot run with."""
        check_population('colony_size', self.colony_size, 4)
        check_positive('cycles', self.cycles, 0)
        check_positive('limit', self.limit, 0)
        check_positive('max_scouts', self.max_scouts, 0)
        if self.variant not in VARIANTS:
            raise UsageError(f'variant must be one of {", ".join(VARIANTS)}, got {self.variant!r}')
        check_bounds(self.lower, self.upper)
        check_budget(self, self.food_sources)


class ABC(Optimizer):
    """Artificial bee colony; ``minimize(problem)`` returns the best gains found."""

    @staticmethod
    def default_settings() -> ABCSettings:
        """Table 4."""
        return ABCSettings()

    def _run(self) -> None:
        settings = self.settings
        n_sources = settings.food_sources
        self._foods = self._start_points(n_sources)
        self._costs = self._evaluate(self._foods)
        self._trials = np.zeros(n_sources, dtype=int)
        self._end_iteration(0, settings.target_cost)
        phase = self._batched_phase if settings.variant == 'batched' else self._sequential_phase
        cycles = itertools.count(1) if settings.evaluations else range(1, settings.cycles + 1)
        for cycle in cycles:
            phase(np.arange(n_sources))
            fitness = 1.0 / (1.0 + self._costs)
            cumulative = np.cumsum(fitness / fitness.sum())
            picks = np.minimum(np.searchsorted(cumulative, self._rng.random(n_sources)),
                               n_sources - 1)
            phase(picks)
            self._scouts()
            self._end_iteration(cycle, settings.target_cost)

    def _neighbour(self, source: int) -> np.ndarray:
        """Eq 13 move of one random dimension of ``source`` against a random partner."""
        rng = self._rng
        n_sources, n_var = self._foods.shape
        dimension = rng.integers(n_var)
        partner = rng.integers(n_sources - 1)
        partner += partner >= source
        phi = rng.uniform(-1.0, 1.0)
        candidate = self._foods[source].copy()
        candidate[dimension] += phi * (candidate[dimension] - self._foods[partner, dimension])
        return np.clip(candidate, self._lower, self._upper)

    def _greedy(self, source: int, candidate: np.ndarray, cost: float) -> None:
        if cost < self._costs[source]:
            self._foods[source] = candidate
            self._costs[source] = cost
            self._trials[source] = 0
        else:
            self._trials[source] += 1

    def _sequential_phase(self, sources: np.ndarray) -> None:
        for source in sources:
            candidate = self._neighbour(int(source))
            self._greedy(int(source), candidate, self._evaluate(candidate)[0])

    def _batched_phase(self, sources: np.ndarray) -> None:
        candidates = np.array([self._neighbour(int(source)) for source in sources])
        costs = self._evaluate(candidates)
        for source, candidate, cost in zip(sources, candidates, costs):
            self._greedy(int(source), candidate, cost)

    def _scouts(self) -> None:
        for _ in range(self.settings.max_scouts):
            source = int(np.argmax(self._trials))
            if self._trials[source] <= self.settings.limit:
                return
            self._foods[source] = self._uniform(1)[0]
            self._costs[source] = self._evaluate(self._foods[source])[0]
            self._trials[source] = 0
