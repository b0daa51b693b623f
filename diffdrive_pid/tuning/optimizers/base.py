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
The optimizer/problem split: an optimizer asks for a batch, the problem scores it.

An optimizer counts every evaluation, remembers the best point ever scored, records one
history entry per iteration (iteration 0 is the initial population) and calls a callback
after each; the callback, or the problem itself, can stop the run by returning True or by
raising ``StopOptimization``. A stopped run still returns the best point found so far.

A budget in evaluations (``settings.evaluations``, or an algorithm's ``default_evaluations``)
is honoured exactly: ``_evaluate`` truncates the batch that would overrun it and ends the run
once it is spent, recording the last (partial) iteration. ``settings.warm_start`` (six gains,
seven with ``k_lat`` last, or empty) is an optional start point that each algorithm evaluates
in its first batch. A problem's ``lower`` and ``upper`` are per-dimension arrays (``k_lat``
has its own box); the settings' scalar ``lower`` and ``upper`` are the six PID gains'.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import math
from typing import Any, Callable, Protocol

from diffdrive_pid.core.control import GAIN_NAMES
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import GAIN_BOUNDS
from diffdrive_pid.core.scenario import numeric
import numpy as np


PID_COUNT = len(GAIN_NAMES)  # the warm start's PID gains, checked against the settings' box


class Problem(Protocol):
    """What an optimizer needs: bounds and a batch evaluator returning one cost per row."""

    lower: np.ndarray
    upper: np.ndarray

    def evaluate(self, candidates: np.ndarray) -> np.ndarray:
        """Costs (N,) of the candidates (N, n_var); lower is better."""


class StopOptimization(Exception):
    """Raised by a problem or a callback to end a run early; the reason is kept."""

    def __init__(self, reason: str = 'stopped', message: str = '') -> None:
        super().__init__(message or reason)
        self.reason = reason
        self.message = message


@dataclass(frozen=True)
class IterationRecord:
    """One history entry: the iteration, evaluations so far and the best cost so far."""

    iteration: int
    evaluations: int
    best_cost: float


@dataclass
class OptimizationResult:
    """Best point, its cost, evaluations used, history and why the run ended."""

    best_x: np.ndarray
    best_cost: float
    evaluations: int
    history: list[IterationRecord]
    status: str  # completed | target | stopped | interrupted | failed
    message: str = ''


Callback = Callable[[IterationRecord, np.ndarray], Any]

# The default budget of the algorithms that have no iteration budget of the paper's: ABC's
# Table 4 budget, 20 food sources + 100 cycles x (20 employed + 20 onlookers + 1 scout).
TABLE4_EVALUATIONS = 4120


def settings_from_dict(cls: type, data: Any, where: str) -> Any:
    """Build a settings dataclass from a mapping; unknown keys and bad values are errors."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise UsageError(f'{where}: expected a mapping of settings')
    names = {f.name: f for f in fields(cls)}
    values = {}
    for key, value in data.items():
        if key not in names:
            raise UsageError(f'{where}: unknown setting {key} (known: {", ".join(names)})')
        kind = names[key].type
        if kind == 'int':
            if isinstance(value, bool) or not isinstance(value, int):
                raise UsageError(f'{where}: {key} must be a whole number, got {value!r}')
        elif kind == 'float':
            value = numeric(value)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise UsageError(f'{where}: {key} must be a finite number, got {value!r}')
            value = float(value)
        elif kind == 'tuple[float, ...]':
            value = _float_tuple(key, value, where)
        elif kind == 'str':
            if not isinstance(value, str):
                raise UsageError(f'{where}: {key} must be a string, got {value!r}')
        values[key] = value
    settings = cls(**values)
    settings.check()
    return settings


def _float_tuple(key: str, value: Any, where: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)):
        raise UsageError(f'{where}: {key} must be a list of numbers, got {value!r}')
    numbers = [numeric(item) for item in value]
    if any(isinstance(item, bool) or not isinstance(item, (int, float))
           or not math.isfinite(item) for item in numbers):
        raise UsageError(f'{where}: {key} must be a list of finite numbers, got {value!r}')
    return tuple(float(item) for item in numbers)


class _BudgetSpent(StopOptimization):
    """Raised by ``_evaluate`` once the evaluation budget is used up (a completed run)."""

    def __init__(self) -> None:
        super().__init__('completed')


class Optimizer:
    """Shared bookkeeping: counting, best-so-far, history, callback, budget and stopping."""

    settings: Any

    def __init__(self, settings: Any = None, seed: int = 0) -> None:
        self.settings = settings if settings is not None else self.default_settings()
        self.settings.check()
        self.seed = int(seed)

    @staticmethod
    def default_settings() -> Any:  # pragma: no cover - overridden
        raise NotImplementedError

    def default_evaluations(self) -> int:
        """Return the budget of ``evaluations: 0``; 0 here means the iteration budget rules."""
        return 0

    @property
    def budget(self) -> int:
        """Return the evaluation budget of a run (0: none, the iterations end the run)."""
        return int(getattr(self.settings, 'evaluations', 0)) or self.default_evaluations()

    def minimize(self, problem: Problem, callback: Callback | None = None) -> OptimizationResult:
        """Run to completion or until stopped; always returns the best point scored."""
        self._problem = problem
        self._callback = callback
        self._rng = np.random.default_rng(self.seed)
        self._evaluations = 0
        self._budget = self.budget
        self._best_x = None
        self._best_cost = math.inf
        self._history: list[IterationRecord] = []
        self._warm_start = self._checked_warm_start()
        status, message = 'completed', ''
        try:
            self._run()
        except _BudgetSpent:
            status, message = self._record_last_iteration()
        except StopOptimization as stop:
            status, message = stop.reason, stop.message
        except KeyboardInterrupt:
            status, message = 'interrupted', 'interrupted by the user'
        if self._best_x is None:
            best_x = np.full(len(problem.lower), np.nan)
        else:
            best_x = self._best_x.copy()
        return OptimizationResult(best_x=best_x, best_cost=self._best_cost,
                                  evaluations=self._evaluations, history=self._history,
                                  status=status, message=message)

    def _run(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def _record_last_iteration(self) -> tuple[str, str]:
        """Record the iteration the budget ended (unless recorded); return status, message."""
        if self._history and self._history[-1].evaluations == self._evaluations:
            return 'completed', ''
        iteration = self._history[-1].iteration + 1 if self._history else 0
        try:
            self._end_iteration(iteration, getattr(self.settings, 'target_cost', -math.inf))
        except StopOptimization as stop:
            return stop.reason, stop.message
        except KeyboardInterrupt:
            return 'interrupted', 'interrupted by the user'
        return 'completed', ''

    def _checked_warm_start(self) -> np.ndarray | None:
        """Return ``settings.warm_start`` as an array, or None; ``UsageError`` if it is unfit."""
        warm = tuple(getattr(self.settings, 'warm_start', ()) or ())
        if not warm:
            return None
        point = np.asarray(warm, dtype=float)
        lower, upper = self._lower, self._upper
        if point.shape != lower.shape:
            raise UsageError(f'warm_start has {point.size} values, the problem has '
                             f'{lower.size} variables')
        outside = np.flatnonzero((point < lower) | (point > upper))
        if outside.size == 0:
            return point
        if np.ptp(lower) == 0 and np.ptp(upper) == 0:  # one box for every variable
            raise UsageError(f'warm_start {list(warm)} is outside the bounds '
                             f'[{lower[0]:g}, {upper[0]:g}]')
        index = int(outside[0])
        raise UsageError(f'warm_start {list(warm)}: entry {index} ({point[index]:g}) is '
                         f'outside its bounds [{lower[index]:g}, {upper[index]:g}]')

    def _start_points(self, n: int) -> np.ndarray:
        """Return ``n`` uniform points in the bounds; the first is the warm start, if any."""
        points = self._uniform(n)
        if self._warm_start is not None and n:
            points[0] = self._warm_start
        return points

    def _library_seed(self) -> int:
        """Return a seed for a library's own generator, drawn from the run's seed."""
        return int(self._rng.integers(1, 2 ** 31 - 1))

    @property
    def _lower(self) -> np.ndarray:
        return np.asarray(self._problem.lower, dtype=float)

    @property
    def _upper(self) -> np.ndarray:
        return np.asarray(self._problem.upper, dtype=float)

    def _uniform(self, n: int) -> np.ndarray:
        lower, upper = self._lower, self._upper
        return lower + self._rng.random((n, lower.size)) * (upper - lower)

    def _evaluate(self, candidates: np.ndarray) -> np.ndarray:
        candidates = np.atleast_2d(candidates)
        if self._budget:
            candidates = candidates[:self._budget - self._evaluations]
        costs = np.asarray(self._problem.evaluate(candidates), dtype=float).reshape(-1)
        if costs.shape[0] != candidates.shape[0]:
            raise ValueError('the problem returned the wrong number of costs')
        costs = np.where(np.isnan(costs), math.inf, costs)
        self._evaluations += candidates.shape[0]
        index = int(np.argmin(costs))
        if costs[index] < self._best_cost:
            self._best_cost = float(costs[index])
            self._best_x = candidates[index].copy()
        if self._budget and self._evaluations >= self._budget:
            raise _BudgetSpent()
        return costs

    def _end_iteration(self, iteration: int, target_cost: float) -> None:
        record = IterationRecord(iteration, self._evaluations, self._best_cost)
        self._history.append(record)
        if self._callback is not None and self._callback(record, self._best_x):
            raise StopOptimization('stopped', 'stopped by the callback')
        if self._best_cost <= target_cost:
            raise StopOptimization('target', f'reached the target cost {target_cost:g}')


MAX_POPULATION = 100_000  # candidates in one batch: beyond this a run only exhausts memory


def check_positive(name: str, value: float, minimum: float,
                   maximum: float = math.inf) -> None:
    """Raise ``UsageError`` unless ``minimum <= value <= maximum``."""
    if value < minimum:
        raise UsageError(f'{name} must be at least {minimum}, got {value}')
    if value > maximum:
        raise UsageError(f'{name} must be at most {maximum:,}, got {value:,}')


def check_population(name: str, value: int, minimum: int) -> None:
    """Raise ``UsageError`` unless ``minimum <= value <= MAX_POPULATION`` (a batch size)."""
    check_positive(name, value, minimum, MAX_POPULATION)


def check_bounds(lower: float, upper: float) -> None:
    """Raise ``UsageError`` unless ``upper > lower`` and the lower bound is not negative."""
    if lower < 0:
        raise UsageError(f'lower must be >= 0 (gains are non-negative), got {lower}')
    if not upper > lower:
        raise UsageError(f'upper ({upper}) must be above lower ({lower})')


@dataclass(frozen=True)
class LibrarySettings:
    """What the settings of every library optimizer share: target, bounds, budget, warm start."""

    target_cost: float = 0.0
    lower: float = GAIN_BOUNDS[0]
    upper: float = GAIN_BOUNDS[1]
    evaluations: int = 0  # 0: TABLE4_EVALUATIONS
    warm_start: tuple[float, ...] = ()

    def check_shared(self, first_batch: int) -> None:
        """Raise ``UsageError`` for bad bounds, a budget below ``first_batch``, a bad start."""
        check_bounds(self.lower, self.upper)
        check_budget(self, first_batch)


def check_budget(settings: Any, first_batch: int) -> None:
    """
    Raise ``UsageError`` for a budget or a warm start no run can use.

    ``settings.evaluations`` must be 0 (the default budget) or at least ``first_batch`` (one
    population); ``settings.warm_start`` must be empty, or 6 or 7 finite values whose six PID
    gains lie within the bounds (a seventh, ``k_lat``, must be >= 0; its own bounds are the
    problem's, checked when the run starts).
    """
    evaluations = settings.evaluations
    if evaluations < 0:
        raise UsageError(f'evaluations must be >= 0 (0: the default budget), got {evaluations}')
    if 0 < evaluations < first_batch:
        raise UsageError(f'evaluations ({evaluations}) must be at least one population '
                         f'({first_batch}), or 0 for the default budget')
    warm = settings.warm_start
    if not isinstance(warm, tuple) or any(
            isinstance(g, bool) or not isinstance(g, (int, float)) or not math.isfinite(g)
            for g in warm):
        raise UsageError(f'warm_start must be a list of finite numbers, got {warm!r}')
    if warm and len(warm) not in (PID_COUNT, PID_COUNT + 1):
        raise UsageError(f'warm_start must have {PID_COUNT} gains ({" ".join(GAIN_NAMES)}) or '
                         f'{PID_COUNT + 1} (and k_lat), got {len(warm)}')
    if len(warm) > PID_COUNT and warm[PID_COUNT] < 0:
        raise UsageError(f'warm_start: k_lat must be >= 0, got {warm[PID_COUNT]:g}')
    if any(g < settings.lower or g > settings.upper for g in warm[:PID_COUNT]):
        raise UsageError(f'warm_start {list(warm)} is outside the bounds '
                         f'[{settings.lower:g}, {settings.upper:g}]')


__all__ = ['Callback', 'check_bounds', 'check_budget', 'check_positive', 'IterationRecord',
           'OptimizationResult', 'Optimizer', 'Problem', 'settings_from_dict',
           'StopOptimization', 'TABLE4_EVALUATIONS', 'LibrarySettings']
