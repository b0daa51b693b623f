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
Scenarios: one YAML file describes everything an episode depends on.

A scenario is the preset ``config/presets/<name>.yaml`` merged over ``default``, then an
optional user file merged over that. Keys::

    robot:         {R, L, d, mc, mw, m, Im, Iw, Ic, k, c, centripetal, I}
    trajectory:    {shape, t_end, v, scale}
    sampling:      {dt, substeps}
    controller:    {distance_error}          # signed | unsigned | along
    initial_state: matched                   # matched | v1 | rest
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field, fields, replace
import math
import os
from pathlib import Path
from typing import Any

from diffdrive_pid.core.control import DISTANCE_ERROR_MODES
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.model import RobotParams
from diffdrive_pid.core.references import reference, REFERENCES, TrajectoryParams
import numpy as np
import yaml

INITIAL_STATES = ('matched', 'v1', 'rest')
PACKAGE = 'diffdrive_pid'


def config_dir() -> Path:
    """Return the package's ``config/`` folder: installed share dir, or the source checkout."""
    here = Path(__file__).resolve()
    candidates = [here.parents[2] / 'config']  # source checkout or editable install
    for parent in here.parents:  # <prefix>/lib/pythonX.Y/site-packages/diffdrive_pid/core
        candidates.append(parent / 'share' / PACKAGE / 'config')
    env = os.environ.get('AMENT_PREFIX_PATH', '')
    candidates += [Path(p) / 'share' / PACKAGE / 'config' for p in env.split(os.pathsep) if p]
    for candidate in candidates:
        if (candidate / 'presets' / 'default.yaml').is_file():
            return candidate
    raise UsageError('cannot find the diffdrive_pid config/ folder (is the package installed?)')


def presets() -> list[str]:
    """Names of the scenario presets shipped in ``config/presets``."""
    return sorted(p.stem for p in (config_dir() / 'presets').glob('*.yaml'))


def read_yaml(path: str | os.PathLike) -> Any:
    """Parse a YAML file; a missing or malformed file is a ``UsageError``."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise UsageError(f'{path}: no such file') from None
    except OSError as error:
        raise UsageError(f'{path}: cannot read: {error.strerror}') from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        problem = getattr(error, 'problem', None) or 'invalid YAML'
        raise UsageError(f'{path}: malformed YAML{where}: {problem}') from None


def merge(base: dict, update: dict) -> dict:
    """Recursive dict merge: values of ``update`` win, nested dicts are merged."""
    out = copy.deepcopy(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


@dataclass(frozen=True)
class SamplingParams:
    """Sample period ``dt`` and the number of control/RK4 substeps per sample."""

    dt: float = 0.01
    substeps: int = 1


@dataclass(frozen=True)
class Scenario:
    """Everything an episode depends on."""

    robot: RobotParams = field(default_factory=RobotParams)
    trajectory: TrajectoryParams = field(default_factory=TrajectoryParams)
    sampling: SamplingParams = field(default_factory=SamplingParams)
    distance_error: str = 'signed'
    initial_state: str = 'matched'

    @property
    def n_steps(self) -> int:
        """Count the sample periods ``N = t_end / dt`` (there are ``N + 1`` samples)."""
        return int(round(self.trajectory.t_end / self.sampling.dt))

    @property
    def control_dt(self) -> float:
        """Period of the controller and of one RK4 step: ``dt / substeps``."""
        return self.sampling.dt / self.sampling.substeps

    def sample_times(self) -> np.ndarray:
        """Return the ``N + 1`` sample times ``k dt``."""
        return np.arange(self.n_steps + 1) * self.sampling.dt

    def control_times(self) -> np.ndarray:
        """Return the ``N substeps + 1`` controller times ``j dt / substeps``."""
        return np.arange(self.n_steps * self.sampling.substeps + 1) * self.control_dt

    def initial_state_vector(self) -> np.ndarray:
        """``[x, y, theta, omega_R, omega_L]`` on the reference's start pose."""
        start = reference(self.trajectory, 0.0)
        if self.initial_state == 'matched':
            v, theta_dot = float(start.v[0]), float(start.omega[0])
        elif self.initial_state == 'v1':
            v, theta_dot = 1.0, 0.0
        else:
            v, theta_dot = 0.0, 0.0
        omega_right, omega_left = self.robot.wheel_speeds(v, theta_dot)
        return np.array([start.x[0], start.y[0], start.theta[0], omega_right, omega_left])

    def with_shape(self, shape: str | None) -> 'Scenario':
        """Return this scenario with another trajectory shape (``None`` keeps it)."""
        if shape is None:
            return self
        return validated(replace(self, trajectory=replace(self.trajectory, shape=shape)))

    def to_dict(self) -> dict:
        """Return the scenario as the YAML structure it was read from."""
        robot = asdict(self.robot)
        if robot['I'] is None:
            del robot['I']
        return {'robot': robot, 'trajectory': asdict(self.trajectory),
                'sampling': asdict(self.sampling),
                'controller': {'distance_error': self.distance_error},
                'initial_state': self.initial_state}


def numeric(value: Any) -> Any:
    """Return ``value`` as a float if it is a string YAML 1.1 left unparsed, like ``1e-3``."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def _number(path: str, value: Any, *, integer: bool = False) -> float | int:
    value = numeric(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UsageError(f'{path} must be a number, got {value!r}')
    if not math.isfinite(value):
        raise UsageError(f'{path} must be finite, got {value!r}')
    if integer:
        if float(value) != int(value):
            raise UsageError(f'{path} must be a whole number, got {value!r}')
        return int(value)
    return float(value)


def _section(path: str, data: Any, cls: type, special: dict | None = None) -> Any:
    if not isinstance(data, dict):
        raise UsageError(f'{path} must be a mapping, got {data!r}')
    names = {f.name: f for f in fields(cls)}
    special = special or {}
    values = {}
    for key, value in data.items():
        if key not in names:
            raise UsageError(f'unknown config key {path}.{key} (known: {", ".join(names)})')
        if key in special:
            values[key] = special[key](f'{path}.{key}', value)
        else:
            values[key] = _number(f'{path}.{key}', value, integer=names[key].type == 'int')
    return cls(**values)


def _choice(options: tuple | list):
    def check(path: str, value: Any) -> str:
        if value not in options:
            raise UsageError(f'{path} must be one of {", ".join(options)}, got {value!r}')
        return value
    return check


def _flag(path: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise UsageError(f'{path} must be true or false, got {value!r}')
    return value


def _optional_number(path: str, value: Any) -> float | None:
    return None if value is None else _number(path, value)


def scenario_from_dict(data: Any) -> Scenario:
    """Build and validate a scenario from its YAML structure (unknown keys are errors)."""
    if not isinstance(data, dict):
        raise UsageError(f'a scenario must be a mapping, got {data!r}')
    known = ('robot', 'trajectory', 'sampling', 'controller', 'initial_state')
    for key in data:
        if key not in known:
            raise UsageError(f'unknown config key {key} (known: {", ".join(known)})')
    controller = data.get('controller', {})
    if not isinstance(controller, dict):
        raise UsageError(f'controller must be a mapping, got {controller!r}')
    for key in controller:
        if key != 'distance_error':
            raise UsageError(f'unknown config key controller.{key} (known: distance_error)')
    scenario = Scenario(
        robot=_section('robot', data.get('robot', {}), RobotParams,
                       {'centripetal': _flag, 'I': _optional_number}),
        trajectory=_section('trajectory', data.get('trajectory', {}), TrajectoryParams,
                            {'shape': _choice(sorted(REFERENCES))}),
        sampling=_section('sampling', data.get('sampling', {}), SamplingParams),
        distance_error=_choice(DISTANCE_ERROR_MODES)(
            'controller.distance_error', controller.get('distance_error', 'signed')),
        initial_state=_choice(INITIAL_STATES)('initial_state',
                                              data.get('initial_state', 'matched')),
    )
    return validated(scenario)


def validated(scenario: Scenario) -> Scenario:
    """Check the value ranges; returns the scenario or raises ``UsageError``."""
    if scenario.trajectory.shape not in REFERENCES:
        raise UsageError(f'unknown trajectory {scenario.trajectory.shape!r} '
                         f'(known: {", ".join(sorted(REFERENCES))})')
    sampling, trajectory, robot = scenario.sampling, scenario.trajectory, scenario.robot
    if sampling.dt <= 0:
        raise UsageError(f'sampling.dt must be > 0, got {sampling.dt}')
    if sampling.substeps < 1:
        raise UsageError(f'sampling.substeps must be >= 1, got {sampling.substeps}')
    if trajectory.t_end <= 0:
        raise UsageError(f'trajectory.t_end must be > 0, got {trajectory.t_end}')
    ratio = trajectory.t_end / sampling.dt
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
        raise UsageError(f'trajectory.t_end ({trajectory.t_end}) must be a whole number of '
                         f'samples of sampling.dt ({sampling.dt})')
    for name in ('R', 'L', 'm', 'Iw'):
        if getattr(robot, name) <= 0:
            raise UsageError(f'robot.{name} must be > 0, got {getattr(robot, name)}')
    if robot.m11 <= abs(robot.m12):
        raise UsageError('robot: the inertia matrix M is not positive definite '
                         f'(m11={robot.m11:g}, m12={robot.m12:g})')
    if trajectory.shape == 'circle' and (trajectory.scale == 0 or trajectory.v <= 0):
        raise UsageError('trajectory: the circle needs v > 0 and scale != 0')
    return scenario


def load_scenario(preset: str = 'default', config_file: str | os.PathLike | None = None,
                  shape: str | None = None) -> Scenario:
    """Load the preset over ``default``, a user file over that, then ``shape`` if given."""
    directory = config_dir() / 'presets'
    known = presets()
    if preset not in known:
        raise UsageError(f'unknown preset {preset!r} (known: {", ".join(known)})')
    data = read_yaml(directory / 'default.yaml') or {}
    if preset != 'default':
        data = merge(data, _mapping(read_yaml(directory / f'{preset}.yaml'), preset))
    if config_file is not None:
        data = merge(data, _mapping(read_yaml(config_file), str(config_file)))
    if shape is not None:
        if shape not in REFERENCES:
            known = ', '.join(sorted(REFERENCES))
            raise UsageError(f'unknown trajectory {shape!r} (known: {known})')
        data = merge(data, {'trajectory': {'shape': shape}})
    return scenario_from_dict(data)


def _mapping(data: Any, where: str) -> dict:
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UsageError(f'{where}: expected a mapping of config keys, got {type(data).__name__}')
    return data
