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
Differential evolution and particle swarm from pymoo, through its ask-and-tell interface.

Each ``ask`` is one iteration: the individuals it returns that pymoo has not scored yet go to
the problem as one batch, their costs go back with ``tell``. pymoo's generator is seeded from
the run's seed; the initial population is drawn uniformly from the run's own generator, with
the warm start as its first member. The budget ends the run (pymoo's own termination is off).

Why pymoo and not nevergrad: the optimizer's own cost per candidate, measured on this machine
(6 gains, population 20, 4,120 evaluations of a cheap quadratic through ask/tell, best of three
runs): nevergrad 1.0.12 ``DE`` 226 us, ``TwoPointsDE`` 231 us, ``PSO`` 321 us; pymoo 0.6.2
``DE`` 66 us, ``PSO`` 70 us. An episode of the core model costs 2.5 us (an early divergence)
to 70-130 us (a full stable one), so nevergrad's bookkeeping alone would add about 1 s to
every 4,120-episode run, pymoo's about 0.3 s. nevergrad also takes 1.4 s to import (pymoo's
two algorithms 0.03 s) and pulls in pandas, scikit-learn and bayesian-optimization.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.tuning.optimizers.base import (check_population, check_positive,
                                                  LibrarySettings, Optimizer, TABLE4_EVALUATIONS)
from diffdrive_pid.tuning.optimizers.cmaes import finite_costs
import numpy as np

DE_SELECTIONS = ('rand', 'best')
DE_CROSSOVERS = ('bin', 'exp')


class PymooOptimizer(Optimizer):
    """Drive a pymoo algorithm by ask and tell; the subclass builds the algorithm."""

    def default_evaluations(self) -> int:
        """Return ABC's Table 4 budget, ``TABLE4_EVALUATIONS``."""
        return TABLE4_EVALUATIONS

    def _pymoo_problem(self) -> Any:
        from pymoo.core.problem import Problem
        return Problem(n_var=self._lower.size, n_obj=1, xl=self._lower, xu=self._upper)

    def _drive(self, algorithm: Any, problem: Any, iteration: int = 0,
               termination: Any = None) -> int:
        """
        Ask, score and tell until the budget ends the run or ``termination`` fires.

        Without ``termination`` the run goes on until the budget is spent. Returns the next
        iteration number; an ask that holds nothing new is told but not recorded.
        """
        from pymoo.core.evaluator import Evaluator
        from pymoo.core.individual import Individual
        from pymoo.core.population import Population
        from pymoo.core.termination import NoTermination
        from pymoo.problems.static import StaticProblem
        algorithm.setup(problem, termination=termination or NoTermination(),
                        seed=self._library_seed(), verbose=False)
        while algorithm.has_next():
            asked = algorithm.ask()  # a Population, or one Individual (Nelder-Mead)
            population = Population.create(asked) if isinstance(asked, Individual) else asked
            pending = [index for index, individual in enumerate(population)
                       if 'F' not in individual.evaluated]
            if pending:
                batch = population[pending]
                costs = self._evaluate(np.clip(batch.get('X'), self._lower, self._upper))
                values = np.array(finite_costs(costs))[:, None]
                Evaluator().eval(StaticProblem(problem, F=values), batch)
            algorithm.tell(infills=asked)
            if pending:
                self._end_iteration(iteration, self.settings.target_cost)
                iteration += 1
        return iteration


@dataclass(frozen=True)
class DESettings(LibrarySettings):
    """Differential evolution: DE/rand/1/bin, population 20, F 0.5, CR 0.9 (Storn & Price)."""

    popsize: int = 20
    selection: str = 'rand'  # DE/<selection>/1/<crossover>
    crossover: str = 'bin'
    differential_weight: float = 0.5  # F
    crossover_rate: float = 0.9  # CR

    def check(self) -> None:
        """Raise ``UsageError`` for a setting the algorithm cannot run with."""
        check_population('popsize', self.popsize, 4)
        if self.selection not in DE_SELECTIONS:
            raise UsageError(f'selection must be one of {", ".join(DE_SELECTIONS)}, '
                             f'got {self.selection!r}')
        if self.crossover not in DE_CROSSOVERS:
            raise UsageError(f'crossover must be one of {", ".join(DE_CROSSOVERS)}, '
                             f'got {self.crossover!r}')
        if not 0.0 < self.differential_weight <= 2.0:
            raise UsageError(f'differential_weight must be in (0, 2], got '
                             f'{self.differential_weight}')
        if not 0.0 <= self.crossover_rate <= 1.0:
            raise UsageError(f'crossover_rate must be in [0, 1], got {self.crossover_rate}')
        self.check_shared(self.popsize)


class DE(PymooOptimizer):
    """pymoo's differential evolution; ``minimize(problem)`` returns the best gains found."""

    @staticmethod
    def default_settings() -> DESettings:
        """DE/rand/1/bin, population 20."""
        return DESettings()

    def _run(self) -> None:
        from pymoo.algorithms.soo.nonconvex.de import DE as PymooDE
        settings = self.settings
        algorithm = PymooDE(pop_size=settings.popsize,
                            sampling=self._start_points(settings.popsize),
                            variant=f'DE/{settings.selection}/1/{settings.crossover}',
                            F=settings.differential_weight, CR=settings.crossover_rate)
        self._drive(algorithm, self._pymoo_problem())


@dataclass(frozen=True)
class PSOSettings(LibrarySettings):
    """Particle swarm: 20 particles, pymoo's adaptive inertia and acceleration from 0.9, 2, 2."""

    popsize: int = 20
    w: float = 0.9  # inertia (adapted each iteration, Zhan et al.'s fuzzy rules)
    c1: float = 2.0  # cognitive: towards the particle's own best
    c2: float = 2.0  # social: towards the swarm's best
    max_velocity_rate: float = 0.2  # largest step, as a fraction of the range

    def check(self) -> None:
        """Raise ``UsageError`` for a setting the algorithm cannot run with."""
        check_population('popsize', self.popsize, 2)
        for name in ('w', 'c1', 'c2'):
            check_positive(name, getattr(self, name), 0.0)
        if not 0.0 < self.max_velocity_rate <= 1.0:
            raise UsageError(f'max_velocity_rate must be in (0, 1], got '
                             f'{self.max_velocity_rate}')
        self.check_shared(self.popsize)


class PSO(PymooOptimizer):
    """pymoo's particle swarm; ``minimize(problem)`` returns the best gains found."""

    @staticmethod
    def default_settings() -> PSOSettings:
        """Twenty particles, pymoo's adaptive coefficients."""
        return PSOSettings()

    def _run(self) -> None:
        from pymoo.algorithms.soo.nonconvex.pso import PSO as PymooPSO
        settings = self.settings
        algorithm = PymooPSO(pop_size=settings.popsize,
                             sampling=self._start_points(settings.popsize),
                             w=settings.w, c1=settings.c1, c2=settings.c2,
                             max_velocity_rate=settings.max_velocity_rate)
        self._drive(algorithm, self._pymoo_problem())
