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

MuJoCo runs in two variants (``plant.contact``, docs/mujoco.md): ``stiff``, the contact made
nearly rigid so MuJoCo's wheels roll as the model's do, and ``default``, MuJoCo's own soft
contact, in which the wheels creep. Open loop: the torque sequence that tuned gains produce on
the model, on the scenario they were tuned for (nominal-tuned: the default preset's path;
robust-tuned: the set's nominal scenario of that path), is replayed on MuJoCo (both variants),
and the poses are compared sample by sample; gains that diverge on the model there have no
torque sequence to replay, and their row says so ("not compared").
Closed loop: the same gains run on the model and both variants (published, nominal-tuned and
robust-tuned gains, the rule's with and without its ``k_lat``, and the robust-tuned gains with
the other ``k_lat``; the default preset and the scenario set's nominal scenarios; both
paths): MSE, the MuJoCo/model MSE ratio, cross-track RMS, outcome, peak torque, margins. So
the report shows what wheel creep does with and without lateral feedback.
``write_validation`` writes ``report.md``, its page ``report.html``, ``validation.json`` and the
figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from pathlib import Path
import time
from typing import Callable

from diffdrive_pid.core.control import cross_track_error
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
from diffdrive_pid.tuning.rule import rule_line, set_rule_gains
from diffdrive_pid.tuning.runs import algorithm_settings
import numpy as np

# (row key, report name, plant.contact): the model and the two MuJoCo variants
PLANT_VARIANTS = (('model', 'model', None), ('mujoco', 'MuJoCo stiff', 'stiff'),
                  ('mujoco_default_contact', 'MuJoCo default contact', 'default'))
MUJOCO_VARIANTS = PLANT_VARIANTS[1:]
RATIO_KEYS = {'mujoco': 'mse_ratio', 'mujoco_default_contact': 'mse_ratio_default_contact'}
# An open-loop row's differences (``OpenLoop.summary``), besides its scenario and why not
OPEN_LOOP_KEYS = ('max_position_difference_m', 'final_position_difference_m',
                  'max_heading_difference_rad', 'final_heading_difference_rad')


class DivergesOnModel(ValueError):
    """Gains whose episode diverges on the model: no torque sequence to replay open loop."""

    def __init__(self, t_diverged: float | None) -> None:
        self.t_diverged = t_diverged
        at = '' if t_diverged is None else f' (these diverge at t = {t_diverged:.2f} s)'
        super().__init__(f'open loop needs gains that do not diverge on the model{at}')


@dataclass
class OpenLoop:
    """Model and MuJoCo poses under one torque sequence (arrays over the ``N + 1`` samples)."""

    t: np.ndarray
    model: np.ndarray  # (N + 1, 3): x, y, theta
    mujoco: np.ndarray
    scenario: str = ''  # where the torques were made: 'default', '<set> nominal'

    @property
    def position_difference(self) -> np.ndarray:
        """Return the distance between the two positions at each sample [m]."""
        return np.hypot(*(self.mujoco[:, :2] - self.model[:, :2]).T)

    @property
    def heading_difference(self) -> np.ndarray:
        """Return the absolute heading difference at each sample [rad]."""
        return np.abs(self.mujoco[:, 2] - self.model[:, 2])

    def summary(self) -> dict:
        """Return the scenario, the maximum and final position and heading differences."""
        position, heading = self.position_difference, self.heading_difference
        return {'scenario': self.scenario, 'not_compared': None,
                'max_position_difference_m': float(np.max(position)),
                'final_position_difference_m': float(position[-1]),
                'max_heading_difference_rad': float(np.max(heading)),
                'final_heading_difference_rad': float(heading[-1])}


@dataclass
class NotCompared:
    """An open-loop row whose gains diverge on the model: ``reason`` says when."""

    scenario: str
    reason: str

    def summary(self) -> dict:
        """Return the row as ``OpenLoop.summary`` does, its differences ``None``."""
        return {'scenario': self.scenario, 'not_compared': self.reason,
                **dict.fromkeys(OPEN_LOOP_KEYS)}


def with_contact(scenario: Scenario, contact: str) -> Scenario:
    """Return ``scenario`` with ``plant.contact`` set to ``contact`` (stiff or default)."""
    return replace(scenario, plant=replace(scenario.plant, contact=contact))


def open_loop(scenario: Scenario, gains) -> OpenLoop:
    """
    Replay the model's torques of ``gains`` on MuJoCo (``plant.contact``), same start.

    Gains that diverge on the model raise ``DivergesOnModel`` (a ``ValueError``).
    """
    batch = EpisodeRunner(scenario).run([gains], traces=True)
    traces = batch.traces
    torques = np.column_stack([traces['tau_right'][0], traces['tau_left'][0]])
    model = np.column_stack([traces['x'][0], traces['y'][0], traces['theta'][0]])
    if not np.all(np.isfinite(model)):
        raise DivergesOnModel(batch.record(0)['t_diverged'])
    plant = MujocoPlant(MujocoModel(scenario))
    state = plant.reset(tuple(scenario.initial_state_vector()))
    substeps = scenario.sampling.substeps
    poses = [state[:3]]
    for k in range(scenario.n_steps):  # the torques of control step j = k substeps + s
        for _ in range(substeps):
            state = plant.step(*torques[k])  # the kernel records the sample's first torque
        poses.append(state[:3])
    return OpenLoop(scenario.sample_times(), model, np.array(poses))


def compare_open_loop(where: str, scenario: Scenario, gains) -> OpenLoop | NotCompared:
    """Return ``open_loop`` of ``gains`` on ``scenario`` (named ``where``), or why not."""
    try:
        run = open_loop(scenario, gains)
    except DivergesOnModel as error:
        at = '' if error.t_diverged is None else f' at t = {error.t_diverged:.2f} s'
        return NotCompared(where, f'these gains diverge on the model{at}')
    run.scenario = where
    return run


def tuned_scenarios(scenario_set) -> dict[str, dict[str, tuple[str, Scenario]]]:
    """
    Return, per tuned gain set and path, the scenario its gains were tuned for, and its name.

    ``nominal-tuned``: the default preset's path (``default``); ``robust-tuned``: the set's
    nominal scenario of the path (``<set> nominal``), the default preset's where it has none.
    """
    nominal = {s.trajectory.shape: s for s in scenario_set.nominal}
    default = {shape: ('default', load_scenario(shape=shape)) for shape in SHAPES}
    return {'nominal-tuned': default,
            'robust-tuned': {shape: (f'{scenario_set.name} nominal', nominal[shape])
                             if shape in nominal else default[shape] for shape in SHAPES}}


OpenLoopRow = OpenLoop | NotCompared


@dataclass
class Validation:
    """Everything ``validate`` measured."""

    seed: int
    scenario_set: str
    gains: dict[str, dict[str, list[float]]] = field(default_factory=dict)  # label -> shape
    tuning_s: dict[str, float] = field(default_factory=dict)
    open_loop: dict[str, dict[str, OpenLoopRow]] = field(default_factory=dict)  # stiff contact
    open_loop_default_contact: dict[str, dict[str, OpenLoopRow]] = field(default_factory=dict)
    closed_loop: list[dict] = field(default_factory=list)
    traces: dict[tuple, dict] = field(default_factory=dict)  # (label, shape, variant) -> x, y
    wall_time_s: float = 0.0

    def to_json(self) -> dict:
        """Return the JSON of ``validation.json`` (no traces)."""
        def summaries(open_loops: dict[str, dict[str, OpenLoopRow]]) -> dict:
            return {label: {shape: run.summary() for shape, run in runs.items()}
                    for label, runs in open_loops.items()}
        return {'seed': self.seed, 'scenario_set': self.scenario_set, 'gains': self.gains,
                'tuning_s': self.tuning_s, 'wall_time_s': self.wall_time_s,
                'open_loop': summaries(self.open_loop),
                'open_loop_default_contact': summaries(self.open_loop_default_contact),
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


def lateral_gain_sets(gains: dict[str, dict[str, list[float]]], scenario_set,
                      log: Callable[[str], None] = print) -> dict[str, dict[str, list[float]]]:
    """
    Return the gain sets with and without lateral feedback that ``validate`` adds.

    ``rule`` (the set's rule, ``set_rule_gains``: seven gains, its ``k_lat``) and ``rule, k_lat
    0`` (its six with ``k_lat = 0``); the robust-tuned gains with the other ``k_lat``: with the
    rule's ``k_lat`` if they have six (``k_lat`` the scenario's), with 0 if they have seven.
    """
    rule = set_rule_gains(scenario_set)
    log(f'rule ({scenario_set.name} nominal): {rule_line(rule)}')
    shapes = list(gains['robust-tuned'])
    out = {'rule': {s: list(rule.gains) for s in shapes},
           'rule, k_lat 0': {s: [*rule.pid_gains, 0.0] for s in shapes}}
    robust = gains['robust-tuned']
    if all(len(g) == 6 for g in robust.values()):
        out[f'robust-tuned, k_lat {rule.lateral_gain:.3g} (rule)'] = {
            s: [*g, rule.lateral_gain] for s, g in robust.items()}
    else:
        out['robust-tuned, k_lat 0'] = {s: [*g[:6], 0.0] for s, g in robust.items()}
    return out


def cross_track_trace(traces: dict) -> np.ndarray:
    """Return the cross-track error ``n`` of an episode's traces (true pose, now's reference)."""
    return np.array([cross_track_error(ex, ey, theta_d) for ex, ey, theta_d in zip(
        traces['e_x'][0], traces['e_y'][0], traces['theta_d'][0])])


def closed_loop_row(label: str, where: str, shape: str, scenario: Scenario, gains: list[float],
                    traces: dict | None = None) -> dict:
    """
    Run ``gains`` on the model and both MuJoCo variants; return the report's row.

    ``{plant key: record}`` for each of ``PLANT_VARIANTS``, the MuJoCo/model MSE ratios, ``k_lat``
    and the margins of the linearised loops (with ``k_lat``). ``traces``, if given, gets
    ``(label, shape, plant key) -> x, y, x_d, y_d, t, n``.
    """
    row = {'gains_label': label, 'scenario': where, 'path': shape, 'gains': gains,
           'k_lat': gains[6] if len(gains) > 6 else scenario.controller.lateral_gain}
    for key, _, contact in PLANT_VARIANTS:
        plant = 'model' if contact is None else 'mujoco'
        variant = scenario if contact is None else with_contact(scenario, contact)
        batch = episode_runner(variant, plant, threads=1).run([gains], traces=True)
        row[key] = batch.record(0)
        if traces is not None:
            trace = batch.traces
            traces[(label, shape, key)] = {
                'x': trace['x'][0], 'y': trace['y'][0], 'x_d': trace['x_d'][0],
                'y_d': trace['y_d'][0], 't': trace['t'][0], 'n': cross_track_trace(trace)}
    model_mse = row['model']['mse']
    for key, ratio in RATIO_KEYS.items():
        mujoco_mse = row[key]['mse']
        row[ratio] = (mujoco_mse / model_mse if model_mse and mujoco_mse is not None
                      else None)
    phase, delay = min_margins(loop_margins(scenario, gains))
    row['phase_margin_deg'] = phase if math.isfinite(phase) else None
    row['delay_margin_s'] = delay if math.isfinite(delay) else None
    return row


def validate(scenario_set_path: str = 'robust_default', seed: int = 0,
             log: Callable[[str], None] = print) -> Validation:
    """Tune, then compare the model and both MuJoCo variants open and closed loop."""
    start = time.perf_counter()
    tuned, seconds, scenario_set = tuned_gains(scenario_set_path, seed, log)
    out = Validation(seed, scenario_set.name, tuning_s=seconds)
    out.gains = {'published GA': {s: paper_gains('ga') for s in SHAPES},
                 'published ABC': {s: paper_gains('abc') for s in SHAPES}, **tuned}
    out.gains.update(lateral_gain_sets(tuned, scenario_set, log))
    for label, per_shape in tuned_scenarios(scenario_set).items():
        for variant, runs in (('stiff', out.open_loop),
                              ('default', out.open_loop_default_contact)):
            runs[label] = {shape: compare_open_loop(where, with_contact(scenario, variant),
                                                    out.gains[label][shape])
                           for shape, (where, scenario) in per_shape.items()}
    nominal = {s.trajectory.shape: s for s in scenario_set.nominal}
    scenarios = [('default', shape, load_scenario(shape=shape)) for shape in SHAPES]
    scenarios += [(f'{scenario_set.name} nominal', shape, nominal[shape])
                  for shape in SHAPES if shape in nominal]
    for label, per_shape in out.gains.items():
        for where, shape, scenario in scenarios:
            out.closed_loop.append(closed_loop_row(
                label, where, shape, scenario, per_shape[shape],
                out.traces if where == 'default' else None))
    out.wall_time_s = time.perf_counter() - start
    return out


def _mse(record: dict) -> str:
    if record['diverged']:
        return f'diverged at {record["t_diverged"]:.2f} s'
    return f'{record["mse"]:.3e}'


def _peak(record: dict) -> str:
    peak = record['peak_torque']
    return 'n/a' if peak is None else f'{peak:.3g}'


def _ratio(value: float | None) -> str:
    return 'n/a' if value is None else f'{value:.2f}'


def _cross_track(record: dict) -> str:
    value = record.get('cross_track_rms')
    return 'n/a' if value is None else f'{value * 1e3:.2f}'


def _open_loop_lines(validation: Validation) -> list[str]:
    """Return the open-loop table's lines: both MuJoCo variants ("not compared" rows too)."""
    lines = ['| torques of | MuJoCo contact | scenario | path | max position diff [mm] | '
             'at t_end [mm] | max heading diff [mrad] |', '|---|---|---|---|---|---|---|']
    for contact, open_loops in (('stiff', validation.open_loop),
                                ('default', validation.open_loop_default_contact)):
        for label, runs in open_loops.items():
            for shape, run in runs.items():
                s = run.summary()
                start = f'| {label} gains | {contact} | {s["scenario"]} | {shape} | '
                if s['not_compared']:
                    lines.append(f'{start}not compared: {s["not_compared"]} | n/a | n/a |')
                    continue
                lines.append(f'{start}{s["max_position_difference_m"] * 1e3:.2f} | '
                             f'{s["final_position_difference_m"] * 1e3:.2f} | '
                             f'{s["max_heading_difference_rad"] * 1e3:.2f} |')
    return lines


def _closed_loop_lines(validation: Validation) -> list[str]:
    """Return the closed-loop table's lines: each row on the model and both variants."""
    lines = ['| gains | k_lat [1/m] | scenario | path | model MSE | MuJoCo stiff MSE (ratio) | '
             'MuJoCo default contact MSE (ratio) | cross-track RMS model / stiff / default '
             '[mm] | outcome model / stiff / default | peak torque model / stiff / default '
             '[N m] | phase / delay margin |', '|---|---|---|---|---|---|---|---|---|---|---|']
    for row in validation.closed_loop:
        margins = ('unstable' if row['phase_margin_deg'] is None else
                   f'{row["phase_margin_deg"]:.1f} deg / {row["delay_margin_s"] * 1e3:.1f} ms')
        records = [row[key] for key, _, _ in PLANT_VARIANTS]
        lines.append(
            f'| {row["gains_label"]} | {row["k_lat"]:.3g} | {row["scenario"]} | {row["path"]} | '
            f'{_mse(row["model"])} | {_mse(row["mujoco"])} ({_ratio(row["mse_ratio"])}) | '
            f'{_mse(row["mujoco_default_contact"])} '
            f'({_ratio(row["mse_ratio_default_contact"])}) | '
            f'{" / ".join(_cross_track(r) for r in records)} | '
            f'{" / ".join(r["outcome"] for r in records)} | '
            f'{" / ".join(_peak(r) for r in records)} | {margins} |')
    return lines


def _figures(validation: Validation, output: Path) -> list[str]:
    """Draw the paths and the cross-track errors on the default preset; their report lines."""
    from diffdrive_pid.experiments.plots import error_figure, path_figure
    lines = []
    labels = [label for label in validation.gains
              if label.startswith(('nominal-tuned', 'robust-tuned', 'rule'))]
    for shape in SHAPES:
        runs, errors = {}, {}
        reference = None
        for label in labels:
            for key, name, _ in PLANT_VARIANTS:
                trace = validation.traces.get((label, shape, key))
                if trace is None:
                    continue
                reference = (trace['x_d'], trace['y_d'])
                if label in ('nominal-tuned', 'robust-tuned'):
                    runs[f'{label} on {name}'] = (trace['x'], trace['y'])
                if key != 'model' and not label.startswith('nominal'):
                    errors[f'{label} on {name}'] = (trace['t'], np.abs(trace['n']))
        if reference is not None:
            figure = path_figure(output / f'paths_{shape}.png', reference, runs,
                                 f'{shape}: the model and MuJoCo (default preset)')
            lines += [f'![paths {shape}]({figure.name})', '']
            figure = error_figure(output / f'cross_track_{shape}.png', errors,
                                  '|cross-track error| [m]',
                                  f'{shape}: MuJoCo, stiff and default contact, with and '
                                  'without k_lat (default preset)')
            lines += [f'![cross-track {shape}]({figure.name})', '']
    return lines


def write_validation(validation: Validation, output: Path) -> Path:
    """Write ``report.md`` and ``.html``, ``validation.json`` and the figures into ``output``."""
    from diffdrive_pid.core.files import write_files_atomic, write_json_atomic
    from diffdrive_pid.experiments.html_page import report_files
    from diffdrive_pid.experiments.plots import error_figure
    output.mkdir(parents=True, exist_ok=True)
    lines = ['# The core model against MuJoCo', '',
             f'Computed in {validation.wall_time_s:.1f} s by `validate --seed '
             f'{validation.seed} --scenarios {validation.scenario_set}`; every number below is '
             'what that run printed. MuJoCo runs the MJCF generated from `robot.*` '
             '(`diffdrive_pid.physics.mjcf`, timestep `plant.timestep`) in two variants '
             '(`plant.contact`): `stiff`, the contact made nearly rigid so the wheels roll as '
             "the model's do, and `default`, MuJoCo's own soft contact, in which the wheels "
             'creep. All plants get the same PID code, sensing rule and limits (`core.plant`). '
             '`k_lat` is the line-of-sight lateral gain (0: no lateral feedback).', '',
             "## Open loop: the model's torques replayed on MuJoCo", '',
             'The torques the tuned gains make on the model, on the scenario they were tuned '
             "for (nominal-tuned: the default preset; robust-tuned: the set's nominal "
             'scenario), applied to MuJoCo from the same start. Gains that diverge on the model '
             'there make no torque sequence to replay: "not compared".', '',
             *_open_loop_lines(validation)]
    figure = error_figure(output / 'open_loop_position_difference.png',
                          {f'{label}, {shape}, {contact}': (run.t, run.position_difference)
                           for contact, open_loops in (
                               ('stiff', validation.open_loop),
                               ('default contact', validation.open_loop_default_contact))
                           for label, runs in open_loops.items()
                           for shape, run in runs.items() if isinstance(run, OpenLoop)},
                          'position difference [m]', 'Open loop: MuJoCo minus model')
    lines += ['', f'![open loop]({figure.name})', '',
              '## Closed loop: the same gains on the model and both MuJoCo variants', '',
              *_closed_loop_lines(validation), '', 'Gains:', '']
    for label, per_shape in validation.gains.items():
        for shape, gains in per_shape.items():
            lines.append(f'- {label}, {shape}: `{[round(g, 4) for g in gains]}`')
    lines.append('')
    lines += _figures(validation, output)
    write_json_atomic(output / 'validation.json', validation.to_json())
    path = output / 'report.md'
    write_files_atomic(report_files(path, '\n'.join(lines) + '\n'))
    return path
