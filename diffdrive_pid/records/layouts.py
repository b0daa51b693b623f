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
The viewer layouts shipped in ``share/diffdrive_pid/layouts/``: where they are, what they show.

``foxglove.json`` (a Foxglove layout: Layouts > Import from file) and ``plotjuggler.xml`` (a
PlotJuggler layout: ``plotjuggler -d RUN.mcap -l plotjuggler.xml``) lay out a recorded run: the
XY path against the reference, the tracking errors, the cross-track error (``cross_track`` of
``/controller/pid/azimuth``), the wheel torques between the limits (``limit`` of the PID state
topics and its negative: Foxglove's ``.@negative``, a PlotJuggler custom function), the PID
terms and the episode's outcome (``/episode/outcome``, the episode client's
``diagnostic_msgs/DiagnosticArray``: Foxglove shows its status, outcome and metrics as text and
plots its code; PlotJuggler plots the code, ``/episode/outcome/episode/code``).

:func:`layout_paths` lists every topic and message field a layout names, in the viewer's own
syntax (Foxglove message paths ``/odom.pose.pose.position.x``, with ``[:]{key=="code"}``
filters; PlotJuggler series names ``/odom/pose/pose/position/x``, and the sources of its custom
functions in place of their names); :func:`check_layout` resolves each against a recording: the
topic must be recorded, each field must exist in its ``ros2msg`` schema, an array must be
indexed within its fixed size or within the first recorded message's length, a filter must
match an element of the first recorded message, and a plotted value must be a number (or, where
the viewer converts it, a string that holds one in the first recorded message: any Foxglove
Plot series, a PlotJuggler DiagnosticArray value). ``sensor_msgs/JointState`` series name an
entry of ``name`` (PlotJuggler plots ``/TOPIC/NAME/position``); ``diagnostic_msgs/DiagnosticArray``
series name a status and a key of its ``values`` (PlotJuggler plots
``/TOPIC/[HARDWARE_ID/]NAME/KEY``, and ``.../level`` and ``.../message``).
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import os
from pathlib import Path
import re
import sys
from typing import Any, Iterator
import xml.etree.ElementTree as ElementTree

from diffdrive_pid.core.errors import UsageError

PACKAGE = 'diffdrive_pid'
LAYOUTS = {'foxglove': 'foxglove.json', 'plotjuggler': 'plotjuggler.xml'}
NUMBERS = frozenset(('bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                     'uint16', 'int32', 'uint32', 'int64', 'uint64'))
STRINGS = frozenset(('string', 'wstring'))
JOINT_STATE = 'sensor_msgs/msg/JointState'
JOINT_FIELDS = ('position', 'velocity', 'effort')
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
FOXGLOVE_MODIFIERS = frozenset(('abs', 'negative', 'sqrt', 'sign', 'rad2deg', 'deg2rad',
                                'derivative', 'round', 'trunc'))
_FILTER = r'\{([A-Za-z][A-Za-z0-9_]*)==("[^"]*"|\'[^\']*\'|[^{}"\']+)\}'
_FIELD = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)((?:\[(?:\d+|:)\])*)((?:' + _FILTER + r')*)$')
_TYPE = re.compile(r'^([A-Za-z0-9_/]+)(?:\[(<=)?(\d*)\])?$')


@dataclass(frozen=True)
class LayoutPath:
    """One thing a layout shows: ``text`` in the viewer's syntax, ``kind`` what it must be."""

    text: str
    kind: str  # 'number' (plotted), 'field' (any field or the whole message), 'topic'


# --- where the layouts are ----------------------------------------------------------------------

def layout_directories() -> list[Path]:
    """Return where the layouts may be: the ament index's share, ``sys.prefix``, the source."""
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory(PACKAGE)) / 'layouts')
    except (ImportError, LookupError, OSError, ValueError):
        pass  # no ament index (no AMENT_PREFIX_PATH), or the package is not in it
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / 'layouts')
    candidates.append(Path(__file__).resolve().parents[2] / 'layouts')  # source, editable
    return candidates


def layout_file(name: str) -> Path:
    """Return the shipped layout ``name`` (``LAYOUTS``); ``UsageError`` if unknown or absent."""
    if name not in LAYOUTS:
        raise UsageError(f'unknown layout {name!r} (shipped: {", ".join(LAYOUTS)})')
    for directory in layout_directories():
        if (directory / LAYOUTS[name]).is_file():
            return directory / LAYOUTS[name]
    raise UsageError(f'cannot find the {name} layout {LAYOUTS[name]} (looked in '
                     f'{", ".join(str(d) for d in layout_directories())})')


def how_to_open(name: str, layout: Path, recording: str | os.PathLike) -> list[str]:
    """Return the lines that say how to view ``recording`` with the layout ``name``."""
    if name == 'foxglove':
        return [f'open {recording} in Foxglove (Open local file), then Layouts > Import from '
                f'file... and choose {layout}']
    return [f'plotjuggler -d {recording} -l {layout}',
            '(in a ROS workspace: ros2 run plotjuggler plotjuggler -d ... -l ...; the layout '
            "plots against the receive time: leave the MCAP loader's header-stamp option off)"]


# --- what a layout shows ------------------------------------------------------------------------

def layout_paths(name: str, path: Path) -> list[LayoutPath]:
    """Return every topic and field the layout file names (see the module docstring)."""
    try:
        text = path.read_text(encoding='utf-8')
        if name == 'foxglove':
            return list(_foxglove_paths(json.loads(text)))
        return list(_plotjuggler_paths(ElementTree.fromstring(text)))
    except (OSError, UnicodeDecodeError, ValueError, ElementTree.ParseError,
            AttributeError, TypeError) as error:
        raise UsageError(f'{path}: not a readable {name} layout ({error})') from None


def _foxglove_paths(layout: dict) -> Iterator[LayoutPath]:
    for panel_id, config in layout['configById'].items():
        panel = panel_id.split('!')[0]
        if panel == 'Plot':
            for series in config['paths']:
                yield LayoutPath(series['value'], 'number')
            if config.get('xAxisPath'):
                yield LayoutPath(config['xAxisPath']['value'], 'number')
        elif panel == 'StateTransitions':
            for series in config['paths']:
                yield LayoutPath(series['value'], 'field')
        elif panel == 'RawMessages':
            yield LayoutPath(config['topicPath'], 'field')
        elif panel == '3D':
            for topic in config.get('topics', {}):
                yield LayoutPath(topic, 'topic')


def plotjuggler_functions(root: ElementTree.Element) -> dict[str, list[str]]:
    """Return each custom function of a PlotJuggler layout: its name -> the series it reads."""
    functions: dict[str, list[str]] = {}
    equations = root.find('customMathEquations')  # <snippets> is a library, not in use
    for snippet in ([] if equations is None else equations.iter('snippet')):
        sources = [snippet.findtext('linked_source', '').strip()]
        extra = snippet.find('additional_sources')
        if extra is not None:
            sources += [(source.text or '').strip() for source in extra]
        functions[snippet.attrib['name']] = sources
    return functions


def _plotjuggler_paths(root: ElementTree.Element) -> Iterator[LayoutPath]:
    functions = plotjuggler_functions(root)
    for curve in root.iter('curve'):
        if curve.get('curve_x') or curve.get('curve_y'):  # an XY curve: its two series
            names = [curve.attrib['curve_x'], curve.attrib['curve_y']]
        else:
            names = [curve.attrib['name']]
        for name in names:  # a custom function's curve: the series it is computed from
            for series in functions.get(name, [name]):
                yield LayoutPath(series, 'number')


# --- resolving them against a recording ---------------------------------------------------------

@dataclass(frozen=True)
class Field:
    """A field of a message definition: its type and array size (None scalar, -1 dynamic)."""

    type_name: str
    array: int | None


def normalize_type(name: str, package: str) -> str:
    """Return a ``.msg`` field type as ``pkg/msg/Type`` (primitives and strings unchanged)."""
    if name in NUMBERS or name in STRINGS:
        return name
    parts = name.split('/')
    if len(parts) == 1:
        return f'std_msgs/msg/{name}' if name == 'Header' else f'{package}/msg/{name}'
    if len(parts) == 2:
        return f'{parts[0]}/msg/{parts[1]}'
    return name


def parse_definition(type_name: str, text: str) -> dict[str, dict[str, Field]]:
    """
    Return each message type of a ``ros2msg`` schema text and its fields, by name.

    The text is the type's ``.msg`` file, then each dependency after a line of ``=`` and a
    ``MSG: pkg/Type`` line (as rosbag2 and ``ros.mcap_ros2`` write it). Constants are skipped.
    """
    types: dict[str, dict[str, Field]] = {}
    current = normalize_type(type_name, type_name.split('/')[0])
    types[current] = {}
    for raw in text.splitlines():
        line = raw.split('#', 1)[0].strip()
        if not line or set(line) == {'='}:
            continue
        if line.startswith('MSG:'):
            name = line[len('MSG:'):].strip()
            current = normalize_type(name, name.split('/')[0])
            types[current] = {}
            continue
        words = line.split()
        if len(words) < 2 or '=' in words[1]:
            continue  # a constant
        match = _TYPE.match(re.sub(r'<=\d+(?=\[|$)', '', words[0]))  # string<=N: a string
        if not match:
            raise ValueError(f'cannot read the field line {raw!r} of {current}')
        base, bounded, size = match.groups()
        array = None if '[' not in words[0] else (-1 if bounded or not size else int(size))
        types[current][words[1]] = Field(normalize_type(base, current.split('/')[0]), array)
    return types


def parse_foxglove_path(text: str) -> tuple[str, list[tuple[str, list, list]]]:
    """
    Split ``/topic.field[:]{key=="a"}.sub.@modifier`` into the topic and its steps.

    Each step is ``(field, indices, filters)``: the indices an int or ``':'``, the filters
    ``(field, value)`` pairs (a quoted value a string, else the literal's text).
    """
    topic, _, rest = text.partition('.')
    parts = _split_outside_filters(rest) if rest else []
    if parts and parts[-1].startswith('@'):
        if parts[-1][1:] not in FOXGLOVE_MODIFIERS:
            raise ValueError(f'{text}: unknown modifier {parts[-1]!r}')
        parts = parts[:-1]
    return topic, [_step(text, part) for part in parts]


def _split_outside_filters(rest: str) -> list[str]:
    """Split a path's fields at the dots that are not inside a ``{...}`` filter."""
    parts, depth, start = [], 0, 0
    for index, character in enumerate(rest):
        depth += {'{': 1, '}': -1}.get(character, 0)
        if character == '.' and depth == 0:
            parts.append(rest[start:index])
            start = index + 1
    return parts + [rest[start:]]


def _step(text: str, part: str) -> tuple[str, list, list]:
    match = _FIELD.match(part)
    if not match:
        raise ValueError(f'{text}: cannot read {part!r}')
    indices = [':' if index == ':' else int(index)
               for index in re.findall(r'\[(\d+|:)\]', match.group(2))]
    filters = [(field, value[1:-1] if value[0] in '"\'' else value)
               for field, value in re.findall(_FILTER, match.group(3))]
    if filters and indices != [':']:
        raise ValueError(f'{text}: a filter follows a slice [:] of an array')
    return match.group(1), indices, filters


class RecordingFields:
    """The topics, schemas and first messages of a recording, to resolve layout paths on."""

    def __init__(self, reader: Any) -> None:
        self.reader = reader
        self.topics = reader.topics
        by_name = {schema.name: schema for schema in reader.schemas.values()}
        self.definitions: dict[str, dict[str, dict[str, Field]]] = {}
        for topic, type_name in self.topics.items():
            schema = by_name.get(type_name)
            if schema is not None and schema.encoding == 'ros2msg':
                self.definitions[topic] = parse_definition(type_name, schema.data.decode())
        self._first: dict[str, Any] = {}

    def first_message(self, topic: str) -> Any:
        """Return the first recorded message of ``topic``, decoded (None: none recorded)."""
        if topic not in self._first:
            self._first[topic] = next((item.message for item in self.reader.messages([topic])),
                                      None)
        return self._first[topic]

    def problem(self, path: LayoutPath, syntax: str) -> str | None:
        """Return why ``path`` (``syntax``: foxglove or plotjuggler) does not resolve, or None."""
        try:
            if syntax == 'foxglove':
                topic, steps = parse_foxglove_path(path.text)
            else:
                topic, steps = self._plotjuggler_steps(path.text)
        except ValueError as error:
            return str(error)
        if topic not in self.topics:
            return f'{path.text}: no topic {topic} in the recording'
        if not self.reader.message_counts.get(topic):
            return f'{path.text}: no messages on {topic}'
        if path.kind == 'topic':
            return None if not steps else f'{path.text}: a topic was expected'
        if topic not in self.definitions:
            return f'{path.text}: {topic} has no ros2msg schema'
        # Foxglove's Plot converts a numeric string; PlotJuggler only a diagnostic value's
        numeric_strings = syntax == 'foxglove' or self.topics[topic] == DIAGNOSTIC_ARRAY
        return self._walk(path, topic, steps, numeric_strings)

    def _plotjuggler_steps(self, text: str) -> tuple[str, list[tuple[str, list, list]]]:
        topics = [t for t in self.topics if text == t or text.startswith(t + '/')]
        if not topics:
            return text, []
        topic = max(topics, key=len)
        rest = text[len(topic) + 1:]
        parts = rest.split('/') if rest else []
        if self.topics[topic] == JOINT_STATE and len(parts) == 2 and parts[1] in JOINT_FIELDS:
            names = list(getattr(self.first_message(topic), 'name', []))
            if parts[0] not in names:
                raise ValueError(f'{text}: {topic} has no joint {parts[0]!r} (names: '
                                 f'{", ".join(names)})')
            return topic, [(parts[1], [names.index(parts[0])], [])]
        if self.topics[topic] == DIAGNOSTIC_ARRAY:
            return topic, self._diagnostic_steps(text, topic, parts)
        return topic, [_step(text, part) for part in parts]

    def _diagnostic_steps(self, text: str, topic: str, parts: list[str]) -> list:
        """Return the steps of PlotJuggler's ``/TOPIC/[HARDWARE_ID/]NAME/KEY`` (its parser's)."""
        statuses = list(getattr(self.first_message(topic), 'status', []))
        shown = []
        for index, status in enumerate(statuses):
            prefix = ([status.hardware_id] if status.hardware_id else []) + [status.name]
            shown.append('/'.join(prefix))
            if parts[:-1] != prefix or len(parts) != len(prefix) + 1:
                continue
            key = parts[-1]
            if key in ('level', 'message'):
                return [('status', [index], []), (key, [], [])]
            if key not in [pair.key for pair in status.values]:
                raise ValueError(f'{text}: the status {shown[-1]!r} of {topic} has no value '
                                 f'{key!r}')
            return [('status', [index], []), ('values', [':'], [('key', key)]),
                    ('value', [], [])]
        raise ValueError(f'{text}: {topic} has no status {"/".join(parts[:-1])!r} in its first '
                         f'message (statuses: {", ".join(shown)})')

    def _walk(self, path: LayoutPath, topic: str, steps: list,
              numeric_strings: bool) -> str | None:
        types = self.definitions[topic]
        current = normalize_type(self.topics[topic], '')
        value = self.first_message(topic)
        for name, indices, filters in steps:
            fields = types.get(current)
            if fields is None:
                return f'{path.text}: no definition of {current} in the schema'
            if name not in fields:
                return f'{path.text}: {current} has no field {name!r}'
            field = fields[name]
            value = getattr(value, name, None)
            if field.array is None and indices:
                return f'{path.text}: {name} is not an array'
            if field.array is not None and len(indices) != 1:
                return f'{path.text}: {name} is an array: it needs one index'
            if filters:
                problem, value = self._filter(path, name, field, types, value, filters)
                if problem:
                    return problem
            elif indices:
                index = indices[0]
                size = len(value) if value is not None else field.array
                if index == ':':
                    index = 0  # a slice: its first element stands for all
                if field.array is not None and field.array >= 0 and index >= field.array:
                    return f'{path.text}: index {index} beyond {name}[{field.array}]'
                if size is not None and size >= 0 and index >= size:
                    return (f'{path.text}: index {index} beyond {name}, which holds {size} in '
                            f'the first {topic} message')
                value = value[index] if value is not None and size else None
            current = field.type_name
        if path.kind == 'number' and current not in NUMBERS:
            if current in STRINGS and numeric_strings:
                try:
                    float(value)
                    return None
                except (TypeError, ValueError):
                    return (f'{path.text}: {value!r} in the first {topic} message, not a '
                            'number to plot')
            return f'{path.text}: a {current}, not a number to plot'
        return None

    def _filter(self, path: LayoutPath, name: str, field: Field, types: dict, value: Any,
                filters: list) -> tuple[str | None, Any]:
        """Return ``(problem, the first element of value that passes the filters)``."""
        element_fields = types.get(field.type_name, {})
        for key, _ in filters:
            if key not in element_fields:
                return f'{path.text}: {field.type_name} has no field {key!r} to filter on', None
        matches = [item for item in (value if value is not None else [])
                   if all(str(getattr(item, key, None)) == wanted for key, wanted in filters)]
        if not matches:
            return (f'{path.text}: no element of {name} passes '
                    f'{"".join(f"{{{k}=={v!r}}}" for k, v in filters)} in the first message'
                    ), None
        return None, matches[0]


def check_layout(name: str, path: Path, reader: Any) -> list[str]:
    """Return one line per topic or field the layout shows that the recording cannot give."""
    fields = RecordingFields(reader)
    problems = []
    for item in layout_paths(name, path):
        problem = fields.problem(item, name)
        if problem and problem not in problems:
            problems.append(problem)
    return problems
