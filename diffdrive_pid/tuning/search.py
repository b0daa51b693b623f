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
The search space of a tuning problem: the six PID gains, and ``k_lat`` when it is searched.

A problem (pymoo's split) holds per-dimension ``lower`` and ``upper`` arrays: six entries,
``[kp1, ki1, kd1, kp2, ki2, kd2]`` in one box ``[lower, upper]`` (the paper's ``[0, 200]``
by default), or seven, the lateral gain ``k_lat`` (MODEL.md, "Converging to the path") last
in its own box (``LATERAL_GAIN_BOUNDS``, ``[0, 20]`` 1/m by default, or a scenario set's
``bounds.lateral_gain``). A candidate of six runs with the scenario's
``controller.lateral_gain``; ``full_gains`` gives the seven gains a controller runs with.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Sequence

from diffdrive_pid.core.control import ALL_GAIN_NAMES, GAIN_NAMES
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import GAIN_BOUNDS, LATERAL_GAIN_BOUNDS
import numpy as np

PID_COUNT = len(GAIN_NAMES)  # 6
ALL_COUNT = len(ALL_GAIN_NAMES)  # 7: k_lat last


@dataclass(frozen=True)
class SearchSpace:
    """
    The box the optimizers search: every PID gain in ``[lower, upper]``, ``k_lat`` in its own.

    ``lateral`` is ``(low, high)`` of ``k_lat`` when it is searched (``n_var`` 7), else
    ``None`` (``n_var`` 6: ``k_lat`` stays the scenario's ``controller.lateral_gain``).
    """

    lower: float = GAIN_BOUNDS[0]
    upper: float = GAIN_BOUNDS[1]
    lateral: tuple[float, float] | None = None

    @classmethod
    def of_problem(cls, problem: Any) -> 'SearchSpace':
        """Return the space of a problem's ``lower`` and ``upper`` (one PID box, a 7th)."""
        lower, upper = problem_bounds(problem.lower, problem.upper)
        lateral = (float(lower[PID_COUNT]), float(upper[PID_COUNT])) \
            if lower.size > PID_COUNT else None
        return cls(float(lower[0]), float(upper[0]), lateral)

    @property
    def tunes_lateral(self) -> bool:
        """Tell whether ``k_lat`` is a searched variable."""
        return self.lateral is not None

    @property
    def names(self) -> tuple[str, ...]:
        """Return the names of the searched variables, in order."""
        return ALL_GAIN_NAMES if self.tunes_lateral else GAIN_NAMES

    @property
    def n_var(self) -> int:
        """Return the number of searched variables: 6, or 7 with ``k_lat``."""
        return len(self.names)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the per-dimension ``(lower, upper)`` arrays of a problem."""
        lower = [float(self.lower)] * PID_COUNT
        upper = [float(self.upper)] * PID_COUNT
        if self.lateral is not None:
            lower.append(float(self.lateral[0]))
            upper.append(float(self.lateral[1]))
        return np.array(lower), np.array(upper)


def problem_bounds(lower: Any = GAIN_BOUNDS[0],
                   upper: Any = GAIN_BOUNDS[1]) -> tuple[np.ndarray, np.ndarray]:
    """
    Return a problem's ``(lower, upper)`` arrays from scalars (six gains) or arrays.

    Arrays must both have 6 or 7 entries (``SearchSpace.bounds``); raises ``ValueError``
    otherwise.
    """
    low = np.asarray(lower, dtype=float)
    high = np.asarray(upper, dtype=float)
    if low.ndim == 0 and high.ndim == 0:
        return np.full(PID_COUNT, float(low)), np.full(PID_COUNT, float(high))
    low, high = np.broadcast_arrays(np.atleast_1d(low), np.atleast_1d(high))
    if low.ndim != 1 or low.size not in (PID_COUNT, ALL_COUNT):
        raise ValueError(f'bounds must have {PID_COUNT} or {ALL_COUNT} entries, '
                         f'got shape {low.shape}')
    return low.astype(float).copy(), high.astype(float).copy()


def lateral_search(tune_lateral: int, set_bounds: tuple[float, float] | None
                   ) -> tuple[float, float] | None:
    """
    Return the bounds of ``k_lat`` if it is searched, else ``None``.

    ``tune_lateral`` -1 (the default) follows the set: searched when it has
    ``bounds.lateral_gain``; 1 searches it (in the set's bounds, else ``LATERAL_GAIN_BOUNDS``);
    0 keeps it at the scenario's ``controller.lateral_gain``.
    """
    if tune_lateral == 0 or (tune_lateral == -1 and set_bounds is None):
        return None
    return tuple(set_bounds or LATERAL_GAIN_BOUNDS)


def full_gains(gains: Sequence[float], lateral_gain: float) -> list[float]:
    """Return the seven gains a controller runs with: ``gains``, ``k_lat`` appended to six."""
    values = [float(g) for g in gains]
    if len(values) == PID_COUNT:
        values.append(float(lateral_gain))
    return values


def fit_warm_start(gains: Sequence[float], space: SearchSpace, lateral_gain: float,
                   where: str = 'warm start', drop_lateral: bool = False) -> tuple[float, ...]:
    """
    Return a start point of ``space.n_var`` entries, or raise ``UsageError``.

    Six gains in a space with ``k_lat`` get the scenario's ``lateral_gain`` (clipped to
    ``k_lat``'s bounds); seven in a space without it are refused (the 7th would be dropped)
    unless ``drop_lateral`` (a rule's start, whose ``k_lat`` the search keeps fixed).
    """
    values = [float(g) for g in gains]
    if len(values) not in (PID_COUNT, ALL_COUNT):
        raise UsageError(f'{where}: expected {PID_COUNT} or {ALL_COUNT} gains, '
                         f'got {len(values)}')
    if space.tunes_lateral and len(values) == PID_COUNT:
        low, high = space.lateral
        values.append(min(max(float(lateral_gain), low), high))
    elif not space.tunes_lateral and len(values) == ALL_COUNT:
        if not drop_lateral:
            raise UsageError(f'{where} has 7 gains but k_lat is not searched: give 6, or '
                             'search k_lat (--tune-lateral, or bounds.lateral_gain in the set)')
        values = values[:PID_COUNT]
    lower, upper = space.bounds()
    for name, value, low, high in zip(space.names, values, lower, upper):
        if not math.isfinite(value) or not low <= value <= high:
            raise UsageError(f'{where}: {name} = {value:g} is outside its bounds '
                             f'[{low:g}, {high:g}]')
    return tuple(values)


__all__ = ['fit_warm_start', 'full_gains', 'lateral_search', 'problem_bounds', 'SearchSpace']
