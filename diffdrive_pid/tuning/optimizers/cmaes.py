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
CMA-ES from Hansen's ``cma`` package, asked and told one generation (``popsize``) at a time.

The bounds go to ``cma`` as its ``bounds`` option (its default ``BoundTransform``, so every
asked point is inside them); the start mean is the warm start, else a uniform point, and the
step size ``sigma`` is a fraction of the range. A warm start is also scored first, alone, as
iteration 0 (``cma``'s own ``inject`` would move a point near a bound through its
transformation). ``cma`` draws its samples through the run's seeded generator (its ``randn``
option), never numpy's global state. When one of ``cma``'s own
termination criteria fires before the budget is spent, the search restarts from a new
uniform mean with the same settings (independent restarts); the budget ends the run.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.tuning.optimizers.base import (check_population, LibrarySettings, Optimizer,
                                                  TABLE4_EVALUATIONS)
import numpy as np

# What a library is told for a cost it cannot rank (inf, NaN): worse than any real cost.
WORST_FINITE = 1.0e300


@dataclass(frozen=True)
class CMAESSettings(LibrarySettings):
    """CMA-ES: 12 samples a generation, step size a quarter of the range."""

    popsize: int = 12
    sigma: float = 0.25  # initial step size, as a fraction of upper - lower

    def check(self) -> None:
        """Raise ``UsageError`` for a setting the algorithm cannot run with."""
        check_population('popsize', self.popsize, 2)
        if not 0.0 < self.sigma <= 1.0:
            raise UsageError(f'sigma must be in (0, 1] (a fraction of the range), '
                             f'got {self.sigma}')
        self.check_shared(self.popsize)


def finite_costs(costs: np.ndarray) -> list[float]:
    """Return ``costs`` with inf and NaN replaced by ``WORST_FINITE``, as a list."""
    return [float(c) if math.isfinite(c) else WORST_FINITE for c in costs]


class CMAES(Optimizer):
    """CMA-ES with restarts; ``minimize(problem)`` returns the best gains found."""

    @staticmethod
    def default_settings() -> CMAESSettings:
        """Twelve samples a generation, sigma a quarter of the range."""
        return CMAESSettings()

    def default_evaluations(self) -> int:
        """Return ABC's Table 4 budget, ``TABLE4_EVALUATIONS``."""
        return TABLE4_EVALUATIONS

    def _run(self) -> None:
        import cma
        settings = self.settings
        lower, upper = self._lower, self._upper
        sigma = settings.sigma * float(np.max(upper - lower))
        mean = self._start_points(1)[0]
        iteration = 0
        if self._warm_start is not None:
            self._evaluate(mean)
            self._end_iteration(iteration, settings.target_cost)
            iteration += 1
        while True:
            options = {'bounds': [list(lower), list(upper)], 'popsize': settings.popsize,
                       'randn': lambda *shape: self._rng.standard_normal(shape),
                       'seed': math.nan, 'verbose': -9, 'verb_log': 0, 'verb_disp': 0,
                       'CMA_stds': list((upper - lower) / np.max(upper - lower))}
            strategy = cma.CMAEvolutionStrategy(list(mean), sigma, options)
            while not strategy.stop():
                asked = strategy.ask()
                costs = self._evaluate(np.clip(np.array(asked), lower, upper))
                strategy.tell(asked, finite_costs(costs))
                self._end_iteration(iteration, settings.target_cost)
                iteration += 1
            mean = self._uniform(1)[0]
