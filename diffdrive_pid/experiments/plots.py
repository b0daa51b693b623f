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
The paper's figures as PNG files (matplotlib, Agg canvas; no display needed).

Each function draws one figure from arrays and returns the written path: the path against the
reference (Figs 6 and 10), one tracking error against time (Figs 7 to 9 and 11 to 13), the
wheel torques, optimizer convergence curves (and their quartile bands over seeds). Several
runs can share one figure (a mapping ``label -> arrays``), as the paper draws GA and ABC
together. Every file is written atomically (a temporary file in the same folder, a rename).
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Mapping, Sequence

from diffdrive_pid.core.files import write_atomic
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

DPI = 110


def _figure(title: str) -> tuple[Figure, object]:
    figure = Figure(figsize=(6.4, 4.8), dpi=DPI, layout='constrained')
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    if title:
        axes.set_title(title)
    axes.grid(True, alpha=0.3)
    return figure, axes


def _save(figure: Figure, path: str | os.PathLike) -> Path:
    """Render the PNG in memory, then write it atomically (never a 0-byte or half figure)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    figure.savefig(buffer, format='png')
    write_atomic(path, buffer.getvalue())
    return path


def path_figure(path: str | os.PathLike, reference: tuple[Sequence[float], Sequence[float]],
                runs: Mapping[str, tuple[Sequence[float], Sequence[float]]],
                title: str = 'Path and reference') -> Path:
    """Draw the reference path (dashed) and each run's path in the x-y plane."""
    figure, axes = _figure(title)
    axes.plot(reference[0], reference[1], 'k--', linewidth=1.5, label='reference')
    for label, (x, y) in runs.items():
        axes.plot(x, y, linewidth=1.2, label=label)
    axes.set_xlabel('x [m]')
    axes.set_ylabel('y [m]')
    axes.set_aspect('equal', adjustable='datalim')
    axes.legend(loc='best')
    return _save(figure, path)


def error_figure(path: str | os.PathLike,
                 runs: Mapping[str, tuple[Sequence[float], Sequence[float]]],
                 ylabel: str, title: str = '') -> Path:
    """Draw one tracking error against time for each run (``label -> (t, error)``)."""
    figure, axes = _figure(title)
    for label, (t, error) in runs.items():
        axes.plot(t, error, linewidth=1.2, label=label)
    axes.set_xlabel('t [s]')
    axes.set_ylabel(ylabel)
    axes.ticklabel_format(axis='y', style='sci', scilimits=(-2, 3))
    if len(runs) > 1:
        axes.legend(loc='best')
    return _save(figure, path)


def torque_figure(path: str | os.PathLike, t: Sequence[float], tau_right: Sequence[float],
                  tau_left: Sequence[float], title: str = 'Wheel torques') -> Path:
    """Draw the right and left wheel torques against time."""
    figure, axes = _figure(title)
    axes.plot(t, tau_right, linewidth=1.2, label=r'$\tau_R$ (right)')
    axes.plot(t, tau_left, linewidth=1.2, label=r'$\tau_L$ (left)')
    axes.set_xlabel('t [s]')
    axes.set_ylabel('torque [N m]')
    axes.legend(loc='best')
    return _save(figure, path)


def convergence_figure(path: str | os.PathLike,
                       curves: Mapping[str, tuple[Sequence[float], Sequence[float]]],
                       spreads: Mapping[str, tuple[Sequence[float], Sequence[float],
                                                   Sequence[float]]] | None = None,
                       xlabel: str = 'evaluations', ylabel: str = 'best cost (MSE, eq 12)',
                       title: str = 'Convergence', cap: float | None = None) -> Path:
    """
    Draw best cost against evaluations (log scale) for each curve ``label -> (x, cost)``.

    ``spreads`` adds shaded bands ``label -> (x, low, high)``; costs at or above ``cap``
    (the diverged ranking costs) are left out, and a figure without a finite cost says so.
    """
    figure, axes = _figure(title)
    drawn = False
    for label, (x, cost) in curves.items():
        x = np.asarray(x, dtype=float)
        cost = np.asarray(cost, dtype=float)
        keep = np.isfinite(cost) & (cost > 0)
        if cap is not None:
            keep &= cost < cap
        if keep.any():
            axes.plot(x[keep], cost[keep], drawstyle='steps-post', linewidth=1.4, label=label)
            drawn = True
    for label, (x, low, high) in (spreads or {}).items():
        low = np.asarray(low, dtype=float)
        high = np.asarray(high, dtype=float)
        keep = np.isfinite(low) & np.isfinite(high) & (low > 0)
        if cap is not None:
            keep &= high < cap
        if keep.any():
            axes.fill_between(np.asarray(x, dtype=float)[keep], low[keep], high[keep],
                              step='post', alpha=0.25, label=f'{label} spread')
            drawn = True
    if drawn:
        axes.set_yscale('log')
        axes.legend(loc='best')
    else:
        axes.text(0.5, 0.5, 'no finite cost (every candidate diverged)', ha='center',
                  va='center', transform=axes.transAxes)
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    return _save(figure, path)


def distribution_figure(path: str | os.PathLike, samples: Mapping[str, Sequence[float]],
                        ylabel: str = 'MSE (eq 12)', title: str = 'MSE over the scenarios',
                        diverged: Mapping[str, int] | None = None) -> Path:
    """Draw one box (log scale, every point shown) per label of ``samples``."""
    figure, axes = _figure(title)
    labels = list(samples)
    data = [np.asarray(samples[label], dtype=float) for label in labels]
    data = [values[np.isfinite(values) & (values > 0)] for values in data]
    names = [f'{label}\n({(diverged or {}).get(label, 0)} diverged)' for label in labels]
    if any(values.size for values in data):
        axes.boxplot([values if values.size else [np.nan] for values in data], whis=(0, 100))
        axes.set_xticks(range(1, len(names) + 1), names)
        for index, values in enumerate(data, start=1):
            axes.plot(np.full(values.size, index), values, '.', alpha=0.4)
        axes.set_yscale('log')
    else:
        axes.text(0.5, 0.5, 'every episode diverged', ha='center', va='center',
                  transform=axes.transAxes)
    axes.set_ylabel(ylabel)
    return _save(figure, path)


def medians_never_drawn(curves: Mapping[str, tuple[Sequence[float], ...]],
                        cap: float | None = None) -> list[str]:
    """Return the labels of ``quantile_band_figure`` curves whose median is never drawn."""
    hidden = []
    for label, (_, median, *_) in curves.items():
        median = np.asarray(median, dtype=float)
        keep = np.isfinite(median) & (median > 0)
        if cap is not None:
            keep &= median < cap
        if not keep.any():
            hidden.append(label)
    return hidden


def quantile_band_figure(path: str | os.PathLike,
                         curves: Mapping[str, tuple[Sequence[float], Sequence[float],
                                                    Sequence[float], Sequence[float]]],
                         xlabel: str = 'episodes evaluated',
                         ylabel: str = 'best cost so far (MSE, eq 12)',
                         title: str = 'Convergence', cap: float | None = None) -> Path:
    """
    Draw, per label, a median line and its quartile band: ``label -> (x, median, q1, q3)``.

    Log scale; the line and the band share a colour; points at or above ``cap`` (the diverged
    ranking costs) or not finite are left out, and a label whose median is left out everywhere
    (``medians_never_drawn``) is named in the figure, with its band where that is finite.
    """
    figure, axes = _figure(title)
    drawn = False
    hidden = medians_never_drawn(curves, cap)
    for index, (label, (x, median, low, high)) in enumerate(curves.items()):
        colour = f'C{index % 10}'
        x = np.asarray(x, dtype=float)
        median, low, high = (np.asarray(v, dtype=float) for v in (median, low, high))
        keep = np.isfinite(median) & (median > 0)
        band = np.isfinite(low) & np.isfinite(high) & (low > 0)
        if cap is not None:
            keep &= median < cap
            band &= high < cap
        if keep.any():
            axes.plot(x[keep], median[keep], drawstyle='steps-post', linewidth=1.4,
                      color=colour, label=f'{label} median')
            drawn = True
        if band.any():
            axes.fill_between(x, np.where(band, low, np.nan), np.where(band, high, np.nan),
                              step='post', alpha=0.2, color=colour, linewidth=0,
                              label=f'{label} quartiles' if label in hidden else None)
            drawn = True
    if hidden:
        axes.text(0.02, 0.02, 'median diverged at every budget, not drawn: ' + ', '.join(hidden),
                  transform=axes.transAxes, fontsize='small', va='bottom')
    if drawn:
        axes.set_yscale('log')
        axes.legend(loc='best', fontsize='small')
    else:
        axes.text(0.5, 0.5, 'no finite cost (every candidate diverged)', ha='center',
                  va='center', transform=axes.transAxes)
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    return _save(figure, path)
