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

"""Figures of the reproduction report: convergence over seeds and the best runs' paths."""

from __future__ import annotations

from pathlib import Path

from diffdrive_pid.core.metrics import DIVERGED_COST
import matplotlib
matplotlib.use('Agg')  # files only, no display  # noqa: I202
from matplotlib import pyplot  # noqa: E402, I100
import numpy as np  # noqa: E402

COLOURS = {'ga': 'tab:orange', 'abc': 'tab:blue'}
NAMES = {'ga': 'GA', 'abc': 'ABC'}


def convergence_figure(runs: dict, path: Path, title: str) -> Path:
    """Plot the median best cost against evaluations, with the min-max band over seeds."""
    figure, axes = pyplot.subplots(figsize=(7, 4.2))
    for algorithm, seed_runs in runs.items():
        length = min(len(run.history_cost) for run in seed_runs)
        costs = np.array([run.history_cost[:length] for run in seed_runs], dtype=float)
        costs[costs >= DIVERGED_COST] = np.inf  # diverged: worse than any finite cost
        evaluations = np.median([run.history_evaluations[:length] for run in seed_runs], axis=0)
        median = np.median(costs, axis=0)
        low, high = np.min(costs, axis=0), np.max(costs, axis=0)
        median, low, high = (np.where(np.isfinite(a), a, np.nan) for a in (median, low, high))
        name = NAMES.get(algorithm, algorithm)
        axes.plot(evaluations, median, color=COLOURS.get(algorithm), label=f'{name} median')
        axes.fill_between(evaluations, low, high, color=COLOURS.get(algorithm), alpha=0.2,
                          label=f'{name} min-max (drawn once no seed diverges)')
    axes.set_yscale('log')
    axes.set_xlabel('episodes evaluated')
    axes.set_ylabel('best cost, eq 12 MSE [m$^2$ + rad$^2$]')
    axes.set_title(title)
    axes.grid(True, which='both', alpha=0.3)
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    pyplot.close(figure)
    return path


def paths_figure(traces: dict, path: Path, title: str) -> Path:
    """Plot the best runs' paths against the reference, and their errors against time."""
    figure, (axes_path, axes_error) = pyplot.subplots(1, 2, figsize=(11, 4.2))
    first = next(iter(traces.values()))
    axes_path.plot(first['x_d'], first['y_d'], 'k--', label='reference')
    for algorithm, trace in traces.items():
        name = NAMES.get(algorithm, algorithm)
        axes_path.plot(trace['x'], trace['y'], color=COLOURS.get(algorithm), label=name)
        distance = np.hypot(trace['e_x'], trace['e_y'])
        axes_error.semilogy(trace['t'], np.maximum(distance, 1e-12),
                            color=COLOURS.get(algorithm), label=f'{name} |e_xy| [m]')
        axes_error.semilogy(trace['t'], np.maximum(np.abs(trace['e_theta']), 1e-12),
                            color=COLOURS.get(algorithm), linestyle=':',
                            label=f'{name} |e_theta| [rad]')
    axes_path.set_xlabel('x [m]')
    axes_path.set_ylabel('y [m]')
    axes_path.set_aspect('equal', adjustable='datalim')
    axes_path.set_title(title)
    axes_path.legend()
    axes_error.set_xlabel('t [s]')
    axes_error.set_ylabel('error magnitude')
    axes_error.set_title('tracking errors')
    axes_error.legend(fontsize='small')
    for axes in (axes_path, axes_error):
        axes.grid(True, alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    pyplot.close(figure)
    return path
