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
Karaboga fidelity check: the project's ABC on the standard test functions, and the scouts.

    .venv/bin/python bench/abc_test_functions.py [--seeds 30] [--cycles 500 ...]
                                                 [--colonies 20 40] [--no-tracking]

Runs ``diffdrive_pid.tuning.optimizers.ABC`` (sequential, as Karaboga's) on sphere, Rosenbrock,
Rastrigin and Griewank in 10 dimensions with Karaboga & Basturk's settings (2007, "A powerful
and efficient algorithm for numerical function optimization: artificial bee colony (ABC)
algorithm", J. Global Optim. 39:459-471): colony 20 and 40, ``limit = SN * D`` (SN = colony
/ 2 food sources), one scout per cycle, the cycles given (500 by default), over ``--seeds``
seeds, and prints the mean and standard deviation of the final best value. Bounds: sphere
[-100, 100], Rosenbrock [-30, 30] (the range of Karaboga & Basturk's later comparisons; some
of their tables use [-50, 50]), Rastrigin [-5.12, 5.12], Griewank [-600, 600].

The published means are NOT printed beside ours: they were not found in the references this
project could search, and numbers quoted from memory would not do. ``PUBLISHED`` is the place
to add them, with their table, once read from the paper.

Then (unless ``--no-tracking``) Table 4's "scout production 5" read two ways on the tracking
problem (the default scenario, circle, seeds 0-4): ``max_scouts`` 1 (at most one scout per
cycle, Karaboga's rule) against 5 (up to five per cycle), at Table 4's 100 cycles (so the
five-scout run may spend more evaluations) and at an equal budget of 4,120 evaluations.
"""

import argparse
import math
import sys
import time

from diffdrive_pid.tuning.optimizers import ABC, ABCSettings
import numpy as np

DIMENSION = 10
# Bounds of each function (the same for every variable).
BOUNDS = {'sphere': (-100.0, 100.0), 'rosenbrock': (-30.0, 30.0),
          'rastrigin': (-5.12, 5.12), 'griewank': (-600.0, 600.0)}
# The paper's mean (and std) of the final value per (function, colony, cycles): none found.
PUBLISHED: dict = {}


def sphere(x: np.ndarray) -> np.ndarray:
    """Return ``sum x_i^2`` per row."""
    return np.sum(x * x, axis=1)


def rosenbrock(x: np.ndarray) -> np.ndarray:
    """Return ``sum 100 (x_{i+1} - x_i^2)^2 + (x_i - 1)^2`` per row."""
    return np.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (x[:, :-1] - 1.0) ** 2, axis=1)


def rastrigin(x: np.ndarray) -> np.ndarray:
    """Return ``sum x_i^2 - 10 cos(2 pi x_i) + 10`` per row."""
    return np.sum(x * x - 10.0 * np.cos(2.0 * math.pi * x) + 10.0, axis=1)


def griewank(x: np.ndarray) -> np.ndarray:
    """Return ``sum x_i^2 / 4000 - prod cos(x_i / sqrt(i)) + 1`` per row."""
    index = np.sqrt(np.arange(1, x.shape[1] + 1))
    return np.sum(x * x, axis=1) / 4000.0 - np.prod(np.cos(x / index), axis=1) + 1.0


FUNCTIONS = {'sphere': sphere, 'rosenbrock': rosenbrock, 'rastrigin': rastrigin,
             'griewank': griewank}


class TestFunction:
    """The tiny problem an optimizer needs: ``n_var``, bounds and a batch ``evaluate``."""

    def __init__(self, name: str, dimension: int = DIMENSION) -> None:
        self.name = name
        self.function = FUNCTIONS[name]
        self.n_var = dimension
        low, high = BOUNDS[name]
        self.lower = np.full(dimension, low)
        self.upper = np.full(dimension, high)

    def evaluate(self, candidates: np.ndarray) -> np.ndarray:
        """Return the function value of each row."""
        return self.function(np.atleast_2d(np.asarray(candidates, dtype=float)))


def karaboga_settings(colony: int, cycles: int, dimension: int = DIMENSION) -> ABCSettings:
    """Return Karaboga & Basturk's settings: ``limit = SN * D``, one scout, every cycle run."""
    return ABCSettings(colony_size=colony, cycles=cycles, limit=colony // 2 * dimension,
                       max_scouts=1, variant='sequential', target_cost=-math.inf)


def test_function_table(seeds: int, cycles_list: list[int], colonies: list[int]) -> None:
    """Print mean and std of the final best value per function, colony and cycle budget."""
    print(f'ABC on the test functions, D = {DIMENSION}, {seeds} seeds (0..{seeds - 1}), '
          'limit = SN * D, one scout per cycle, sequential')
    print(f'{"function":<11} {"bounds":<15} {"colony":>6} {"limit":>5} {"cycles":>6} '
          f'{"evaluations":>11} {"mean":>12} {"std":>12} {"best":>12} {"worst":>12}  published')
    for name in FUNCTIONS:
        problem = TestFunction(name)
        low, high = BOUNDS[name]
        for colony in colonies:
            for cycles in cycles_list:
                settings = karaboga_settings(colony, cycles)
                finals, evaluations = [], set()
                for seed in range(seeds):
                    result = ABC(settings, seed=seed).minimize(problem)
                    finals.append(result.best_cost)
                    evaluations.add(result.evaluations)
                finals = np.array(finals)
                published = PUBLISHED.get((name, colony, cycles), 'not found (see docstring)')
                spent = (str(min(evaluations)) if len(evaluations) == 1
                         else f'{min(evaluations)}-{max(evaluations)}')
                print(f'{name:<11} [{low:g}, {high:g}]'.ljust(28)
                      + f'{colony:>6} {settings.limit:>5} {cycles:>6} {spent:>11} '
                      f'{finals.mean():>12.4e} {finals.std(ddof=1):>12.4e} '
                      f'{finals.min():>12.4e} {finals.max():>12.4e}  {published}', flush=True)


def scout_table(seeds: range) -> None:
    """Print the tracking problem's best cost with at most one and up to five scouts a cycle."""
    from diffdrive_pid.core.metrics import DIVERGED_COST
    from diffdrive_pid.tuning.problem import TrackingProblem
    from diffdrive_pid.core.scenario import load_scenario
    problem = TrackingProblem(load_scenario())
    print()
    print(f'Table 4 "scout production 5" on the tracking problem (default scenario, circle), '
          f'seeds {seeds.start}-{seeds.stop - 1}: colony 40, limit 5')
    print(f'{"budget":<24} {"max_scouts":>10}  {"best cost per seed":<64} {"median":>10} '
          f'{"evaluations":>12} {"time":>6}')
    for label, budget in (('Table 4: 100 cycles', 0), ('equal: 4120 evaluations', 4120)):
        for scouts in (1, 5):
            settings = ABCSettings(max_scouts=scouts, evaluations=budget)
            start = time.perf_counter()
            results = [ABC(settings, seed=seed).minimize(problem) for seed in seeds]
            elapsed = time.perf_counter() - start
            costs = [r.best_cost for r in results]
            text = ' '.join('diverged' if c >= DIVERGED_COST else f'{c:.4e}' for c in costs)
            spent = sorted({r.evaluations for r in results})
            spent = str(spent[0]) if len(spent) == 1 else f'{spent[0]}-{spent[-1]}'
            print(f'{label:<24} {scouts:>10}  {text:<64} {np.median(costs):>10.4e} '
                  f'{spent:>12} {elapsed:>5.1f}s', flush=True)


def main() -> int:
    """Print both tables."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', type=int, default=30)
    parser.add_argument('--cycles', type=int, nargs='+', default=[500])
    parser.add_argument('--colonies', type=int, nargs='+', default=[20, 40])
    parser.add_argument('--no-tracking', action='store_true',
                        help='skip the scout comparison on the tracking problem')
    args = parser.parse_args()
    if args.seeds < 2:
        parser.error('--seeds must be at least 2 (a standard deviation needs two)')
    test_function_table(args.seeds, args.cycles, args.colonies)
    if not args.no_tracking:
        scout_table(range(5))
    return 0


if __name__ == '__main__':
    sys.exit(main())
