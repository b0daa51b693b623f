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
The optimizers over a problem that evaluates batches of gain vectors, by name.

GA (Table 2) and ABC (Table 4) are the paper's, written here; CMA-ES (``cma``), differential
evolution, particle swarm and Nelder-Mead (pymoo) come from libraries, and random search is
the baseline. Every one takes a settings dataclass with ``lower``, ``upper``, ``target_cost``,
``evaluations`` (an exact budget; 0: the algorithm's default) and ``warm_start``.
"""

from diffdrive_pid.tuning.optimizers.base import (IterationRecord, OptimizationResult, Optimizer,
                                                  Problem, StopOptimization, TABLE4_EVALUATIONS)
from diffdrive_pid.tuning.optimizers.bee_colony import ABC, ABCSettings
from diffdrive_pid.tuning.optimizers.cmaes import CMAES, CMAESSettings
from diffdrive_pid.tuning.optimizers.genetic import GA, GASettings
from diffdrive_pid.tuning.optimizers.local import NelderMead, NelderMeadSettings
from diffdrive_pid.tuning.optimizers.pymoo_optimizers import DE, DESettings, PSO, PSOSettings
from diffdrive_pid.tuning.optimizers.random_search import RandomSearch, RandomSearchSettings

ALGORITHMS = {'ga': (GA, GASettings), 'abc': (ABC, ABCSettings),
              'cmaes': (CMAES, CMAESSettings), 'de': (DE, DESettings),
              'pso': (PSO, PSOSettings), 'neldermead': (NelderMead, NelderMeadSettings),
              'random': (RandomSearch, RandomSearchSettings)}

__all__ = ['ABC', 'ABCSettings', 'ALGORITHMS', 'CMAES', 'CMAESSettings', 'DE', 'DESettings',
           'GA', 'GASettings', 'IterationRecord', 'NelderMead', 'NelderMeadSettings',
           'OptimizationResult', 'Optimizer', 'Problem', 'PSO', 'PSOSettings', 'RandomSearch',
           'RandomSearchSettings', 'StopOptimization', 'TABLE4_EVALUATIONS']
