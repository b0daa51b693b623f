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
Safe tuning on a live plant: a trust region around gains already run without a violation.

The search (after SafeOpt's idea, without its Gaussian process: the model of the robot is the
prediction, and the live episodes are few) starts from certified gains and spends a budget of
live episodes. Before each episode it draws ``proposals`` candidates in the trust region
around the best certified safe gains (each gain scaled by ``exp(u)``, ``|u| <= radius``; a
gain at 0 stays 0), keeps those that meet the margin constraints on the model (``deficit ==
0``) and those nearer to gains run safely than to any violation, and runs the one the model
predicts best among the few it also predicts safe (``predicted_violation``). An episode is a
violation when its outcome is not ``tracked`` (``aborted`` included: ended where it passed
the bound) or its cross-track error passes ``max_cross_track``: the region halves and the
search goes back to the best certified gains. A safe episode that improves the live
cross-track RMS is certified (``certified``) and, when it passes, becomes the new centre and
the region grows by half (up to ``max_radius``); gains that fail certification are never the
centre nor the result, so every centre and the result are certified gains run without a
violation. Why not a library: SafeOpt's package is unmaintained and needs a GP per
constraint; the prediction here is the identified model itself, which the tuner already has.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Callable, Sequence

from diffdrive_pid.core.errors import UsageError
import numpy as np

LIVE_SCORE = 'cross_track_rms'   # what the live episodes are judged by (m)
CHECKED = 5                      # best-predicted candidates asked for a predicted violation
PREDICTED_SHARE = 0.5            # of max_cross_track: the model's bound for a candidate


@dataclass(frozen=True)
class SafeSettings:
    """The budget and the trust region of a safe search."""

    budget: int = 30               # live episodes, the certified start's included
    radius: float = 0.2            # initial trust region, log-gain units
    max_radius: float = 0.5
    min_radius: float = 0.01       # below it the search has nowhere safe left to go
    proposals: int = 64            # candidates drawn in the region per episode
    max_cross_track: float = 0.1   # m: a live episode beyond it is a violation
    seed: int = 0

    def checked(self) -> 'SafeSettings':
        """Return the settings, or raise ``UsageError`` naming the bad one."""
        if not 1 <= self.budget <= 10_000:
            raise UsageError(f'the safe budget must be 1 to 10000 episodes, got {self.budget}')
        for name in ('radius', 'max_radius', 'min_radius', 'max_cross_track'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise UsageError(f'{name} must be a finite number > 0, got {value!r}')
        if not self.min_radius <= self.radius <= self.max_radius:
            raise UsageError('the safe radius must lie between its minimum and maximum')
        if not 1 <= self.proposals <= 100_000:
            raise UsageError(f'proposals must be 1 to 100000, got {self.proposals}')
        return self


@dataclass
class SafeEpisode:
    """One live episode: its gains, record, and whether it violated a bound."""

    gains: list[float]
    record: dict
    violation: str            # '' when safe
    predicted: float | None   # the model's cost of these gains (None: the start)
    radius: float
    uncertified: str = ''     # why a safe improvement failed certification ('' otherwise)


@dataclass
class SafeResult:
    """What a safe search did: every live episode, the best certified safe gains, how it ended."""

    best: list[float]
    best_score: float
    episodes: list[SafeEpisode] = field(default_factory=list)
    status: str = 'completed'   # completed | interrupted | unsafe_start | no_safe_proposal
    message: str = ''

    @property
    def violations(self) -> int:
        """Return how many live episodes violated a bound."""
        return sum(1 for episode in self.episodes if episode.violation)


def violation_of(record: dict, max_cross_track: float) -> str:
    """Return why a live episode's record violates the bounds, or ``''``."""
    outcome = record.get('outcome')
    if outcome == 'aborted':
        return f'aborted: {record.get("aborted")}'
    if outcome != 'tracked':
        return f'outcome {outcome}'
    cross = record.get('cross_track_max')
    if cross is None or not cross <= max_cross_track:
        return f'cross-track error {cross} m beyond {max_cross_track:g} m'
    return ''


def proposals_around(centre: Sequence[float], radius: float, count: int,
                     rng: np.random.Generator, lower: np.ndarray, upper: np.ndarray
                     ) -> np.ndarray:
    """Return ``count`` gain vectors: each gain of ``centre`` times ``exp(u)``, ``|u| <= r``."""
    centre = np.asarray(centre, dtype=float)
    steps = rng.uniform(-radius, radius, size=(count, centre.size))
    return np.clip(centre * np.exp(steps), lower, upper)


def nearer_the_safe(batch: np.ndarray, safe: Sequence, unsafe: Sequence) -> np.ndarray:
    """Keep the rows nearer (in log gains) to a gain vector run safely than to a violation."""
    if not unsafe:
        return batch

    def logs(points):
        return np.log(np.maximum(np.asarray(points, dtype=float), 1e-12))
    rows = logs(batch)
    to_safe = np.min(np.linalg.norm(rows[:, None] - logs(safe)[None], axis=2), axis=1)
    to_unsafe = np.min(np.linalg.norm(rows[:, None] - logs(unsafe)[None], axis=2), axis=1)
    return batch[to_safe < to_unsafe]


def _choose(batch, safe_points, unsafe_points, deficit, predict, predicted_violation):
    """Return ``(gains, predicted cost, '')`` of the candidate to run, or ``(None, None, why)``."""
    batch = nearer_the_safe(batch, safe_points, unsafe_points)
    safe = np.asarray([row for row in batch if deficit(row) == 0.0])
    if not len(safe):
        return None, None, 'no candidate near the best gains meets the margins'
    costs = np.asarray(predict(safe), dtype=float)
    for index in np.argsort(costs, kind='stable')[:CHECKED]:
        gains = [float(g) for g in safe[int(index)]]
        if not predicted_violation(gains):
            return gains, float(costs[int(index)]), ''
    return None, None, 'the model expects every candidate near the best to violate'


def safe_search(start: Sequence[float], live: Callable[[list[float]], dict],
                predict: Callable[[np.ndarray], np.ndarray],
                deficit: Callable[[Sequence[float]], float], settings: SafeSettings,
                lower: np.ndarray, upper: np.ndarray,
                stopped: Callable[[], bool] = lambda: False,
                predicted_violation: Callable[[list[float]], str] = lambda gains: '',
                certified: Callable[[list[float]], str] = lambda gains: ''
                ) -> SafeResult:
    """
    Run the safe search from ``start`` (module doc).

    ``live(gains)`` runs one episode on the plant and returns its record; ``predict(batch)``
    the model's cost of each row; ``deficit(gains)`` how far the gains miss the margins (0:
    met); ``predicted_violation(gains)`` why the model expects a violation, or ``''`` (asked
    of the best-predicted candidates in turn, at most ``CHECKED`` of them); ``certified(gains)``
    why gains fail certification, or ``''`` (asked of each safe improvement; ``start`` is
    certified). ``stopped()`` is asked before each episode.
    """
    settings = settings.checked()
    rng = np.random.default_rng(settings.seed)
    start = [float(g) for g in start]
    record = live(start)
    problem = violation_of(record, settings.max_cross_track)
    result = SafeResult(start, float(record.get(LIVE_SCORE) or math.inf),
                        [SafeEpisode(start, record, problem, None, settings.radius)])
    if problem:
        result.status, result.message = 'unsafe_start', f'the certified start violated: {problem}'
        return result
    radius = settings.radius
    safe_points, unsafe_points = [start], []
    while len(result.episodes) < settings.budget:
        if stopped():
            result.status, result.message = 'interrupted', 'stopped'
            return result
        gains, predicted, why_none = _choose(
            proposals_around(result.best, radius, settings.proposals, rng, lower, upper),
            safe_points, unsafe_points, deficit, predict, predicted_violation)
        if gains is None:
            radius /= 2.0
            if radius < settings.min_radius:
                result.status, result.message = 'no_safe_proposal', why_none
                return result
            continue
        record = live(gains)
        problem = violation_of(record, settings.max_cross_track)
        result.episodes.append(SafeEpisode(gains, record, problem, predicted,
                                           radius))
        if problem:
            radius = max(settings.min_radius, radius / 2.0)
            unsafe_points.append(gains)
            continue
        safe_points.append(gains)
        score = float(record.get(LIVE_SCORE) or math.inf)
        if score < result.best_score:
            result.episodes[-1].uncertified = certified(gains)
            if not result.episodes[-1].uncertified:
                result.best, result.best_score = gains, score
                radius = min(settings.max_radius, radius * 1.5)
    return result
