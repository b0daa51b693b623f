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

"""Human-readable tables of episode metrics (the layout of the paper's Tables 6 and 7)."""

from __future__ import annotations

from typing import Sequence

from diffdrive_pid.core.control import ALL_GAIN_NAMES
from diffdrive_pid.core.metrics import DIVERGENCE_DISTANCE

ROWS = (('e_x', 'mse_x'), ('e_y', 'mse_y'), ('e_theta', 'mse_theta'),
        ('total (eq 12)', 'mse'), ('along-track', 'mse_along'), ('lateral', 'mse_lateral'))
CROSS_TRACK_ROWS = (('cross-track RMS', 'cross_track_rms'),
                    ('cross-track max', 'cross_track_max'))  # metres, shown in mm
EFFORT_ROWS = (('peak torque', 'peak_torque', 'N m', '.4f'),
               ('RMS torque', 'rms_torque', 'N m', '.4f'),
               ('torque total variation', 'torque_total_variation', 'N m', '.4g'),
               ('saturated fraction', 'saturated_fraction', '', '.3f'),
               ('e_d sign changes', 'distance_error_sign_changes', '', 'd'))


def format_gains(gains: Sequence[float]) -> str:
    """Return ``kp1=... ki1=...`` for six gains, and ``k_lat=...`` for a seventh."""
    return '  '.join(f'{name}={value:.6g}' for name, value in zip(ALL_GAIN_NAMES, gains))


def format_metrics_table(record: dict, title: str = '') -> str:
    """
    Return the MSE table of one episode (or the divergence notice) and its outcome.

    Beside the MSEs: the cross-track RMS and largest error (MODEL.md, "Converging to the
    path"), and the ``outcome`` line (``tracked | lost | limit_cycle | diverged``).
    """
    lines = [title] if title else []
    if record['diverged']:
        lines.append(f'  DIVERGED at t = {record["t_diverged"]:.2f} s (position error above '
                     f'{DIVERGENCE_DISTANCE:g} m or non-finite): no MSE')
    else:
        lines.append(f'  {"MSE":<30}{"value":>14}')
        for label, key in ROWS:
            lines.append(f'  {label:<30}{record[key]:>14.4e}')
        if record.get('effort_cost'):
            lines.append(f'  {"cost J (with effort)":<30}'
                         f'{record["mse"] + record["effort_cost"]:>14.4e}')
        for label, key in CROSS_TRACK_ROWS:
            if record.get(key) is not None:
                lines.append(f'  {label:<30}{1e3 * record[key]:>14.4g} mm')
    if record.get('outcome') is not None:
        lines.append(f'  {"outcome":<30}{record["outcome"]:>14}')
    lines.append(format_effort_table(record))
    return '\n'.join(lines)


def format_effort_table(record: dict) -> str:
    """Return the torque rows: how hard the controller works (up to a divergence)."""
    until = ' (until the divergence)' if record['diverged'] else ''
    lines = [f'  {"effort" + until:<30}{"value":>14}']
    for label, key, unit, form in EFFORT_ROWS:
        value = record.get(key)
        text = 'n/a' if value is None else format(value, form)
        lines.append(f'  {label:<30}{text:>14}{" " + unit if unit else ""}')
    return '\n'.join(lines)
