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
Scenario sets for robust tuning: many scenarios over one base, and a held-out sample.

A set is one YAML file (examples in ``config/scenario_sets/``)::

    name: robust_default            # optional, default: the file's stem
    base:                           # optional
      preset: default               # optional, default 'default' (config/presets/<name>.yaml)
      overrides: {robot.c: 0.001}   # optional, nested or dotted keys, applied to every scenario
    scenarios:                      # optional: explicit scenarios, one mapping of overrides each
      - {}                          # the base itself
      - {trajectory.shape: sine, robot.m: 2.4}
    sample:                         # optional: a Latin hypercube over ranges
      size: 8                       # LHS points, a positive integer
      seed: 0                       # optional, default 0
      paths: [circle, sine]         # optional: every point is run on each of these paths:
                                    # shape names or {name:, shape:, trajectory keys}, a
                                    # relative file relative to this set's folder
      ranges:                       # one LHS dimension per entry, in file order
        robot.R: {scale: [0.95, 1.05]}             # base value times a factor in [0.95, 1.05]
        initial_offset.x: {range: [-0.05, 0.05]}   # an absolute value in [-0.05, 0.05]
        sensing.seed: {integers: [0, 1000000]}     # an integer in [0, 1000000], both included
        masses:                                    # a group: one draw sets every key
          keys: [robot.mc, robot.mw, robot.m, robot.Im, robot.Iw, robot.Ic]
          scale: [0.8, 1.2]
    holdout:                        # optional, only with a sample
      size: 32                      # LHS points, default 64
      seed: 1                       # default sample.seed + 1; must differ from sample.seed
      paths: [square]               # optional: held-out paths (default: sample.paths)
    bounds:                         # optional: the search box of this problem
      lower: 0                      # every PID gain's, default 0
      upper: 10                     # default 200
      lateral_gain: [0, 20]         # optional: search k_lat too, in [low, high] (1/m)
    constraints:                    # optional: required margins of the linearised loops
      min_phase_margin: 30          # degrees
      min_delay_margin: 0.01        # seconds, on top of the modelled sensing delay

``bounds`` and ``constraints`` describe the tuning problem the set poses (pymoo keeps bounds
with the problem, not the algorithm): the tuner uses them unless told otherwise
(``--algo-config`` with ``lower``/``upper``, ``--min-phase-margin``, ``--min-delay-margin``).
``bounds.lateral_gain`` makes the lateral gain ``k_lat`` (MODEL.md, "Converging to the path")
a seventh searched variable in its own box (``0 <= low < high``; the tuner's
``--no-tune-lateral`` keeps it at the scenarios' ``controller.lateral_gain`` instead); without
it the six PID gains are searched (``--tune-lateral`` adds ``k_lat`` in ``[0, 20]``).

The data of a scenario is ``default.yaml``, the preset merged over it, ``base.overrides``, the
``config_file`` given to :func:`load_scenario_set` (like a preset given there, it wins over
the set's base), then the scenario's own overrides (:func:`apply_overrides`); it is validated
by ``scenario_from_dict``, so an unknown key is an error naming the set entry that gave it.

Training scenarios are the explicit ``scenarios`` (in order), then the sample: point 0 on
each path in ``paths`` order, point 1 on each path, ... So a set has ``len(scenarios) +
sample.size * len(paths)`` training scenarios (``len(paths)`` is 1 without ``paths``: the
base shape) and ``holdout.size * len(paths)`` held-out ones. Each path sees every point (the
paths are compared on the same perturbations) and the points of one path form a Latin
hypercube. The holdout is a second Latin hypercube of the same ranges, with its own seed and
size, on ``holdout.paths`` if given (train on some paths, hold out others), else the same
paths.

The unit sample comes from ``scipy.stats.qmc.LatinHypercube(d, seed=seed)``, ``d`` the number
of range entries: with ``n`` points each entry's ``n`` draws fall one in each of the ``n``
equal strata of its interval. A draw ``u`` in ``[0, 1)`` gives ``low + u (high - low)`` for
``range`` (a value) and ``scale`` (a factor of the base value), and ``low + floor(u (high -
low + 1))`` for ``integers``. The base value of a ``scale`` is the merged data's value, else
the ``Scenario`` default; ``robot.I`` left out (``None``: the sum of its parts) scales that
sum, ``RobotParams.inertia``. At both ends of every range the scenario is validated, and
``robot.R``, ``robot.L`` and the ``robot.m*`` and ``robot.I*`` values must stay > 0
(``robot.Ic`` >= 0), so a bad range is an error whatever the seed.

Every bad input is a ``UsageError`` with a one-line message that names the set file and the
key. :func:`aggregate` folds a candidates x scenarios cost matrix into one cost per candidate;
``core.holdout``'s :func:`holdout_summary` and :func:`holdout_line` (imported here too)
summarize held-out metrics.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import re
from typing import Any

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import GAIN_BOUNDS, LATERAL_GAIN_BOUNDS
from diffdrive_pid.core.holdout import holdout_line, holdout_summary  # noqa: F401 (their home)
from diffdrive_pid.core.paths import path_entries, path_name, PathEntry
from diffdrive_pid.core.scenario import (config_dir, merge, numeric, presets, quote, read_yaml,
                                         Scenario, scenario_from_dict)
import numpy as np

SET_KEYS = ('name', 'base', 'scenarios', 'sample', 'holdout', 'bounds', 'constraints')
BOUNDS_KEYS = ('lower', 'upper', 'lateral_gain')
LATERAL_KEY = 'lateral_gain'  # bounds.lateral_gain: k_lat is searched, in this box
CONSTRAINT_KEYS = ('min_phase_margin', 'min_delay_margin')
BASE_KEYS = ('preset', 'overrides')
SAMPLE_KEYS = ('size', 'seed', 'paths', 'ranges')
HOLDOUT_KEYS = ('size', 'seed', 'paths')
RANGE_FORMS = ('scale', 'range', 'integers')
DEFAULT_HOLDOUT_SIZE = 64
MAX_POINTS = 10_000  # Latin-hypercube points of a sample or a holdout: each is a scenario
AGGREGATES = 'mean, worst, cvar:ALPHA with 0 < ALPHA <= 1'
SHAPE_KEY = 'trajectory.shape'
SHORT_NAMES = {'initial_offset.x': 'x0', 'initial_offset.y': 'y0',
               'initial_offset.theta': 'th0'}
POSITIVE = re.compile(r'robot\.(R|L|m\w*|I\w*)')  # must stay > 0 over a range (Ic: >= 0)
NONNEGATIVE = ('robot.Ic',)
_MISSING = object()


def _validated(data: dict, where: str) -> Scenario:
    """Return ``scenario_from_dict(data)``; its error is prefixed with ``where``."""
    try:
        return scenario_from_dict(data)
    except UsageError as error:  # its values are already quoted short (scenario.quote)
        raise UsageError(f'{where}: {" ".join(str(error).split())}') from None


def _split(key: Any, where: str) -> list[str]:
    parts = key.split('.') if isinstance(key, str) else []
    if not parts or not all(parts):
        raise UsageError(f'{where}: bad key {quote(key)} (dotted, like robot.m)')
    return parts


def flatten(overrides: dict, prefix: str = '') -> dict:
    """Return nested overrides as dotted keys: ``{'robot': {'m': 2}}`` -> ``{'robot.m': 2}``."""
    out = {}
    for key, value in overrides.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict) and value:
            out.update(flatten(value, f'{name}.'))
        else:
            out[name] = copy.deepcopy(value)
    return out


def apply_overrides(data: dict, overrides: dict) -> dict:
    """
    Return a copy of ``data`` with dotted-key ``overrides`` set in it.

    ``'robot.m': 2.4`` sets ``data['robot']['m']`` (making missing sections), a key without a
    dot like ``'initial_state'`` sets the top level, and a mapping value is merged into a
    mapping already there. ``data`` is not changed.
    """
    out = copy.deepcopy(data)
    for key, value in overrides.items():
        parts = _split(key, 'override')
        node = out
        for depth, part in enumerate(parts[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            elif not isinstance(child, dict):
                section = '.'.join(parts[:depth + 1])
                raise UsageError(f'override {key}: {section} is not a section '
                                 f'(it is {quote(child)})')
            node = child
        if isinstance(value, dict) and isinstance(node.get(parts[-1]), dict):
            node[parts[-1]] = merge(node[parts[-1]], value)
        else:
            node[parts[-1]] = copy.deepcopy(value)
    return out


def apply_overrides_at(data: dict, overrides: dict, where: str) -> dict:
    """Return :func:`apply_overrides`, its error prefixed with ``where``."""
    try:
        return apply_overrides(data, overrides)
    except UsageError as error:
        raise UsageError(f'{where}: {error}') from None


def _lookup(data: Any, key: str) -> Any:
    for part in key.split('.'):
        if not isinstance(data, dict) or part not in data:
            return _MISSING
        data = data[part]
    return data


def scenario_sets() -> list[str]:
    """Names of the scenario sets in ``config/scenario_sets`` (none if it is not there)."""
    return sorted(p.stem for p in (config_dir() / 'scenario_sets').glob('*.yaml'))


def resolve_set_path(path: str | os.PathLike) -> Path:
    """Return ``path``, or ``config/scenario_sets/<path>.yaml`` for the name of a shipped set."""
    path = Path(path)
    if not path.exists() and path.suffix == '' and len(path.parts) == 1:
        try:
            shipped = config_dir() / 'scenario_sets' / f'{path}.yaml'
        except UsageError:
            return path
        if shipped.is_file():
            return shipped
    return path


def _mapping(value: Any, where: str, keys: tuple | None = None) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise UsageError(f'{where} must be a mapping, got {quote(value)}')
    for key in value:
        if keys is not None and key not in keys:
            raise UsageError(f'{where}: unknown key {quote(key)} (known: {", ".join(keys)})')
    return value


def _positive_int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise UsageError(f'{where} must be a positive integer, got {quote(value)}')
    if value > MAX_POINTS:
        raise UsageError(f'{where} must be at most {MAX_POINTS:,}, got {quote(value)}')
    return value


def _number_at_least_zero(value: Any, where: str) -> float:
    value = numeric(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value) or value < 0:
        raise UsageError(f'{where} must be a number >= 0, got {quote(value)}')
    return float(value)


def _search_bounds(raw: dict, where: str) -> tuple[tuple[float, float] | None,
                                                   tuple[float, float] | None]:
    """Return the set's bounds of the PID gains and of ``k_lat`` (``None``: not given)."""
    if raw.get('bounds') is None:
        return None, None
    spec = _mapping(raw['bounds'], f'{where}: bounds', BOUNDS_KEYS)
    lower = _number_at_least_zero(spec.get('lower', GAIN_BOUNDS[0]), f'{where}: bounds.lower')
    upper = _number_at_least_zero(spec.get('upper', GAIN_BOUNDS[1]), f'{where}: bounds.upper')
    if not lower < upper:
        raise UsageError(f'{where}: bounds.lower ({lower:g}) must be below bounds.upper '
                         f'({upper:g})')
    return (lower, upper), _lateral_bounds(spec.get(LATERAL_KEY), where)


def _lateral_bounds(value: Any, where: str) -> tuple[float, float] | None:
    """Return ``bounds.lateral_gain`` as ``(low, high)`` with ``0 <= low < high``, or None."""
    if value is None:
        return None
    where = f'{where}: bounds.{LATERAL_KEY}'
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise UsageError(f'{where} must be a list [low, high] of k_lat (1/m), like '
                         f'{list(LATERAL_GAIN_BOUNDS)}, got {quote(value)}')
    low, high = (_number_at_least_zero(bound, where) for bound in value)
    if not low < high:
        raise UsageError(f'{where}: low ({low:g}) must be below high ({high:g})')
    return low, high


def _constraints(raw: dict, where: str) -> dict:
    spec = _mapping(raw.get('constraints'), f'{where}: constraints', CONSTRAINT_KEYS)
    return {key: _number_at_least_zero(value, f'{where}: constraints.{key}')
            for key, value in spec.items()}


def _seed(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise UsageError(f'{where} must be an integer >= 0, got {quote(value)}')
    return value


def _label_value(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return str(value).lower()
    if isinstance(value, float):
        return f'{value:.4g}'
    text = str(value)
    return text if len(text) <= 24 else text[:21] + '...'


def _short(key: str) -> str:
    return SHORT_NAMES.get(key, key.rsplit('.', 1)[-1])


def label(overrides: dict) -> str:
    """Return a short description of dotted overrides, like ``'sine m=2.4'`` (or nominal)."""
    tokens = [_label_value(overrides[SHAPE_KEY])] if SHAPE_KEY in overrides else []
    tokens += [f'{_short(key)}={_label_value(value)}' for key, value in overrides.items()
               if key != SHAPE_KEY]
    return ' '.join(tokens) or 'nominal'


@dataclass(frozen=True)
class RangeSpec:
    """One LHS dimension: the keys it sets, its form and its bounds (both included)."""

    short: str  # its name in labels: the group's, or the key's last part
    keys: tuple
    form: str  # scale | range | integers
    low: float
    high: float

    def values(self, u: float, base: dict) -> tuple[dict, str]:
        """Return the overrides for the unit draw ``u`` (``base``: key -> value) and a token."""
        if self.form == 'integers':
            value = min(int(self.low + math.floor(u * (self.high - self.low + 1))),
                        int(self.high))
            return {key: value for key in self.keys}, f'{self.short}={value}'
        value = float(self.low + u * (self.high - self.low))
        if self.form == 'scale':
            return ({key: float(base[key] * value) for key in self.keys},
                    f'{self.short}*{value:.3f}')
        sign = '+' if self.low < 0 else ''
        return {key: value for key in self.keys}, f'{self.short}={value:{sign}.3g}'


def _bounds(value: Any, where: str, integer: bool) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise UsageError(f'{where} must be a list [low, high], got {quote(value)}')
    bounds = []
    for bound in value:
        number = numeric(bound)
        if isinstance(number, bool) or not isinstance(number, (int, float)) \
                or not math.isfinite(number):
            raise UsageError(f'{where}: the bounds must be numbers, got {quote(bound)}')
        if integer and float(number) != int(number):
            raise UsageError(f'{where}: the bounds must be whole numbers, got {quote(bound)}')
        bounds.append(int(number) if integer else float(number))
    if bounds[0] > bounds[1]:
        raise UsageError(f'{where}: low {bounds[0]:g} > high {bounds[1]:g}')
    return bounds[0], bounds[1]


def _range_spec(name: Any, spec: Any, where: str) -> RangeSpec:
    if not isinstance(name, str) or not name:
        raise UsageError(f'{where}: bad range name {quote(name)}')
    where = f'{where}.{name}'
    if not isinstance(spec, dict):
        raise UsageError(f'{where} must be a mapping like {{scale: [0.8, 1.2]}}, '
                         f'got {quote(spec)}')
    for form in spec:
        if form not in RANGE_FORMS + ('keys',):
            raise UsageError(f'{where}: unknown range form {quote(form)} '
                             f'(known: {", ".join(RANGE_FORMS)}; keys for a group)')
    forms = [form for form in RANGE_FORMS if form in spec]
    if len(forms) != 1:
        raise UsageError(f'{where} needs exactly one of {", ".join(RANGE_FORMS)}')
    form = forms[0]
    if 'keys' in spec:
        keys = spec['keys']
        if not isinstance(keys, list) or not keys:
            raise UsageError(f'{where}.keys must be a non-empty list of keys, got {quote(keys)}')
        for key in keys:
            _split(key, f'{where}.keys')
        if len(set(keys)) != len(keys):
            raise UsageError(f'{where}.keys lists a key twice')
    else:
        _split(name, where)
        keys = [name]
    low, high = _bounds(spec[form], f'{where}.{form}', form == 'integers')
    return RangeSpec(name if 'keys' in spec else _short(name), tuple(keys), form, low, high)


def _base_value(key: str, data: dict, scenario: Scenario, where: str) -> float:
    """Return the value a ``scale`` of ``key`` multiplies: the data's, or the default."""
    value = _lookup(data, key)
    if value is _MISSING or value is None:
        value = _lookup(scenario.to_dict(), key)
    if (value is _MISSING or value is None) and key == 'robot.I':
        value = scenario.robot.inertia
    if value is _MISSING:
        _validated(apply_overrides(data, {key: 1.0}), where)  # an unknown key says so
        raise UsageError(f'{where}: cannot scale {key}: it has no base value '
                         '(set it in base.overrides, or use range)')
    number = numeric(value)
    if isinstance(number, bool) or not isinstance(number, (int, float)):
        raise UsageError(f'{where}: cannot scale {key}: its base value {quote(value)} '
                         'is not a number')
    return float(number)


def _check_ends(spec: RangeSpec, base: dict, data: dict, where: str) -> None:
    """Validate the scenario at both ends of a range (a group at its joint ends)."""
    for bound in (spec.low, spec.high):
        overrides = {}
        for key in spec.keys:
            value = base[key] * bound if spec.form == 'scale' else bound
            floor = 'must be >= 0' if key in NONNEGATIVE else 'must be > 0'
            if POSITIVE.fullmatch(key) and (value < 0 or (value == 0 and key not in NONNEGATIVE)):
                raise UsageError(f'{where}: {key} would be {value:.4g} at {spec.form} '
                                 f'{bound:g} ({floor})')
            overrides[key] = value
        _validated(apply_overrides(data, overrides), f'{where} at {spec.form} bound {bound:g}')


@dataclass(frozen=True)
class Sampler:
    """The ranges and paths of a set's sample; ``draw`` returns its scenarios' overrides."""

    specs: tuple
    paths: tuple  # PathEntry items; empty: the base shape
    base: dict  # key -> base value, for the scale ranges

    def draw(self, size: int, seed: int, where: str,
             paths: tuple | None = None) -> list[tuple[dict, str, str]]:
        """
        Return ``size * len(paths)`` (overrides, label, where, path) items, point by point.

        ``paths`` (``PathEntry`` items) default to the sample's; ``path`` is the entry's name
        (``None`` without paths: the base's shape).
        """
        paths = self.paths if paths is None else paths
        from scipy.stats import qmc  # on first use: scipy.stats takes 0.5-1 s to import
        unit = qmc.LatinHypercube(len(self.specs), seed=seed).random(size)
        out = []
        for point, row in enumerate(unit):
            overrides, tokens = {}, []
            for spec, u in zip(self.specs, row):
                values, token = spec.values(float(u), self.base)
                overrides.update(values)
                tokens.append(token)
            for path in paths or (None,):
                if path is None:
                    out.append((dict(overrides), ' '.join(tokens), f'{where} point {point}',
                                None))
                else:
                    out.append(({**path.overrides, **overrides},
                                ' '.join([path.name] + tokens),
                                f'{where} point {point} on {path.name}', path.name))
        return out


def _sampler(sample: dict, data: dict, where: str, folder: Path | None) -> Sampler:
    ranges = sample.get('ranges')
    if not isinstance(ranges, dict) or not ranges:
        raise UsageError(f'{where}.ranges must be a non-empty mapping of ranges, '
                         f'got {quote(ranges)}')
    specs = [_range_spec(name, spec, f'{where}.ranges') for name, spec in ranges.items()]
    seen = {}
    for name, spec in zip(ranges, specs):
        for key in spec.keys:
            if key in seen:
                raise UsageError(f'{where}.ranges: {key} is in both {seen[key]} and {name}')
            seen[key] = name
    paths = _path_entries(sample.get('paths'), data, f'{where}.paths', folder)
    for key, name in seen.items():
        if any(key in path.overrides for path in paths):
            raise UsageError(f'{where}.ranges.{name}: {key} is set by sample.paths')
    scenario = _validated(data, where)
    base = {}
    for name, spec in zip(ranges, specs):
        entry = f'{where}.ranges.{name}'
        if spec.form == 'scale':
            base.update({key: _base_value(key, data, scenario, entry) for key in spec.keys})
        _check_ends(spec, base, data, entry)
    return Sampler(tuple(specs), paths, base)


def _path_entries(paths: Any, data: dict, where: str, folder: Path) -> tuple:
    """Return ``core.paths.path_entries``, each validated on the base data."""
    entries = path_entries(paths, where, folder)
    for path in entries:
        _validated(apply_overrides(data, path.overrides), f'{where}: {path.name}')
    return entries


@dataclass
class ScenarioSet:
    """Training and held-out scenarios with their labels and dotted-key overrides."""

    name: str
    training: list[Scenario]
    holdout: list[Scenario]
    training_labels: list[str]
    holdout_labels: list[str]
    training_overrides: list[dict]
    holdout_overrides: list[dict]
    preset: str = 'default'
    base_overrides: dict = field(default_factory=dict)
    source: str = ''
    nominal: list[Scenario] = field(default_factory=list)  # the base on each path of the set
    bounds: tuple[float, float] | None = None  # (lower, upper) of every PID gain, if given
    constraints: dict = field(default_factory=dict)  # min_phase_margin, min_delay_margin
    lateral_bounds: tuple[float, float] | None = None  # k_lat's box when the set searches it
    training_paths: list[str] = field(default_factory=list)  # each scenario's path name
    holdout_paths: list[str] = field(default_factory=list)
    nominal_paths: list[str] = field(default_factory=list)  # the name of each nominal

    def to_dict(self) -> dict:
        """Return the set as a JSON-ready structure (labels and overrides, not scenarios)."""
        def entries(labels, overrides):
            return [{'label': text, 'overrides': copy.deepcopy(values)}
                    for text, values in zip(labels, overrides)]
        return {'name': self.name, 'source': self.source, 'preset': self.preset,
                'base_overrides': copy.deepcopy(self.base_overrides),
                'training': entries(self.training_labels, self.training_overrides),
                'holdout': entries(self.holdout_labels, self.holdout_overrides)}


def _base_data(where: str, base: dict, preset: str | None,
               config_file: str | os.PathLike | None) -> tuple[str, dict, dict]:
    """Return the preset name, the base data and the flat base overrides."""
    preset = base.get('preset', 'default') if preset is None else preset
    known = presets()
    if preset not in known:
        raise UsageError(f'{where}: unknown preset {quote(preset)} '
                         f'(known: {", ".join(known)})')
    directory = config_dir() / 'presets'
    data = read_yaml(directory / 'default.yaml') or {}
    if preset != 'default':
        data = merge(data, _mapping(read_yaml(directory / f'{preset}.yaml'), f'preset {preset}'))
    overrides = flatten(_mapping(base.get('overrides'), f'{where}: base.overrides'))
    data = apply_overrides_at(data, overrides, f'{where}: base.overrides')
    _validated(data, f'{where}: base.overrides')
    if config_file is not None:
        user = read_yaml(config_file)
        data = merge(data, _mapping(user, str(config_file)))
        _validated(data, str(config_file))
    return preset, data, overrides


def _holdout_items(spec: Any, sampler: Sampler, seed: int, data: dict, where: str,
                   folder: Path) -> list[tuple]:
    """Return the held-out sample's (overrides, label, where, path) items."""
    spec = _mapping(spec, f'{where}: holdout', HOLDOUT_KEYS)
    size = _positive_int(spec.get('size', DEFAULT_HOLDOUT_SIZE), f'{where}: holdout.size')
    holdout_seed = _seed(spec.get('seed', seed + 1), f'{where}: holdout.seed')
    if holdout_seed == seed:
        raise UsageError(f'{where}: holdout.seed must differ from sample.seed '
                         f'({seed}): the holdout is a sample of its own')
    paths = None
    if spec.get('paths') is not None:
        if not sampler.paths:
            raise UsageError(f'{where}: holdout.paths needs sample.paths')
        paths = _path_entries(spec['paths'], data, f'{where}: holdout.paths', folder)
    return sampler.draw(size, holdout_seed, f'{where}: holdout', paths)


def load_scenario_set(path: str | os.PathLike, preset: str | None = None,
                      config_file: str | os.PathLike | None = None) -> ScenarioSet:
    """
    Read a scenario set file and build its training and held-out scenarios.

    ``path`` may also be the name of a set in ``config/scenario_sets``. ``preset``, if given,
    replaces the set's ``base.preset``; ``config_file`` is merged over the set's base.
    """
    path = resolve_set_path(path)
    where, folder = str(path), Path(path).resolve().parent
    raw = _mapping(read_yaml(path), where, SET_KEYS)
    name = raw.get('name', path.stem)
    if not isinstance(name, str) or not name:
        raise UsageError(f'{where}: name must be a non-empty string, got {quote(name)}')
    base = _mapping(raw.get('base'), f'{where}: base', BASE_KEYS)
    preset, data, base_overrides = _base_data(where, base, preset, config_file)

    entries = raw.get('scenarios')
    if entries is None:
        entries = []
    if not isinstance(entries, list):
        raise UsageError(f'{where}: scenarios must be a list of mappings of overrides, '
                         f'got {quote(entries)}')
    training = []  # (overrides, label, where, path name or None) for each scenario
    for index, entry in enumerate(entries):
        entry_where = f'{where}: scenarios[{index}]'
        if not isinstance(entry, dict):
            raise UsageError(f'{entry_where} must be a mapping of overrides, '
                             f'got {quote(entry)}')
        overrides = flatten(entry)
        training.append((overrides, label(overrides), entry_where, None))
    sample = raw.get('sample')
    if sample is None and raw.get('holdout') not in (None, False):
        raise UsageError(f'{where}: holdout needs a sample (it is drawn from sample.ranges)')
    if sample is None and not training:
        raise UsageError(f'{where}: empty scenario set: give scenarios or a sample')

    holdout, sample_paths = [], ()
    if sample is not None:
        sample = _mapping(sample, f'{where}: sample', SAMPLE_KEYS)
        size = _positive_int(sample.get('size'), f'{where}: sample.size')
        seed = _seed(sample.get('seed', 0), f'{where}: sample.seed')
        sampler = _sampler(sample, data, f'{where}: sample', folder)
        sample_paths = sampler.paths
        training += sampler.draw(size, seed, f'{where}: sample')
        if raw.get('holdout') is not False:
            holdout = _holdout_items(raw.get('holdout'), sampler, seed, data, where, folder)

    def build(items):
        return [_validated(apply_overrides_at(data, overrides, entry), entry)
                for overrides, _, entry, _ in items]

    def names(items, scenarios):
        return [name or path_name(scenario.trajectory)
                for (_, _, _, name), scenario in zip(items, scenarios)]

    scenarios = build(training)
    shapes = list(dict.fromkeys(scenario.trajectory.shape for scenario in scenarios))
    nominal_paths = [PathEntry(shape, {SHAPE_KEY: shape}) for shape in shapes]
    if any(set(path.overrides) != {SHAPE_KEY} for path in sample_paths):
        nominal_paths = list(sample_paths)  # paths beyond a shape name: the base on each
    nominal = build([(path.overrides, path.name, f'{where}: base on {path.name}', None)
                     for path in nominal_paths])
    bounds, lateral_bounds = _search_bounds(raw, where)
    held_out = build(holdout)
    return ScenarioSet(name, scenarios, held_out,
                       [item[1] for item in training], [item[1] for item in holdout],
                       [item[0] for item in training], [item[0] for item in holdout],
                       preset, base_overrides, where, nominal, bounds,
                       _constraints(raw, where), lateral_bounds,
                       training_paths=names(training, scenarios),
                       holdout_paths=names(holdout, held_out),
                       nominal_paths=[path.name for path in nominal_paths])


@dataclass(frozen=True)
class Aggregate:
    """
    How costs over scenarios become one cost: ``mean``, ``worst`` or ``cvar`` (with alpha).

    ``cvar:ALPHA`` is the mean of the worst ``k = ceil(ALPHA n)`` of the ``n`` scenario costs
    (``ALPHA n`` rounded to 9 decimals first, so ``cvar:0.1`` of 30 scenarios is the worst
    3); ``k >= 1``, so a small ALPHA is ``worst`` and ``cvar:1`` is ``mean``.
    """

    kind: str
    alpha: float = 1.0

    def __call__(self, costs: Any) -> np.ndarray:
        """Return one cost per candidate of ``costs`` (n_candidates, n_scenarios)."""
        costs = np.asarray(costs, dtype=float)
        if costs.ndim != 2 or costs.shape[1] < 1:
            raise ValueError(f'costs must be (n_candidates, n_scenarios >= 1), '
                             f'got shape {costs.shape}')
        if self.kind == 'mean':
            return costs.mean(axis=1)
        if self.kind == 'worst':
            return costs.max(axis=1)
        n = costs.shape[1]
        k = min(n, max(1, math.ceil(round(self.alpha * n, 9))))
        return np.sort(costs, axis=1)[:, n - k:].mean(axis=1)

    def __str__(self) -> str:
        """Return the text ``parse_aggregate`` reads back."""
        return f'cvar:{self.alpha:g}' if self.kind == 'cvar' else self.kind


def parse_aggregate(text: str | Aggregate) -> Aggregate:
    """Read ``mean``, ``worst`` or ``cvar:ALPHA`` (0 < ALPHA <= 1); other text is an error."""
    if isinstance(text, Aggregate):
        return text
    if not isinstance(text, str):
        raise UsageError(f'unknown aggregate {quote(text)} (known: {AGGREGATES})')
    name = text.strip().lower()
    if name in ('mean', 'worst'):
        return Aggregate(name)
    if name.startswith('cvar:'):
        try:
            alpha = float(name[len('cvar:'):])
        except ValueError:
            alpha = math.nan
        if not 0.0 < alpha <= 1.0:  # false for nan
            raise UsageError(f'cvar needs 0 < ALPHA <= 1, got {quote(text)}')
        return Aggregate('cvar', alpha)
    raise UsageError(f'unknown aggregate {quote(text)} (known: {AGGREGATES})')


def aggregate(costs: Any, how: str | Aggregate) -> np.ndarray:
    """
    Fold a (n_candidates, n_scenarios) cost matrix into one cost per candidate.

    ``how`` is ``mean``, ``worst`` (the max) or ``cvar:ALPHA`` (see ``Aggregate``). A
    diverged episode costs ``1e6 (2 - t_diverged / t_end)`` (``metrics.ranking_cost``), at
    least 1e6, while a finite episode costs its MSE (below 10^2 + pi^2 < 110) plus the
    weighted effort terms, if any. Every aggregate keeps a diverged scenario in (the worst
    k of cvar include it: it is the largest cost), so the ranking rule carries over: a
    candidate that diverges on any scenario ranks below every candidate that diverges on
    none (for the mean, while the finite costs stay below 1e6 / n_scenarios, so below 110
    up to 9000 scenarios without effort terms), and among diverging candidates earlier and
    more divergences cost more.
    """
    return parse_aggregate(how)(costs)
