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
Statistics of tuning runs over seeds: quantiles of costs, the best cost after N episodes, ranks.

``cost_quantile`` never interpolates between a real and a diverged cost; ``best_after`` and
``seed_quantiles`` read the runs' convergence histories (``RunRecord``); ``rank_test`` is the
Friedman test over blocks (seeds) with Holm-corrected (``holm``) pairwise Wilcoxon signed-rank
tests, costs compared to ``TIE_DIGITS`` significant digits (``tie_rounded``).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Sequence

from diffdrive_pid.core.metrics import DIVERGED_COST
from diffdrive_pid.experiments.runner import RunRecord
import numpy as np

ALPHA = 0.05  # family-wise error rate of the Holm-corrected pairwise tests
# Costs equal to this many significant digits are ties in the tests (the kernels agree to
# 1e-9 relative, so smaller differences are not findings).
TIE_DIGITS = 9
CURVE_POINTS = 400  # episodes on the grid of a convergence curve (seed_quantiles)


def best_after(run: RunRecord, episodes: int) -> float:
    """Return the best cost known after the last iteration ending at or before ``episodes``."""
    best = math.inf
    for used, cost in zip(run.history_evaluations, run.history_cost):
        if used > episodes:
            break
        best = cost
    return best


def cost_quantile(values: Sequence[float], q: float) -> float:
    """
    Return the ``q`` quantile of costs, linearly interpolated as numpy's default.

    Where the interpolation would mix a real cost with a diverged, constrained or infinite one
    (``>= DIVERGED_COST``) it returns the worse of the two, so a median between a stable and
    a diverged run reads as diverged, never as a number between them.
    """
    ordered = np.sort(np.asarray(values, dtype=float).reshape(-1))
    position = q * (ordered.size - 1)
    low, high = ordered[int(math.floor(position))], ordered[int(math.ceil(position))]
    if high >= DIVERGED_COST or low == high:
        return float(high)
    return float(low + (high - low) * (position - math.floor(position)))


def tie_rounded(costs: np.ndarray, digits: int = TIE_DIGITS) -> np.ndarray:
    """Return ``costs`` rounded to ``digits`` significant digits (ties for the tests)."""
    return np.array([float(f'{c:.{digits - 1}e}') if math.isfinite(c) else c
                     for c in np.asarray(costs, dtype=float).reshape(-1)]).reshape(np.shape(costs))


def holm(p_values: Sequence[float]) -> list[float]:
    """Return Holm's step-down adjusted p-values, in the order given."""
    p = np.asarray(p_values, dtype=float)
    order = np.argsort(p, kind='stable')
    m = p.size
    adjusted = np.empty(m)
    running = 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[index]))
        adjusted[index] = running
    return [float(v) for v in adjusted]


def smallest_wilcoxon_p(blocks: int) -> float:
    """
    Return the smallest two-sided Wilcoxon signed-rank p-value ``blocks`` pairs can give.

    Every difference of one sign and all of distinct size: ``2 / 2**blocks`` exactly for the
    exact distribution scipy uses up to 50 pairs (its normal approximation beyond); 1 without
    pairs. Holm multiplies the smallest of ``m`` p-values by ``m``.
    """
    from scipy.stats import wilcoxon
    if blocks < 1:
        return 1.0
    return float(wilcoxon(np.arange(1.0, blocks + 1.0)).pvalue)


@dataclass
class RankTest:
    """A Friedman test over blocks (seeds) and its Holm-corrected pairwise Wilcoxon tests."""

    algorithms: list[str]
    blocks: int
    mean_ranks: dict[str, float]
    statistic: float | None
    p_value: float | None
    pairs: list[dict[str, Any]]  # a, b, wins_a, wins_b, ties, p, p_holm, better

    def ranking(self) -> list[str]:
        """Return the algorithms by mean rank, best (lowest) first."""
        return sorted(self.algorithms, key=lambda a: (self.mean_ranks[a], a))

    def smallest_holm_p(self) -> float:
        """Return the smallest Holm-adjusted p any pair could reach with these blocks."""
        return min(1.0, len(self.pairs) * smallest_wilcoxon_p(self.blocks))

    def significant_pairs(self) -> list[dict[str, Any]]:
        """Return every pair with a ``better`` one (Holm p < ``ALPHA``), smallest p first."""
        return sorted((p for p in self.pairs if p['better']), key=lambda p: p['p_holm'])


def rank_test(costs: dict[str, np.ndarray], digits: int = TIE_DIGITS) -> RankTest:
    """
    Friedman test of ``costs`` (algorithm -> cost per block, the same blocks) and the pairs.

    Costs are compared to ``digits`` significant digits. Each pair gets a two-sided
    Wilcoxon signed-rank test (``p = 1`` when every block ties), the ``m`` pairs' p-values
    Holm-corrected; ``better`` names the pair's algorithm with the lower median difference
    when ``p_holm < ALPHA``.
    """
    from scipy.stats import friedmanchisquare, rankdata, wilcoxon
    algorithms = list(costs)
    matrix = np.column_stack([tie_rounded(costs[a], digits) for a in algorithms])
    ranks = np.apply_along_axis(rankdata, 1, matrix)
    mean_ranks = {a: float(ranks[:, i].mean()) for i, a in enumerate(algorithms)}
    statistic = p_value = None
    if len(algorithms) >= 3 and matrix.shape[0] >= 2:
        if np.all(matrix == matrix[:, :1]):
            statistic, p_value = 0.0, 1.0
        else:
            test = friedmanchisquare(*matrix.T)
            statistic, p_value = float(test.statistic), float(test.pvalue)
    pairs = []
    for i in range(len(algorithms)):
        for j in range(i + 1, len(algorithms)):
            a, b = matrix[:, i], matrix[:, j]
            finite = np.isfinite(a) & np.isfinite(b)
            difference = a[finite] - b[finite]
            if not np.any(difference != 0):
                p = 1.0
            else:
                p = float(wilcoxon(a[finite], b[finite]).pvalue)
            pairs.append({'a': algorithms[i], 'b': algorithms[j],
                          'wins_a': int(np.sum(a < b)), 'wins_b': int(np.sum(b < a)),
                          'ties': int(np.sum(a == b)), 'p': p,
                          'median_difference': float(np.median(a - b))})
    for pair, adjusted in zip(pairs, holm([pair['p'] for pair in pairs])):
        pair['p_holm'] = adjusted
        pair['better'] = None
        if adjusted < ALPHA and pair['median_difference'] != 0:
            pair['better'] = pair['a'] if pair['median_difference'] < 0 else pair['b']
    return RankTest(algorithms, matrix.shape[0], mean_ranks, statistic, p_value, pairs)


def seed_quantiles(runs: Sequence[RunRecord], points: int = CURVE_POINTS
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    Return ``(episodes, median, q1, q3)`` of the best cost so far over the runs.

    On a grid of episodes from 1 to the largest budget used; a run's best cost at ``x`` is
    that of its last iteration ending at or before ``x`` (inf before its first), diverged
    costs count as inf, so a quartile is finite only where enough runs have a stable best.
    """
    top = max(r.history_evaluations[-1] for r in runs)
    episodes = np.unique(np.linspace(1, top, points).round())
    curves = np.empty((len(runs), episodes.size))
    for row, run in enumerate(runs):
        used = np.asarray(run.history_evaluations)
        cost = np.asarray(run.history_cost, dtype=float)
        cost = np.where(cost >= DIVERGED_COST, np.inf, cost)
        index = np.searchsorted(used, episodes, side='right') - 1
        curves[row] = np.where(index >= 0, cost[np.maximum(index, 0)], np.inf)
    q1, median, q3 = (np.array([cost_quantile(column, q) for column in curves.T])
                      for q in (0.25, 0.5, 0.75))
    return episodes, median, q1, q3


__all__ = ['ALPHA', 'best_after', 'cost_quantile', 'CURVE_POINTS', 'holm', 'rank_test',
           'RankTest', 'seed_quantiles', 'smallest_wilcoxon_p', 'TIE_DIGITS', 'tie_rounded']
