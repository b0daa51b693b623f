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
Plain random search, the baseline every other algorithm has to beat.

Independent uniform samples in the bounds from the run's seeded generator, ``batch_size`` per
iteration; the warm start, if any, is the first sample.
"""

from __future__ import annotations

from dataclasses import dataclass

from diffdrive_pid.tuning.optimizers.base import (check_population, LibrarySettings, Optimizer,
                                                  TABLE4_EVALUATIONS)


@dataclass(frozen=True)
class RandomSearchSettings(LibrarySettings):
    """Uniform samples, 20 an iteration."""

    batch_size: int = 20

    def check(self) -> None:
        """Raise ``UsageError`` for a setting the algorithm cannot run with."""
        check_population('batch_size', self.batch_size, 1)
        self.check_shared(1)


class RandomSearch(Optimizer):
    """Uniform random search; ``minimize(problem)`` returns the best gains found."""

    @staticmethod
    def default_settings() -> RandomSearchSettings:
        """Twenty samples an iteration."""
        return RandomSearchSettings()

    def default_evaluations(self) -> int:
        """Return ABC's Table 4 budget, ``TABLE4_EVALUATIONS``."""
        return TABLE4_EVALUATIONS

    def _run(self) -> None:
        settings = self.settings
        self._evaluate(self._start_points(settings.batch_size))
        self._end_iteration(0, settings.target_cost)
        iteration = 1
        while True:
            self._evaluate(self._uniform(settings.batch_size))
            self._end_iteration(iteration, settings.target_cost)
            iteration += 1
