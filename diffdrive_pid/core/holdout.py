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
Held-out summaries: what a set of episode records says, by outcome first.

``holdout_summary`` gives the MSE and cross-track statistics of the records that did not
diverge and the count of each ``outcome`` (``core.metrics.OUTCOMES``: ``tracked``, ``lost``,
``limit_cycle``, ``diverged``; MODEL.md, "Converging to the path"). The check fails closed:
it passes only when there are episodes and every one is ``tracked``; a record without an
outcome counts as ``diverged`` if it says so, else as ``unknown``. Under a torque limit
nothing reaches the divergence distance, so the diverged fraction alone says nothing there.
"""

from __future__ import annotations

from diffdrive_pid.core.metrics import OUTCOMES
import numpy as np

UNKNOWN = 'unknown'  # the outcome of a record that has none (it fails the check)


def _value(record: dict, key: str) -> float | None:
    value = record.get(key)
    return None if value is None else float(value)


def outcome_counts(records: list[dict]) -> dict[str, int]:
    """
    Return how many ``records`` had each outcome (``OUTCOMES``, every one present).

    A record without a known ``outcome`` counts as ``diverged`` if it says so, else as
    ``unknown`` (a key present only then).
    """
    counts = dict.fromkeys(OUTCOMES, 0)
    for record in records:
        outcome = record.get('outcome')
        if outcome not in OUTCOMES:
            outcome = 'diverged' if record.get('diverged') else UNKNOWN
        counts[outcome] = counts.get(outcome, 0) + 1
    return counts


def holdout_summary(records: list[dict]) -> dict:
    """
    Summarize held-out metric records (``diverged``, ``mse``, ``outcome``, ...).

    The MSE and cross-track RMS statistics (median, 90th percentile by linear interpolation,
    worst) and the largest peak torque and cross-track error are over the episodes that did
    not diverge, ``None`` when there are none; a missing or ``None`` value is left out.
    ``outcomes`` counts each outcome and ``outcome_fractions`` gives their fractions;
    ``failed`` counts the episodes not ``tracked`` and ``passed`` is True only when there are
    episodes and every one is ``tracked`` (fail closed).
    """
    n = len(records)
    kept = [record for record in records if not record.get('diverged')]

    def values(key):
        return [v for v in (_value(record, key) for record in kept) if v is not None]

    mse, torque = values('mse'), values('peak_torque')
    cross, cross_max = values('cross_track_rms'), values('cross_track_max')
    counts = outcome_counts(records)
    failed = n - counts['tracked']
    return {
        'scenarios': n,
        'diverged_fraction': (n - len(kept)) / n if n else None,
        'mse_median': float(np.median(mse)) if mse else None,
        'mse_p90': float(np.percentile(mse, 90)) if mse else None,
        'mse_worst': float(max(mse)) if mse else None,
        'peak_torque_max': float(max(torque)) if torque else None,
        'cross_track_rms_median': float(np.median(cross)) if cross else None,
        'cross_track_rms_p90': float(np.percentile(cross, 90)) if cross else None,
        'cross_track_max_worst': float(max(cross_max)) if cross_max else None,
        'outcomes': counts,
        'outcome_fractions': {key: (count / n if n else None) for key, count in counts.items()},
        'failed': failed,
        'failed_fraction': failed / n if n else None,
        'passed': bool(n) and failed == 0,
    }


def set_summary(records: list[dict], paths: list[str]) -> dict:
    """
    Return ``holdout_summary(records)``, with ``by_path`` when they span more than one path.

    ``paths`` names each record's path (``ScenarioSet.training_paths``, ``holdout_paths``);
    ``by_path`` maps each name, in first-seen order, to the summary of its records.
    """
    if len(paths) != len(records):
        raise ValueError(f'{len(records)} records but {len(paths)} path names')
    summary = holdout_summary(records)
    if len(set(paths)) > 1:
        groups: dict[str, list[dict]] = {}
        for record, path in zip(records, paths):
            groups.setdefault(path, []).append(record)
        summary['by_path'] = {path: holdout_summary(group) for path, group in groups.items()}
    return summary


def path_lines(summary: dict) -> list[str]:
    """Return one line per path of a ``set_summary``'s ``by_path`` (none without it)."""
    return [f'{path}: {holdout_line(part).split(": ", 1)[1]}'
            for path, part in (summary.get('by_path') or {}).items()]


def failed_text(summary: dict) -> str:
    """Return ``'3 of 64 not tracked (2 lost, 1 limit_cycle)'`` of a ``holdout_summary``."""
    counts = summary.get('outcomes') or {}
    parts = [f'{count} {name}' for name, count in counts.items()
             if name != 'tracked' and count]
    n = summary.get('scenarios', 0)
    if not n:
        return 'no episodes to check'
    return (f'{summary.get("failed", n)} of {n} not tracked'
            + (f' ({", ".join(parts)})' if parts else ''))


def holdout_line(summary: dict) -> str:
    """Return a one-line human summary of ``holdout_summary``."""
    def number(key):
        value = summary.get(key)
        return 'n/a' if value is None else f'{value:.4g}'
    n = summary.get('scenarios', 0)
    counts = summary.get('outcomes')
    fraction = summary.get('diverged_fraction')
    parts = [f'holdout: {n} scenarios']
    if counts is not None and n:
        parts.append(', '.join(f'{100 * count / n:.3g} % {name}' for name, count
                               in counts.items() if count or name == 'tracked'))
    else:
        parts.append('diverged n/a' if fraction is None else f'{100 * fraction:.3g} % diverged')
    if summary.get('mse_median') is not None:
        parts.append(f'MSE median {number("mse_median")} p90 {number("mse_p90")} '
                     f'worst {number("mse_worst")}')
    if summary.get('cross_track_rms_median') is not None:
        median, p90 = (1e3 * summary[key] for key in ('cross_track_rms_median',
                                                      'cross_track_rms_p90'))
        parts.append(f'cross-track RMS median {median:.3g} mm p90 {p90:.3g} mm')
    if summary.get('peak_torque_max') is not None:
        parts.append(f'peak torque {number("peak_torque_max")} N m')
    return ', '.join(parts)
