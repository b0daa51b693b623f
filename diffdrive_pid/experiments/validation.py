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
Sim-to-sim validation: the core's model against MuJoCo on the same work (``validate``).

Open loop: the torque sequence that gains produce on the model is replayed on MuJoCo, and the
two poses are compared sample by sample. Closed loop: the same gains run on both plants
(published, nominal-tuned and robust-tuned gains; the default preset and the scenario set's
nominal scenarios; both paths): MSE, the MuJoCo/model MSE ratio, peak torque, divergence.
``write_validation`` writes ``report.md``, ``validation.json`` and the figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from pathlib import Path
import time
from typing import Callable

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.gains import paper_gains
from diffdrive_pid.core.scenario import load_scenario, Scenario
from diffdrive_pid.core.scenario_set import load_scenario_set
from diffdrive_pid.experiments.runner import run_optimizer, SHAPES
from diffdrive_pid.physics import episode_runner
from diffdrive_pid.physics.mujoco_plant import MujocoModel, MujocoPlant
from diffdrive_pid.tuning.margins import loop_margins, min_margins
from diffdrive_pid.tuning.problem import TrackingProblem
from diffdrive_pid.tuning.robust import RobustProblem
from diffdrive_pid.tuning.runs import algorithm_settings
import numpy as np


@dataclass
class OpenLoop:
    """Model and MuJoCo poses under one torque sequence (arrays over the ``N + 1`` samples)."""

    t: np.ndarray
    model: np.ndarray  # (N + 1, 3): x, y, theta
    mujoco: np.ndarray

    @property
    def position_difference(self) -> np.ndarray:
        """Return the distance between the two positions at each sample [m]."""
        return np.hypot(*(self.mujoco[:, :2] - self.model[:, :2]).T)

    @property
    def heading_difference(self) -> np.ndarray:
        """Return the absolute heading difference at each sample [rad]."""
        return np.abs(self.mujoco[:, 2] - self.model[:, 2])

    def summary(self) -> dict:
        """Return the maximum and final position and heading differences."""
        position, heading = self.position_difference, self.heading_difference
        return {'max_position_difference_m': float(np.max(position)),
                'final_position_difference_m': float(position[-1]),
                'max_heading_difference_rad': float(np.max(heading)),
                'final_heading_difference_rad': float(heading[-1])}


def open_loop(scenario: Scenario, gains) -> OpenLoop:
    """Replay the model's torques of ``gains`` on MuJoCo from the same start state."""
    traces = EpisodeRunner(scenario).run([gains], traces=True).traces
    torques = np.column_stack([traces['tau_right'][0], traces['tau_left'][0]])
    model = np.column_stack([traces['x'][0], traces['y'][0], traces['theta'][0]])
    if not np.all(np.isfinite(model)):
        raise ValueError('open loop needs gains that do not diverge on the model')
    plant = MujocoPlant(MujocoModel(scenario))
    state = plant.reset(tuple(scenario.initial_state_vector()))
    substeps = scenario.sampling.substeps
    poses = [state[:3]]
    for k in range(scenario.n_steps):  # the torques of control step j = k substeps + s
        for _ in range(substeps):
            state = plant.step(*torques[k])  # the kernel records the sample's first torque
        poses.append(state[:3])
    return OpenLoop(scenario.sample_times(), model, np.array(poses))


@dataclass
class Validation:
    """Everything ``validate`` measured."""

    seed: int
    scenario_set: str
    gains: dict[str, dict[str, list[float]]] = field(default_factory=dict)  # label -> shape
    tuning_s: dict[str, float] = field(default_factory=dict)
    open_loop: dict[str, dict[str, OpenLoop]] = field(default_factory=dict)
    closed_loop: list[dict] = field(default_factory=list)
    traces: dict[tuple, dict] = field(default_factory=dict)  # (label, shape, plant) -> x, y
    wall_time_s: float = 0.0

    def to_json(self) -> dict:
        """Return the JSON of ``validation.json`` (no traces)."""
        return {'seed': self.seed, 'scenario_set': self.scenario_set, 'gains': self.gains,
                'tuning_s': self.tuning_s, 'wall_time_s': self.wall_time_s,
                'open_loop': {label: {shape: run.summary() for shape, run in runs.items()}
                              for label, runs in self.open_loop.items()},
                'closed_loop': self.closed_loop}


def tuned_gains(scenario_set_path: str, seed: int, log: Callable[[str], None]
                ) -> tuple[dict[str, dict[str, list[float]]], dict[str, float], object]:
    """
    Return ABC's gains (paper budget, ``seed``) as ``tuner`` finds them on the core model.

    ``nominal-tuned``: ``tuner --algo abc --trajectory SHAPE`` (default preset) per path;
    ``robust-tuned``: ``tuner --algo abc --scenarios SET`` (the set's bounds, constraints and
    mean aggregate), one gain vector for both paths.
    """
    settings = algorithm_settings('abc')
    gains: dict[str, dict[str, list[float]]] = {'nominal-tuned': {}}
    seconds: dict[str, float] = {}
    for shape in SHAPES:
        run = run_optimizer('abc', TrackingProblem(load_scenario(shape=shape)), seed, settings,
                            shape)
        gains['nominal-tuned'][shape] = run.best_gains
        seconds[f'nominal-tuned {shape}'] = run.wall_time_s
        log(f'nominal-tuned ({shape}): {run.wall_time_s:.1f} s')
    scenario_set = load_scenario_set(scenario_set_path)
    robust_settings = settings
    if scenario_set.bounds is not None:
        robust_settings = replace(settings, lower=scenario_set.bounds[0],
                                  upper=scenario_set.bounds[1])
    run = run_optimizer('abc', RobustProblem.for_set(scenario_set), seed, robust_settings,
                        scenario_set.name)
    gains['robust-tuned'] = {shape: run.best_gains for shape in SHAPES}
    seconds['robust-tuned'] = run.wall_time_s
    log(f'robust-tuned ({scenario_set.name}): {run.wall_time_s:.1f} s')
    return gains, seconds, scenario_set


def validate(scenario_set_path: str = 'robust_default', seed: int = 0,
             log: Callable[[str], None] = print) -> Validation:
    """Tune, then compare the two plants open and closed loop (``Validation``)."""
    start = time.perf_counter()
    tuned, seconds, scenario_set = tuned_gains(scenario_set_path, seed, log)
    out = Validation(seed, scenario_set.name, tuning_s=seconds)
    out.gains = {'published GA': {s: paper_gains('ga') for s in SHAPES},
                 'published ABC': {s: paper_gains('abc') for s in SHAPES}, **tuned}
    for label in ('nominal-tuned', 'robust-tuned'):
        out.open_loop[label] = {shape: open_loop(load_scenario(shape=shape),
                                                 out.gains[label][shape]) for shape in SHAPES}
    nominal = {s.trajectory.shape: s for s in scenario_set.nominal}
    scenarios = [('default', shape, load_scenario(shape=shape)) for shape in SHAPES]
    scenarios += [(f'{scenario_set.name} nominal', shape, nominal[shape])
                  for shape in SHAPES if shape in nominal]
    for label, per_shape in out.gains.items():
        for where, shape, scenario in scenarios:
            gains = per_shape[shape]
            row = {'gains_label': label, 'scenario': where, 'path': shape, 'gains': gains}
            for plant in ('model', 'mujoco'):
                batch = episode_runner(scenario, plant, threads=1).run([gains], traces=True)
                row[plant] = batch.record(0)
                if where == 'default':
                    out.traces[(label, shape, plant)] = {
                        'x': batch.traces['x'][0], 'y': batch.traces['y'][0],
                        'x_d': batch.traces['x_d'][0], 'y_d': batch.traces['y_d'][0]}
            model_mse, mujoco_mse = row['model']['mse'], row['mujoco']['mse']
            row['mse_ratio'] = (mujoco_mse / model_mse if model_mse and mujoco_mse is not None
                                else None)
            phase, delay = min_margins(loop_margins(scenario, gains))
            row['phase_margin_deg'] = phase if math.isfinite(phase) else None
            row['delay_margin_s'] = delay if math.isfinite(delay) else None
            out.closed_loop.append(row)
    out.wall_time_s = time.perf_counter() - start
    return out


def _mse(record: dict) -> str:
    if record['diverged']:
        return f'diverged at {record["t_diverged"]:.2f} s'
    return f'{record["mse"]:.3e}'


def _peak(record: dict) -> str:
    peak = record['peak_torque']
    return 'n/a' if peak is None else f'{peak:.3g}'


def write_validation(validation: Validation, output: Path) -> Path:
    """Write ``report.md``, ``validation.json`` and the figures into ``output``."""
    from diffdrive_pid.core.files import write_atomic, write_json_atomic
    from diffdrive_pid.experiments.plots import error_figure, path_figure
    output.mkdir(parents=True, exist_ok=True)
    lines = ['# The core model against MuJoCo', '',
             f'Computed in {validation.wall_time_s:.1f} s by `validate --seed '
             f'{validation.seed} --scenarios {validation.scenario_set}`; every number below is '
             'what that run printed. MuJoCo runs the MJCF generated from `robot.*` '
             '(`diffdrive_pid.physics.mjcf`, timestep `plant.timestep`); both plants get the '
             'same PID code, sensing rule and limits (`core.plant`).', '',
             "## Open loop: the model's torques replayed on MuJoCo", '',
             '| torques of | path | max position diff [mm] | at t_end [mm] | '
             'max heading diff [mrad] |', '|---|---|---|---|---|']
    for label, runs in validation.open_loop.items():
        for shape, run in runs.items():
            s = run.summary()
            lines.append(f'| {label} gains | {shape} | {s["max_position_difference_m"] * 1e3:.2f}'
                         f' | {s["final_position_difference_m"] * 1e3:.2f} | '
                         f'{s["max_heading_difference_rad"] * 1e3:.2f} |')
    figure = error_figure(output / 'open_loop_position_difference.png',
                          {f'{label}, {shape}': (run.t, run.position_difference)
                           for label, runs in validation.open_loop.items()
                           for shape, run in runs.items()},
                          'position difference [m]', 'Open loop: MuJoCo minus model')
    lines += ['', f'![open loop]({figure.name})', '',
              '## Closed loop: the same gains on both plants', '',
              '| gains | scenario | path | model MSE | MuJoCo MSE | ratio | peak torque model / '
              'MuJoCo [N m] | phase / delay margin |', '|---|---|---|---|---|---|---|---|']
    for row in validation.closed_loop:
        ratio = 'n/a' if row['mse_ratio'] is None else f'{row["mse_ratio"]:.2f}'
        margins = ('unstable' if row['phase_margin_deg'] is None else
                   f'{row["phase_margin_deg"]:.1f} deg / {row["delay_margin_s"] * 1e3:.1f} ms')
        lines.append(f'| {row["gains_label"]} | {row["scenario"]} | {row["path"]} | '
                     f'{_mse(row["model"])} | {_mse(row["mujoco"])} | {ratio} | '
                     f'{_peak(row["model"])} / {_peak(row["mujoco"])} | {margins} |')
    lines += ['', 'Gains:', '']
    for label, per_shape in validation.gains.items():
        for shape, gains in per_shape.items():
            lines.append(f'- {label}, {shape}: `{[round(g, 4) for g in gains]}`')
    lines.append('')
    for shape in SHAPES:
        runs = {}
        reference = None
        for label in ('nominal-tuned', 'robust-tuned'):
            for plant in ('model', 'mujoco'):
                trace = validation.traces.get((label, shape, plant))
                if trace is not None:
                    reference = (trace['x_d'], trace['y_d'])
                    runs[f'{label} on {plant}'] = (trace['x'], trace['y'])
        if reference is not None:
            figure = path_figure(output / f'paths_{shape}.png', reference, runs,
                                 f'{shape}: the model and MuJoCo (default preset)')
            lines += [f'![paths {shape}]({figure.name})', '']
    write_json_atomic(output / 'validation.json', validation.to_json())
    path = output / 'report.md'
    write_atomic(path, '\n'.join(lines) + '\n')
    return path
