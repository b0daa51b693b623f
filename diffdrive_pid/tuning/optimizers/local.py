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
Nelder-Mead from a start point: pymoo's bounded simplex search, restarted where it converged.

The start is the warm start, else the centre of the bounds. pymoo builds the first simplex by
stepping each gain 5 % of its range from the start (fixed in pymoo 0.6.2), uses the adaptive
coefficients of Gao & Han for the dimension and keeps every point in the bounds. When the
simplex has shrunk below ``x_tol`` (a fraction of the range) or gone flat, the search starts
again from a uniform point of the run's seeded generator (so the seed matters only after the
first convergence), until the budget is spent. Each ask
(a reflection, an expansion, a contraction or a shrink) is one iteration. The cost's own
tolerance is off: an MSE of 1e-7 would pass pymoo's absolute default of 1e-6 at once.
"""

from __future__ import annotations

from dataclasses import dataclass

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.tuning.optimizers.base import LibrarySettings
from diffdrive_pid.tuning.optimizers.pymoo_optimizers import PymooOptimizer


@dataclass(frozen=True)
class NelderMeadSettings(LibrarySettings):
    """Nelder-Mead from the centre of the bounds (or the warm start), restarted at random."""

    x_tol: float = 1.0e-6  # simplex size, as a fraction of the range, that ends a restart

    def check(self) -> None:
        """Raise ``UsageError`` for a setting the algorithm cannot run with."""
        if not 0.0 < self.x_tol < 1.0:
            raise UsageError(f'x_tol must be in (0, 1), got {self.x_tol}')
        self.check_shared(1)


class NelderMead(PymooOptimizer):
    """Restarted Nelder-Mead; ``minimize(problem)`` returns the best gains found."""

    @staticmethod
    def default_settings() -> NelderMeadSettings:
        """From the centre of the bounds."""
        return NelderMeadSettings()

    def _run(self) -> None:
        from pymoo.algorithms.soo.nonconvex.nelder import NelderAndMeadTermination
        from pymoo.algorithms.soo.nonconvex.nelder import NelderMead as PymooNelderMead
        from pymoo.core.population import Population
        problem = self._pymoo_problem()
        start = (self._warm_start if self._warm_start is not None
                 else (self._lower + self._upper) / 2.0)
        x0 = Population.new(X=start[None, :])
        iteration = 0
        while True:
            before = self._evaluations
            termination = NelderAndMeadTermination(x_tol=self.settings.x_tol, f_tol=0.0)
            iteration = self._drive(PymooNelderMead(x0=x0), problem, iteration, termination)
            if self._evaluations == before:  # pragma: no cover - a fresh simplex always asks
                return
            x0 = Population.new(X=self._uniform(1))
