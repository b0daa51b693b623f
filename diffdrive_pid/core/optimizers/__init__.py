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

"""GA (Table 2) and ABC (Table 4) over a problem that evaluates batches of gain vectors."""

from diffdrive_pid.core.optimizers.base import (IterationRecord, OptimizationResult, Optimizer,
                                                Problem, StopOptimization)
from diffdrive_pid.core.optimizers.bee_colony import ABC, ABCSettings
from diffdrive_pid.core.optimizers.genetic import GA, GASettings

ALGORITHMS = {'ga': (GA, GASettings), 'abc': (ABC, ABCSettings)}

__all__ = ['ABC', 'ABCSettings', 'ALGORITHMS', 'GA', 'GASettings', 'IterationRecord',
           'OptimizationResult', 'Optimizer', 'Problem', 'StopOptimization']
