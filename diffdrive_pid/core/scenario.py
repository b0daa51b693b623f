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

    robot:          {R, L, d, mc, mw, m, Im, Iw, Ic, k, c, centripetal, tau_max, I}
    trajectory:     {shape, t_end, v, scale}
    sampling:       {dt, substeps}
    controller:     {distance_error, torque_limit, antiwindup_strategy,
                     tracking_time_constant, derivative_filter_time_constant,
                     lateral_gain, delay_compensation}
    sensing:        {pose_noise_stddev, yaw_noise_stddev, delay_samples, seed}
    cost:           {effort_weight, smoothness_weight, settle_time, lost_distance,
                     max_saturated_fraction}
    initial_state:  matched                  # matched | v1 | rest
    initial_offset: {x, y, theta}            # added to the start pose [m, m, rad]
    plant:          {mjcf, timestep, right_actuator, left_actuator, chassis_body}
                                             # the MuJoCo plant (``--plant mujoco``)

``controller.torque_limit`` left out (or ``null``) takes ``robot.tau_max``. What each key
means, its unit, range or choices and the nodes that take it is the metadata of the section
dataclasses (``core.parameters``, ``core.schema``; the table in ``docs/node_graph.md``): the
checks here read it, and add those across keys (``validated``).
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, Field, fields, replace
import math
import os
from pathlib import Path
import reprlib
import select
import stat
import time
from typing import Any

from diffdrive_pid.core import paths
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.parameters import (ControllerParams, CostParams, INITIAL_STATES,
                                           InitialOffset, PlantParams, RobotParams,
                                           SamplingParams, SensingParams, settle_indices)
from diffdrive_pid.core.parameters import MAX_SEED  # noqa: F401  (the CLI checks seeds by it)
from diffdrive_pid.core.paths import GEOMETRIC_SHAPES
from diffdrive_pid.core.references import reference, REFERENCES, TrajectoryParams
from diffdrive_pid.core.schema import entries, kind_of, SECTION, section, SETTING, setting
import numpy as np
import yaml

PACKAGE = 'diffdrive_pid'
SIMULATOR, MUJOCO_SIMULATOR = 'simulator', 'mujoco_simulator'
ROBOT_NODES = (SIMULATOR, MUJOCO_SIMULATOR)  # the nodes of the robot: the two simulators
QUOTE_LIMIT = 60  # at most this many characters of a user value in a message
MAX_YAML_BYTES = 16 * 2 ** 20  # a config or set file larger than this is refused
PIPE_WAIT = 5.0  # s a named pipe given as a file may take to be written and closed
# Nodes a YAML document may expand to, aliases counted as the nodes they repeat: a large
# scenario set has a few thousand; PyYAML needs about 1 kB per node.
MAX_YAML_NODES = 200_000
# Control steps of one episode (t_end / dt * substeps): its tables take about 100 bytes a
# step per scenario (references, noise, a graph client's samples), so this is about 200 MB;
# 20,000 s at the default dt of 0.01 s.
MAX_CONTROL_STEPS = 2_000_000
# reprlib bounds the work of a repr (a YAML alias bomb expands to billions of items)
_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxtuple, _REPR.maxdict = 3, 20, 20, 20
_REPR.maxstring, _REPR.maxother, _REPR.maxlong = 200, 200, 200


def quote(value: Any) -> str:
    """Return ``repr(value)`` for a message, cut to ``QUOTE_LIMIT`` characters."""
    try:
        text = _REPR.repr(value)
    except ValueError:  # an int too long for repr
        text = f'<an integer of {value.bit_length()} bits>'
    if len(text) > QUOTE_LIMIT:
        text = text[:QUOTE_LIMIT - 3] + '...'
    return text


def shown_key(key: Any) -> str:
    """Return a config key for a message: as it is if short and printable, else quoted."""
    if isinstance(key, str) and len(key) <= QUOTE_LIMIT and key.isprintable():
        return key
    return quote(key)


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


class BoundedLoader(yaml.SafeLoader):
    """
    PyYAML's safe loader with a budget of ``MAX_YAML_NODES`` expanded nodes.

    Each node composed costs one; an alias costs the size of what it repeats, expanded (so a
    "billion laughs" document of nested aliases is refused after a few thousand steps of
    work, before anything is built from it).
    """

    def __init__(self, stream: str, budget: int = MAX_YAML_NODES) -> None:
        super().__init__(stream)
        self.budget = budget
        self._sizes: dict[int, int] = {}

    def compose_node(self, parent, index):
        """Compose one node, charging its cost to the budget first."""
        if self.check_event(yaml.AliasEvent):
            anchor = self.peek_event().anchor
            node = self.anchors.get(anchor)
            self._spend(self._expanded(node) if node is not None else 1)
        else:
            self._spend(1)
        return super().compose_node(parent, index)

    def _spend(self, cost: int) -> None:
        self.budget -= cost
        if self.budget < 0:
            raise UsageError(f'more than {MAX_YAML_NODES} YAML nodes once its aliases are '
                             'expanded: not a config file')

    def _expanded(self, node) -> int:
        """Return the number of nodes ``node`` stands for, aliases expanded (memoised)."""
        size = self._sizes.get(id(node))
        if size is None:
            if isinstance(node, yaml.SequenceNode):
                size = 1 + sum(self._expanded(child) for child in node.value)
            elif isinstance(node, yaml.MappingNode):
                size = 1 + sum(self._expanded(k) + self._expanded(v) for k, v in node.value)
            else:
                size = 1
            self._sizes[id(node)] = size = min(size, MAX_YAML_NODES + 1)
        return size


def load_yaml_text(text: str) -> Any:
    """Parse YAML text with the node budget of ``BoundedLoader`` (``yaml.safe_load`` else)."""
    loader = BoundedLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def read_yaml(path: str | os.PathLike) -> Any:
    """Parse a YAML file; a missing or malformed file is a ``UsageError``."""
    path = Path(path)
    try:
        if path.is_dir():
            raise UsageError(f'{path}: a folder, not a config file')
        if stat.S_ISFIFO(path.stat().st_mode):  # open() would wait for a writer for ever
            data = _read_pipe(path)
        else:
            with open(path, 'rb') as stream:  # at most the limit: /dev/zero too
                data = stream.read(MAX_YAML_BYTES + 1)
        if len(data) > MAX_YAML_BYTES:
            raise UsageError(f'{path}: larger than {MAX_YAML_BYTES // 2 ** 20} MiB: not a '
                             'config file')
        text = data.decode('utf-8')
    except FileNotFoundError:
        raise UsageError(f'{path}: no such file') from None
    except OSError as error:
        raise UsageError(f'{path}: cannot read: {error.strerror}') from None
    except UnicodeDecodeError as error:
        raise UsageError(f'{path}: not UTF-8 text (byte {error.start})') from None
    try:
        return load_yaml_text(text)
    except UsageError as error:
        raise UsageError(f'{path}: {error}') from None
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        problem = getattr(error, 'problem', None) or 'invalid YAML'
        raise UsageError(f'{path}: malformed YAML{where}: {problem}') from None
    except (ValueError, RecursionError) as error:  # a number past int's digit limit, deep nesting
        raise UsageError(f'{path}: malformed YAML: {str(error)[:QUOTE_LIMIT]}') from None


def _read_pipe(path: Path) -> bytes:
    """Read a named pipe to its end (at most the limit + 1 bytes) within ``PIPE_WAIT`` s."""
    descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        data, deadline = b'', time.monotonic() + PIPE_WAIT
        while len(data) <= MAX_YAML_BYTES:
            left = max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([descriptor], [], [], left)
            if not ready:
                raise UsageError(f'{path}: a named pipe that nothing wrote and closed within '
                                 f'{PIPE_WAIT:g} s')
            chunk = os.read(descriptor, 1 << 16)
            if not chunk:
                break
            data += chunk
        return data
    finally:
        os.close(descriptor)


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
class Scenario:
    """Everything an episode depends on; its fields' metadata is the schema (``core.schema``)."""

    robot: RobotParams = section(RobotParams, ROBOT_NODES)
    trajectory: TrajectoryParams = section(TrajectoryParams,
                                           ROBOT_NODES + ('controller', 'trajectory'))
    sampling: SamplingParams = section(SamplingParams, ROBOT_NODES + ('controller', 'trajectory'))
    # the controller node's parameters are this section's keys without ``controller.``
    controller: ControllerParams = section(ControllerParams, ('controller',), prefixed=False)
    # the controller reads delay_samples (delay_compensation); it takes the whole section
    sensing: SensingParams = section(SensingParams, ROBOT_NODES + ('controller',))
    cost: CostParams = section(CostParams, ())  # the tuner's cost: no node's parameter
    initial_state: str = setting('matched', 'initial state of the robot', choices=INITIAL_STATES,
                                 nodes=ROBOT_NODES)
    initial_offset: InitialOffset = section(InitialOffset, ROBOT_NODES)
    plant: PlantParams = section(PlantParams, (MUJOCO_SIMULATOR,))

    @property
    def distance_error(self) -> str:
        """Return the ``controller.distance_error`` mode."""
        return self.controller.distance_error

    @property
    def delay_steps(self) -> int:
        """Return the sensing delay in control steps: ``delay_samples * substeps``."""
        return self.sensing.delay_samples * self.sampling.substeps

    @property
    def compensates_delay(self) -> bool:
        """Tell whether a delayed pose meets the reference of its own time (MODEL.md)."""
        return self.controller.delay_compensation == 'reference_time' and self.delay_steps > 0

    @property
    def settle_indices(self) -> tuple[int, int]:
        """Return the first sample and control step with ``t >= cost.settle_time``."""
        return settle_indices(self.cost.settle_time, self.sampling.dt, self.control_dt)

    @property
    def saturation_limit(self) -> float:
        """Return the torque that counts as saturated: the smaller active limit (0: none)."""
        limits = [v for v in (self.robot.tau_max, self.controller.torque_limit) if v > 0]
        return min(limits) if limits else 0.0

    def sensing_noise(self) -> np.ndarray:
        """
        Return the sensing noise of every control step ``j``: ``(N substeps + 1, 3)``.

        Columns ``[x, y, theta]``; one sequence per scenario and ``sensing.seed`` (common
        random numbers: every candidate sees the same noise). All zero without noise.
        """
        n = self.n_steps * self.sampling.substeps + 1
        sensing = self.sensing
        if not (sensing.pose_noise_stddev > 0 or sensing.yaw_noise_stddev > 0):
            return np.zeros((n, 3))
        noise = np.random.default_rng(sensing.seed).standard_normal((n, 3))
        noise[:, :2] *= sensing.pose_noise_stddev
        noise[:, 2] *= sensing.yaw_noise_stddev
        return noise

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
        offset = self.initial_offset
        return np.array([start.x[0] + offset.x, start.y[0] + offset.y,
                         start.theta[0] + offset.theta, omega_right, omega_left])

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
                'sampling': asdict(self.sampling), 'controller': asdict(self.controller),
                'sensing': asdict(self.sensing), 'cost': asdict(self.cost),
                'initial_state': self.initial_state,
                'initial_offset': asdict(self.initial_offset), 'plant': asdict(self.plant)}


SECTIONS = tuple(item.name for item in fields(Scenario))  # the top-level keys, in file order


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
        raise UsageError(f'{path} must be a number, got {quote(value)}')
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an int beyond any float
        finite = False
    if not finite:
        raise UsageError(f'{path} must be finite, got {quote(value)}')
    if integer:
        if float(value) != int(value):
            raise UsageError(f'{path} must be a whole number, got {quote(value)}')
        return int(value)
    return float(value)


def _section(path: str, data: Any, cls: type) -> Any:
    if not isinstance(data, dict):
        raise UsageError(f'{path} must be a mapping, got {quote(data)}')
    names = {f.name: f for f in fields(cls)}
    values = {}
    for key, value in data.items():
        if key not in names:
            raise UsageError(f'unknown config key {path}.{shown_key(key)} '
                             f'(known: {", ".join(names)})')
        values[key] = _parsed(f'{path}.{key}', value, names[key])
    return cls(**values)


def _parsed(path: str, value: Any, item: Field) -> Any:
    """Return one value of a file as its field's type and choices (``core.schema``) want it."""
    found, kind = item.metadata[SETTING], kind_of(item.type)
    if found.optional and value is None:
        return None
    if kind == 'bool':
        return _flag(path, value)
    if kind == 'str':
        return _choice(found.names)(path, value) if found.names else _text(path, value)
    return _number(path, value, integer=kind == 'int')


def _choice(options: tuple | list):
    def check(path: str, value: Any) -> str:
        if value not in options:
            raise UsageError(f'{path} must be one of {", ".join(options)}, got {quote(value)}')
        return value
    return check


def _flag(path: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise UsageError(f'{path} must be true or false, got {quote(value)}')
    return value


def _text(path: str, value: Any) -> str:
    if not isinstance(value, str) or len(value) > 4096 or '\0' in value:
        raise UsageError(f'{path} must be a string, got {quote(value)}')
    return value


def scenario_from_dict(data: Any) -> Scenario:
    """Build and validate a scenario from its YAML structure (unknown keys are errors)."""
    if not isinstance(data, dict):
        raise UsageError(f'a scenario must be a mapping, got {quote(data)}')
    for key in data:
        if key not in SECTIONS:
            raise UsageError(f'unknown config key {shown_key(key)} (known: {", ".join(SECTIONS)})')
    values = {}
    for item in fields(Scenario):
        if SECTION in item.metadata:
            values[item.name] = _section(item.name, data.get(item.name, {}), item.default_factory)
        else:
            values[item.name] = _parsed(item.name, data.get(item.name, item.default), item)
    if values['controller'].torque_limit is None:
        values['controller'] = replace(values['controller'], torque_limit=values['robot'].tau_max)
    return validated(Scenario(**values))


def validated(scenario: Scenario) -> Scenario:
    """
    Check the values; returns the scenario or raises ``UsageError``.

    First each value's range, as the schema gives it (``Setting.problem``), then the checks
    across keys, written here.
    """
    if scenario.trajectory.shape not in REFERENCES:
        raise UsageError(f'unknown trajectory {quote(scenario.trajectory.shape)} '
                         f'(known: {", ".join(sorted(REFERENCES))})')
    for entry in entries(Scenario):
        value: Any = scenario
        for part in entry.key.split('.'):
            value = getattr(value, part)
        problem = entry.setting.problem(value)
        if problem:
            raise UsageError(f'{entry.key} {problem}, got {value}')
    scenario = _resolved_path(scenario)
    sampling, trajectory, robot = scenario.sampling, scenario.trajectory, scenario.robot
    ratio = trajectory.t_end / sampling.dt
    if not ratio * sampling.substeps <= MAX_CONTROL_STEPS:  # before anything is allocated
        raise UsageError(f'an episode of {ratio * sampling.substeps:.3g} control steps '
                         f'(t_end / dt * substeps = {trajectory.t_end:g} / {sampling.dt:g} * '
                         f'{sampling.substeps}) is more than {MAX_CONTROL_STEPS:,}: its '
                         'tables would take about 100 bytes a step: shorten t_end or raise dt')
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
        raise UsageError(f'trajectory.t_end ({trajectory.t_end}) must be a whole number of '
                         f'samples of sampling.dt ({sampling.dt})')
    if robot.m11 <= abs(robot.m12):
        raise UsageError('robot: the inertia matrix M is not positive definite '
                         f'(m11={robot.m11:g}, m12={robot.m12:g})')
    if trajectory.shape == 'circle' and (trajectory.scale == 0 or trajectory.v <= 0):
        raise UsageError('trajectory: the circle needs v > 0 and scale != 0')
    if scenario.sensing.delay_samples > scenario.n_steps:
        raise UsageError(f'sensing.delay_samples ({scenario.sensing.delay_samples}) must not '
                         f"exceed the episode's {scenario.n_steps} samples")
    return scenario


def _resolved_path(scenario: Scenario) -> Scenario:
    """
    Check a path's geometry and profile; fix its file to an absolute path, ``t_end: 0`` to time.

    ``t_end: 0`` becomes the time the profile needs to reach the end (one lap of a closed
    path), rounded up to a whole number of samples. The paper's circle and sine keep their own
    timing: neither takes another profile or ``t_end: 0``.
    """
    trajectory = scenario.trajectory
    if trajectory.shape not in GEOMETRIC_SHAPES:
        if trajectory.profile != 'constant':
            raise UsageError(f'trajectory.profile {trajectory.profile} is for the lemniscate, '
                             f'the square, waypoints and paths; the {trajectory.shape} keeps '
                             'its own timing (eqs 15, 16)')
        if trajectory.t_end == 0:
            raise UsageError(f'trajectory.t_end must be > 0 for the {trajectory.shape} (0, the '
                             "profile's time, is for the lemniscate, the square, waypoints and "
                             'paths)')
        return scenario
    if not trajectory.v > 0:
        raise UsageError(f'trajectory.v must be > 0 for the {trajectory.shape}, got '
                         f'{trajectory.v:g}')
    if trajectory.file and trajectory.shape in paths.FILE_SHAPES:
        trajectory = replace(trajectory, file=os.path.abspath(trajectory.file))
    path = paths.curve(trajectory)
    paths.cached_profile(trajectory)  # its errors now, not at the first reference
    paths.constant_speed_check(trajectory, path)
    if trajectory.t_end == 0:
        needed = paths.duration(trajectory)
        dt = scenario.sampling.dt
        if not needed / dt * scenario.sampling.substeps <= MAX_CONTROL_STEPS:
            raise UsageError(f'the {trajectory.shape} takes {needed:.3g} s at this profile: '
                             f'more than {MAX_CONTROL_STEPS:,} control steps')
        trajectory = replace(trajectory, t_end=round(math.ceil(needed / dt - 1e-9) * dt, 12))
    return replace(scenario, trajectory=trajectory)


def load_scenario(preset: str = 'default', config_file: str | os.PathLike | None = None,
                  shape: str | None = None) -> Scenario:
    """Load the preset over ``default``, a user file over that, then ``shape`` if given."""
    directory = config_dir() / 'presets'
    known = presets()
    if preset not in known:
        raise UsageError(f'unknown preset {quote(preset)} (known: {", ".join(known)})')
    data = read_yaml(directory / 'default.yaml') or {}
    if preset != 'default':
        data = merge(data, _mapping(read_yaml(directory / f'{preset}.yaml'), preset))
    if config_file is not None:
        data = merge(data, _mapping(read_yaml(config_file), str(config_file)))
    if shape is not None:
        if shape not in REFERENCES:
            known = ', '.join(sorted(REFERENCES))
            raise UsageError(f'unknown trajectory {quote(shape)} (known: {known})')
        data = merge(data, {'trajectory': {'shape': shape}})
    return scenario_from_dict(data)


def _mapping(data: Any, where: str) -> dict:
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UsageError(f'{where}: expected a mapping of config keys, got {type(data).__name__}')
    return data
