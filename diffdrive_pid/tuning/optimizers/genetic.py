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
The continuous genetic algorithm of Table 2 (Haupt & Haupt, *Practical Genetic Algorithms*).

Each generation: sort by cost, keep the best ``keep_fraction`` of the population, fill the rest
with children of rank-weighted roulette pairs (single-point crossover with a blended gene),
then re-draw ``ceil(mutation_rate (population - 1) n_var)`` random genes uniformly in the
bounds, never in the elite (row 0). Only changed individuals are evaluated again.

``evaluations: N > 0`` replaces the generation budget by exactly ``N`` evaluations (the last
generation is cut short); a warm start is the first member of the initial population.
"""

from __future__ import annotations

from dataclasses import dataclass
import itertools
import math

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import GAIN_BOUNDS
from diffdrive_pid.tuning.optimizers.base import (check_bounds, check_budget, check_population,
                                                  check_positive, Optimizer)
import numpy as np


@dataclass(frozen=True)
class GASettings:
    """Table 2: population 30, 100 generations, mutation 0.2, selection 0.5, target 1e-15."""

    population: int = 30
    generations: int = 100
    keep_fraction: float = 0.5
    mutation_rate: float = 0.2
    target_cost: float = 1e-15
    lower: float = GAIN_BOUNDS[0]
    upper: float = GAIN_BOUNDS[1]
    evaluations: int = 0  # 0: the generation budget; N > 0: exactly N evaluations
    warm_start: tuple[float, ...] = ()

    @property
    def keep(self) -> int:
        """Individuals kept each generation (Haupt's ``Nkeep``)."""
        return max(2, int(math.ceil(self.keep_fraction * self.population)))

    def check(self) -> None:
        """Raise ``UsageError`` for a setting the algorithm cannot run with."""
        check_population('population', self.population, 2)
        check_positive('generations', self.generations, 0)
        if not 0.0 < self.keep_fraction <= 1.0:
            raise UsageError(f'keep_fraction must be in (0, 1], got {self.keep_fraction}')
        if not 0.0 <= self.mutation_rate <= 1.0:
            raise UsageError(f'mutation_rate must be in [0, 1], got {self.mutation_rate}')
        check_bounds(self.lower, self.upper)
        check_budget(self, self.population)
        if self.evaluations and self.mutation_rate == 0 and self.keep >= self.population:
            raise UsageError('evaluations: with mutation_rate 0 and nothing but kept members '
                             'no generation evaluates anything')


class GA(Optimizer):
    """Continuous GA; ``minimize(problem)`` returns the best gains found."""

    @staticmethod
    def default_settings() -> GASettings:
        """Table 2."""
        return GASettings()

    def _run(self) -> None:
        settings = self.settings
        rng = self._rng
        size = settings.population
        keep = min(settings.keep, size)
        population = self._start_points(size)
        costs = self._evaluate(population)
        order = np.argsort(costs, kind='stable')
        population, costs = population[order], costs[order]
        self._end_iteration(0, settings.target_cost)
        n_var = population.shape[1]
        ranks = np.arange(keep, 0, -1, dtype=float)
        cumulative = np.cumsum(ranks / ranks.sum())
        n_children = size - keep
        n_matings = int(math.ceil(n_children / 2))
        n_mutations = int(math.ceil(settings.mutation_rate * (size - 1) * n_var))
        generations = (itertools.count(1) if settings.evaluations
                       else range(1, settings.generations + 1))
        for generation in generations:
            changed = np.zeros(size, dtype=bool)
            mothers = np.minimum(np.searchsorted(cumulative, rng.random(n_matings)), keep - 1)
            fathers = np.minimum(np.searchsorted(cumulative, rng.random(n_matings)), keep - 1)
            points = rng.integers(0, n_var, n_matings)
            betas = rng.random(n_matings)
            children = []
            for mother, father, point, beta in zip(mothers, fathers, points, betas):
                mom, dad = population[mother], population[father]
                mix = mom[point] - dad[point]
                first = np.concatenate([mom[:point], [mom[point] - beta * mix], dad[point + 1:]])
                second = np.concatenate([dad[:point], [dad[point] + beta * mix],
                                         mom[point + 1:]])
                children += [first, second]
            if n_children:
                population[keep:] = np.array(children[:n_children])
                changed[keep:] = True
            if n_mutations and size > 1:
                rows = rng.integers(1, size, n_mutations)
                columns = rng.integers(0, n_var, n_mutations)
                lower, upper = self._lower[columns], self._upper[columns]
                population[rows, columns] = lower + rng.random(n_mutations) * (upper - lower)
                changed[rows] = True
            if changed.any():
                costs[changed] = self._evaluate(population[changed])
            order = np.argsort(costs, kind='stable')
            population, costs = population[order], costs[order]
            self._end_iteration(generation, settings.target_cost)
