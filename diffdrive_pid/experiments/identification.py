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
``identify``'s work: fit on the first part of a recording, check on the rest, write it down.

The fit is ``core.identify.fit`` on the first ``1 - holdout`` of the samples; the held-out
rest is simulated with the fitted and with the base parameters, restarted from the record
every second (the wheel speeds, and the poses where ``/odom`` was recorded), so the report
says how much the fit explains that it has not seen. The outputs: ``identified.yaml`` (the
base scenario with the fitted ``robot.*``, ``robot.I`` given directly), ``identified_set.yaml``
(a scenario set whose ranges are the confidence intervals), ``identification.json``,
``report.md``, its page ``report.html`` (``experiments.html_page``) and ``fit.png``.
"""

from __future__ import annotations

from dataclasses import dataclass
import io
import json
import os
from pathlib import Path
from typing import Any, Sequence

from diffdrive_pid.core.files import write_files_atomic
from diffdrive_pid.core.identify import (Fit, fit, IdentificationError, parameter_values,
                                         PARAMETERS, simulate_windows, WheelRecording,
                                         with_parameters)
from diffdrive_pid.core.parameters import RobotParams
from diffdrive_pid.core.scenario_set import flatten
from diffdrive_pid.experiments.html_page import markdown_page
import numpy as np
import yaml

HORIZON_S = 1.0        # the held-out simulation restarts from the record this often
SET_SAMPLE_SIZE = 8
SET_HOLDOUT_SIZE = 16


@dataclass(frozen=True)
class Identification:
    """A fit and its check on the held-out part."""

    fit: Fit
    base: RobotParams
    robot: RobotParams
    split: int                       # the first held-out sample
    recording: WheelRecording
    speed_rms: dict[str, float]      # 'fitted', 'base': wheel-speed RMS on the held-out part
    pose_rms: dict[str, float]       # the same for the position (m), when poses were recorded
    simulated: np.ndarray            # the fitted model's wheel speeds on the held-out part
    warnings: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        """Return the numbers as JSON-ready data."""
        f = self.fit
        base = dict(zip(PARAMETERS, parameter_values(self.base)))
        return {
            'parameters': {name: {'estimate': float(f.estimate[i]), 'base': float(base[name]),
                                  'standard_error': float(f.standard_error[i]),
                                  'low': float(f.low[i]), 'high': float(f.high[i])}
                           for i, name in enumerate(f.names)},
            'confidence': f.confidence, 'condition_number': f.condition,
            'correlation': f.correlation.round(6).tolist(), 'windows': f.windows,
            'samples': {'fit': self.split, 'held_out': len(self.recording.t) - self.split},
            'held_out_wheel_speed_rms': self.speed_rms, 'held_out_position_rms': self.pose_rms,
            'warnings': list(self.warnings)}


def identify(recording: WheelRecording, base: RobotParams, names: Sequence[str],
             holdout: float = 0.3, width: int = 5, confidence: float = 0.95, seed: int = 0,
             warnings: Sequence[str] = ()) -> Identification:
    """Fit ``names`` on the first part, simulate the held-out rest; raise if not determined."""
    if not 0.0 < holdout < 1.0:
        raise IdentificationError(f'holdout must be in (0, 1), got {holdout!r}')
    split = int(round(len(recording.t) * (1.0 - holdout)))
    result = fit(recording.part(0, split), base, names, width, confidence, seed=seed)
    robot = with_parameters(base, result.values())
    held = recording.part(split, len(recording.t))
    dt = float(np.median(np.diff(recording.t)))
    horizon = max(1, int(round(HORIZON_S / dt)))
    speed_rms, pose_rms, simulated = {}, {}, None
    for label, params in (('fitted', robot), ('base', base)):
        omega, pose = simulate_windows(held, params, horizon)
        speed_rms[label] = float(np.sqrt(np.mean((omega - held.omega) ** 2)))
        if pose is not None:
            pose_rms[label] = float(np.sqrt(np.mean(np.sum(
                (pose[:, :2] - held.pose[:, :2]) ** 2, axis=1))))
        if label == 'fitted':
            simulated = omega
    return Identification(result, base, robot, split, recording, speed_rms, pose_rms,
                          simulated, tuple(warnings))


def identified_config(scenario_data: dict, identification: Identification) -> dict:
    """Return the scenario data with the fitted ``robot.*`` (``robot.I`` given directly)."""
    data = json.loads(json.dumps(scenario_data))
    data.setdefault('robot', {})
    for name in identification.fit.names + ('I',):
        data['robot'][name] = float(getattr(identification.robot, name))
    return data


def identified_set(preset: str, user_config: dict | None, identification: Identification,
                   name: str = 'identified') -> dict:
    """Return a scenario set over the confidence intervals of the fitted parameters."""
    f = identification.fit
    overrides = flatten(user_config or {})
    overrides.update({f'robot.{key}': float(getattr(identification.robot, key))
                      for key in f.names + ('I',)})
    ranges = {}
    for i, key in enumerate(f.names):
        low, high = float(f.low[i]), float(f.high[i])
        if key != 'd':
            low = max(low, 1e-3 * abs(float(f.estimate[i])) if key != 'c' else 0.0)
        ranges[f'robot.{key}'] = {'range': [low, max(high, low)]}
    return {'name': name, 'base': {'preset': preset, 'overrides': overrides},
            'sample': {'size': SET_SAMPLE_SIZE, 'seed': 0, 'ranges': ranges},
            'holdout': {'size': SET_HOLDOUT_SIZE, 'seed': 1}}


def report_markdown(identification: Identification, source: str) -> str:
    """Return ``report.md``: the table of estimates, correlations and the held-out check."""
    f = identification.fit
    data = identification.to_json()
    lines = [f'# Identification of {source}', '',
             f'{data["samples"]["fit"]} samples fitted ({f.windows} windows), '
             f'{data["samples"]["held_out"]} held out; {100 * f.confidence:g} % intervals '
             f'from a block bootstrap; condition number {f.condition:.3g}.', '',
             '| parameter | base | estimate | std error | interval | change |',
             '|---|---:|---:|---:|---|---:|']
    for name, entry in data['parameters'].items():
        change = (f'{100 * (entry["estimate"] / entry["base"] - 1.0):+.1f} %'
                  if entry['base'] else 'from 0')
        lines.append(f'| robot.{name} | {entry["base"]:.5g} | {entry["estimate"]:.5g} | '
                     f'{entry["standard_error"]:.2g} | [{entry["low"]:.5g}, '
                     f'{entry["high"]:.5g}] | {change} |')
    lines += ['', 'Correlations of the estimates:', '',
              '| | ' + ' | '.join(f.names) + ' |', '|---' * (len(f.names) + 1) + '|']
    for i, name in enumerate(f.names):
        lines.append(f'| {name} | ' + ' | '.join(f'{c:+.2f}' for c in f.correlation[i]) + ' |')
    lines += ['', f'Held out, simulated from the record every {HORIZON_S:g} s:', '',
              '| parameters | wheel-speed RMS [rad/s] | position RMS [m] |', '|---|---:|---:|']
    for label in ('fitted', 'base'):
        position = identification.pose_rms.get(label)
        lines.append(f'| {label} | {identification.speed_rms[label]:.4g} | '
                     f'{"-" if position is None else f"{position:.4g}"} |')
    for warning in identification.warnings:
        lines += ['', f'Warning: {warning}']
    lines += ['', '![fit](fit.png)', '']
    return '\n'.join(lines)


def fit_figure(identification: Identification) -> bytes:
    """Return ``fit.png``: recorded and simulated wheel speeds on the held-out part, residuals."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    held = identification.recording.part(identification.split, len(identification.recording.t))
    figure = Figure(figsize=(8.0, 6.0), dpi=110, layout='constrained')
    FigureCanvasAgg(figure)
    speeds, residuals = figure.subplots(2, 1, sharex=True)
    for wheel, label in ((0, 'right'), (1, 'left')):
        speeds.plot(held.t, held.omega[:, wheel], label=f'{label} recorded')
        speeds.plot(held.t, identification.simulated[:, wheel], '--', label=f'{label} fitted')
        residuals.plot(held.t, identification.simulated[:, wheel] - held.omega[:, wheel],
                       label=label)
    speeds.set_ylabel('wheel speed [rad/s]')
    speeds.set_title('held-out part: recorded and fitted model (restarted every '
                     f'{HORIZON_S:g} s)')
    residuals.set_ylabel('fitted - recorded [rad/s]')
    residuals.set_xlabel('t [s]')
    for axes in (speeds, residuals):
        axes.grid(True, alpha=0.3)
        axes.legend(fontsize='small')
    buffer = io.BytesIO()
    figure.savefig(buffer, format='png')
    return buffer.getvalue()


def write_identification(identification: Identification, output: str | os.PathLike,
                         scenario_data: dict, preset: str, user_config: dict | None,
                         source: str) -> dict[str, Path]:
    """Write every output into ``output`` at once (all or none); return name -> path."""
    output = Path(output)
    files = {
        'identified.yaml': yaml.safe_dump(identified_config(scenario_data, identification),
                                          sort_keys=False),
        'identified_set.yaml': yaml.safe_dump(identified_set(preset, user_config,
                                                             identification), sort_keys=False),
        'identification.json': json.dumps(identification.to_json(), indent=2) + '\n',
        'report.md': report_markdown(identification, source),
        'fit.png': fit_figure(identification),
    }
    files['report.html'] = markdown_page(files['report.md'], output, 'report',
                                         {'fit.png': files['fit.png']})
    paths = {name: output / name for name in files}
    write_files_atomic({paths[name]: content for name, content in files.items()})
    return paths
