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
The scenario's schema: what each key means, its unit, its range or choices, who uses it.

Every field of a scenario section (``core.parameters``, ``core.references.TrajectoryParams``)
is made by ``setting(default, description, ...)``, which keeps a ``Setting`` in the field's
``metadata``; each section field of ``core.scenario.Scenario`` is made by ``section(type,
nodes)``, which names the nodes that declare its keys as ROS parameters. ``entries(Scenario)``
lists them all, in the order of the YAML file, as ``Entry`` rows. From them come:

- the value checks of ``core.scenario`` (type, choices while a file is read, ``Setting.problem``
  for the ranges in ``validated``; the checks across keys are written there by hand);
- the ROS parameter descriptors (``ros.node_support.parameter_descriptor``: ``Setting.text`` is
  the description, a closed lower bound the range, the choices (a registry's names when the
  descriptor is made) the constraints);
- the parameter table of ``docs/node_graph.md`` (``parameter_table``, rewritten by
  ``python -m diffdrive_pid.cli.parameter_table``; a test compares the two).

This module imports neither numba nor rclpy, so a scenario is read without either.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Iterator, Mapping

SETTING = 'diffdrive_pid.setting'  # the metadata key of a section field's Setting
SECTION = 'diffdrive_pid.section'  # the metadata key of a Scenario field's Section
TABLE_BEGIN = ('<!-- The scenario parameter table, generated from core/schema.py: edit the '
               'schema, then run python -m diffdrive_pid.cli.parameter_table -->')
TABLE_END = '<!-- end of the generated scenario parameter table -->'
ROS_TYPES = {'float': 'double', 'int': 'integer', 'bool': 'bool', 'str': 'string'}


@dataclass(frozen=True)
class Setting:
    """
    What one scenario key is: its meaning, unit, range or choices.

    ``description`` and ``unit`` give the one-line ``text`` ``description [unit]note``;
    ``note`` is the rest of that line (what 0 or '' means, a bound the core checks across keys).
    The value must be ``>= low`` (``> low`` when ``low_open``), ``< below``, ``<= high``, and
    one of ``choices``: a tuple of names, or a registry (a mapping, open to names registered
    later: a ROS descriptor lists the names registered when it is made). ``null``, if given,
    says what a ``null`` in a file means (else ``null`` is refused). ``nodes`` is for a key
    outside any section (``initial_state``).
    """

    description: str
    unit: str = ''
    note: str = ''
    low: float | None = None
    low_open: bool = False
    below: int | None = None
    high: float | None = None
    choices: tuple[str, ...] | Mapping[str, Any] = ()
    null: str = ''
    nodes: tuple[str, ...] = ()

    @property
    def optional(self) -> bool:
        """Tell whether ``null`` is allowed."""
        return bool(self.null)

    @property
    def text(self) -> str:
        """Return the one-line description: ``description [unit]note``."""
        unit = f' [{self.unit}]' if self.unit else ''
        return f'{self.description}{unit}{self.note}'

    @property
    def names(self) -> tuple[str, ...]:
        """Return the allowed values (a registry's names sorted), or ``()`` for any."""
        if isinstance(self.choices, Mapping):
            return tuple(sorted(self.choices))
        return tuple(self.choices)

    def problem(self, value: Any) -> str | None:
        """Return what is wrong with a number's range (``must be > 0``), or ``None``."""
        if self.low is not None:
            if self.low_open and not value > self.low:
                return f'must be > {self.low}'
            if not self.low_open and not value >= self.low:
                return f'must be >= {self.low}'
        if self.below is not None and not value < self.below:
            return f'must be < {bound_text(self.below)}'
        if self.high is not None and not value <= self.high:
            return f'must be <= {self.high}'
        return None

    def values_text(self) -> str:
        """Return the range or the choices for the docs: ``> 0``, ``one of a, b``, ``''``."""
        parts = []
        if self.low is not None:
            parts.append(f'{">" if self.low_open else ">="} {self.low}')
        if self.below is not None:
            parts.append(f'< {bound_text(self.below)}')
        if self.high is not None:
            parts.append(f'<= {self.high}')
        if isinstance(self.choices, Mapping):
            parts.append(f'one registered: {", ".join(self.names)}')
        elif self.names:
            parts.append(f'one of {", ".join(self.names)}')
        if self.null:
            parts.append(f'or null: {self.null}')
        return ', '.join(parts)


@dataclass(frozen=True)
class Section:
    """
    A scenario section: the nodes that declare its keys as ROS parameters.

    With ``prefixed`` False the parameters are the bare keys (the controller's
    ``torque_limit``), else ``section.key`` (``robot.R``).
    """

    nodes: tuple[str, ...]
    prefixed: bool = True


@dataclass(frozen=True)
class Entry:
    """One scenario key with its setting: ``key`` as in the YAML file (``robot.R``)."""

    key: str
    kind: str  # 'float', 'int', 'bool' or 'str', from the field's annotation
    setting: Setting
    nodes: tuple[str, ...]
    parameter: str  # the ROS parameter's name (``robot.R``, ``torque_limit``)


def setting(default: Any, description: str, **options: Any) -> Any:
    """Return a dataclass field with ``default`` and its ``Setting`` (the keyword options)."""
    return field(default=default, metadata={SETTING: Setting(description, **options)})


def section(section_type: type, nodes: tuple[str, ...], prefixed: bool = True) -> Any:
    """Return a ``Scenario`` field that holds a section, by default ``section_type()``."""
    return field(default_factory=section_type, metadata={SECTION: Section(nodes, prefixed)})


def kind_of(annotation: Any) -> str:
    """Return ``'float'``, ``'int'``, ``'bool'`` or ``'str'`` of a field's annotation."""
    name = annotation if isinstance(annotation, str) else annotation.__name__
    name = name.replace(' | None', '').strip()
    if name not in ROS_TYPES:
        raise TypeError(f'a scenario setting must be a float, int, bool or str, not {name}')
    return name


def entries(scenario_type: type) -> Iterator[Entry]:
    """Yield every key of ``scenario_type`` (a dataclass of sections and settings) in order."""
    for outer in fields(scenario_type):
        if SECTION in outer.metadata:
            section_type, where = outer.default_factory, outer.metadata[SECTION]
            for inner in fields(section_type):
                key = f'{outer.name}.{inner.name}'
                yield Entry(key, kind_of(inner.type), inner.metadata[SETTING], where.nodes,
                            key if where.prefixed else inner.name)
        else:
            found = outer.metadata[SETTING]
            yield Entry(outer.name, kind_of(outer.type), found, found.nodes, outer.name)


def bound_text(value: Any) -> str:
    """Return a bound as written in a message: a large power of two as ``2^n``."""
    if isinstance(value, int) and value >= 2 ** 16 and value & (value - 1) == 0:
        return f'2^{value.bit_length() - 1}'
    return f'{value}'


def value_text(value: Any) -> str:
    """Return a default value as YAML writes it (``null``, ``true``, ``0.05``, ``circle``)."""
    if value is None:
        return 'null'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if value == '':
        return "''"
    return f'{value}'


def parameter_table(scenario: Any) -> str:
    """
    Return the Markdown table of every scenario key, its defaults taken from ``scenario``.

    Columns: the key (and its node parameter's name where that differs), the nodes that
    declare it as a ROS parameter, its ROS type, the default, the unit, the range or choices,
    the meaning.
    """
    lines = ['| key | nodes | type | default | unit | values | meaning |',
             '|---|---|---|---|---|---|---|']
    for entry in entries(type(scenario)):
        value: Any = scenario
        for part in entry.key.split('.'):
            value = getattr(value, part)
        key = f'`{entry.key}`'
        if entry.nodes and entry.parameter != entry.key:
            key += f' (parameter `{entry.parameter}`)'
        cells = (key, ', '.join(entry.nodes) or '-',
                 ROS_TYPES[entry.kind], f'`{value_text(value)}`', entry.setting.unit,
                 entry.setting.values_text(),
                 entry.setting.description + entry.setting.note)
        lines.append('| ' + ' | '.join(cell.replace('|', '\\|') for cell in cells) + ' |')
    return '\n'.join(lines) + '\n'


def with_table(text: str, table: str) -> str:
    """Return ``text`` with the part between ``TABLE_BEGIN`` and ``TABLE_END`` set to ``table``."""
    begin, end = text.find(TABLE_BEGIN), text.find(TABLE_END)
    if begin < 0 or end < begin:
        raise ValueError('no generated parameter table (its begin and end markers) in the text')
    return text[:begin] + TABLE_BEGIN + '\n' + table + text[end:]


def table_in(text: str) -> str:
    """Return the generated table of ``text``: what lies between its markers."""
    begin, end = text.find(TABLE_BEGIN), text.find(TABLE_END)
    if begin < 0 or end < begin:
        raise ValueError('no generated parameter table (its begin and end markers) in the text')
    return text[begin + len(TABLE_BEGIN) + 1:end]
