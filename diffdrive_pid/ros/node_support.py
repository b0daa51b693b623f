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
What the three graph nodes share: scenario parameters, the executor, the ``main`` loop.

A node's scenario is a set of ROS parameters named after the scenario YAML (``robot.R``,
``trajectory.shape``, ``sampling.dt``, ``sensing.delay_samples``, ``initial_state``; the
``controller`` section's keys without the prefix: ``distance_error``, ``torque_limit``,
``antiwindup_strategy``, ``tracking_time_constant``, ``derivative_filter_time_constant``,
``lateral_gain``, ``delay_compensation``);
``robot.I = 0.0`` means "computed from the parts". Each has a descriptor of its own with its
meaning, unit, fixed type, range and choices (``trajectory.shape``: the shapes registered when
the node starts), made from the scenario's schema (``core.schema``; ``parameter_descriptor``,
``describe``). The command line (``--preset``, ``--config``, ``--trajectory``) gives their
defaults, ``--ros-args -p`` overrides them, and a change at run time is validated as a whole
scenario by the core.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any, Iterable, Sequence

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.scenario import quote, Scenario, scenario_from_dict
from diffdrive_pid.core.schema import entries, Entry
from diffdrive_pid.tuning.stop import StopSignals
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
import rclpy
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter

SIMULATOR_SECTIONS = ('robot', 'trajectory', 'sampling', 'sensing', 'initial_state',
                      'initial_offset')
TRAJECTORY_SECTIONS = ('trajectory', 'sampling')
# the controller: trajectory for the check that t_end/dt is whole, sensing for delay_samples
# (delay_compensation; the noise keys it declares and ignores)
CONTROLLER_SECTIONS = ('controller', 'trajectory', 'sampling', 'sensing')
EXECUTOR_ENV = 'DIFFDRIVE_PID_EXECUTOR'  # 'events' (default) or 'single'
FOREVER = float('inf')
# A range for rclpy (inclusive), only where it is exactly the core's check (a closed lower
# bound of the schema, ``core.schema.Setting``); values the core wants > 0 say so in their
# description and have none. An integer range needs a top: ROS_INTEGER_TOP where the core
# sets none.
NON_NEGATIVE = (0.0, FOREVER)
ROS_INTEGER_TOP = 2 ** 31
# the scenario's parameters: ROS name -> its schema entry (``core.schema.Entry``)
SCENARIO_SCHEMA = {entry.parameter: entry for entry in entries(Scenario) if entry.nodes}


def describe(name: str, value: Any, description: str, limits: tuple | None = None,
             choices: Sequence[str] | None = None,
             read_only: bool = False) -> ParameterDescriptor:
    """
    Return a new descriptor of one parameter: its own name, meaning, fixed type and range.

    The type is the default ``value``'s (no dynamic typing: ``ros2 param set`` of an integer
    on a double is refused by rclpy); ``limits`` become an integer or floating-point range
    (inclusive), ``choices`` and the range are also spelled out in ``additional_constraints``.
    """
    descriptor = ParameterDescriptor(name=name, description=description,
                                     type=Parameter.Type.from_parameter_value(value).value,
                                     read_only=read_only)
    constraints = []
    if choices:
        constraints.append(f'one of {", ".join(choices)}')
    if limits is not None:
        low, high = limits
        if isinstance(value, int) and not isinstance(value, bool):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                     step=0)]
            constraints.append(f'an integer from {low} to {high}')
        else:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(low), to_value=float(high), step=0.0)]
            constraints.append(f'>= {low:g}' if high == FOREVER else f'{low:g} to {high:g}')
    descriptor.additional_constraints = '; '.join(constraints)
    return descriptor


def scenario_parameters(scenario: Scenario, sections: Iterable[str]) -> dict[str, Any]:
    """Return ``{parameter name: value}`` of the given scenario sections."""
    data = scenario.to_dict()
    values: dict[str, Any] = {}
    for section in sections:
        if section == 'initial_state':
            values['initial_state'] = data['initial_state']
        elif section == 'controller':
            values.update(data['controller'])
        else:
            for key, value in data[section].items():
                values[f'{section}.{key}'] = value
    if 'robot' in sections:
        values['robot.I'] = float(data['robot'].get('I') or 0.0)
    return values


def declare(node, name: str, value: Any, descriptor: ParameterDescriptor) -> Any:
    """
    Declare one parameter; a ``--ros-args`` value of the wrong type or range is a ``UsageError``.

    The message is the package's (``velocity.kp must be >= 0, got -3.0``), not rclpy's.
    """
    try:
        return node.declare_parameter(name, value, descriptor)
    except ParameterException as error:
        given = getattr(getattr(node, '_parameter_overrides', {}).get(name), 'value', None)
        if isinstance(error, InvalidParameterTypeException):
            expected = Parameter.Type(descriptor.type).name.lower().replace('_', ' ')
            article = 'an' if expected[0] in 'aeiou' else 'a'
            problem = f'must be {article} {expected}, got {quote(given)}'
            if expected == 'double' and isinstance(given, int):
                problem += f' (an integer: write {given}.0)'
        elif isinstance(error, InvalidParameterValueException) and \
                descriptor.additional_constraints:
            problem = f'must be {descriptor.additional_constraints}, got {quote(given)}'
        else:
            raise UsageError(f'{node.get_name()}: {error}') from None
        raise UsageError(f'{node.get_name()}: {name} {problem}') from None


def schema_limits(entry: Entry) -> tuple | None:
    """Return rclpy's inclusive range of a scenario parameter, where it is the core's check."""
    found = entry.setting
    if found.low is None or found.low_open:
        return None
    if entry.kind == 'int':
        return (found.low, ROS_INTEGER_TOP if found.below is None else found.below - 1)
    return (float(found.low), FOREVER if found.high is None else float(found.high))


def parameter_descriptor(name: str, value: Any) -> ParameterDescriptor:
    """Return the descriptor of a scenario parameter (from its schema), a new one each call."""
    entry = SCENARIO_SCHEMA.get(name)
    if entry is None:
        return describe(name, value, 'scenario value (see config/presets/default.yaml)')
    return describe(name, value, entry.setting.text, schema_limits(entry), entry.setting.names)


def scenario_with_parameters(base: Scenario, values: dict[str, Any]) -> Scenario:
    """Return ``base`` with parameter values applied; a bad value raises ``UsageError``."""
    data = base.to_dict()
    for name, value in values.items():
        if name == 'initial_state':
            data['initial_state'] = value
        elif name in data['controller']:
            data['controller'][name] = value
        elif name == 'robot.I':
            data['robot']['I'] = None if value == 0 else value
        else:
            section, _, key = name.partition('.')
            data[section][key] = value
    return scenario_from_dict(data)


class ScenarioParameters:
    """
    A node's scenario as ROS parameters.

    ``check(parameters)`` validates the scenario those parameter changes would give (the
    node calls it from its on-set callback); ``commit()`` (from the post-set callback)
    makes it current. ``scenario`` is the current one.
    """

    def __init__(self, node, scenario: Scenario, sections: Sequence[str]) -> None:
        self.node = node
        defaults = scenario_parameters(scenario, sections)
        self.names = tuple(defaults)
        for name, value in defaults.items():
            declare(node, name, value, parameter_descriptor(name, value))
        current = {name: node.get_parameter(name).value for name in self.names}
        self.scenario = scenario_with_parameters(scenario, current)
        self._pending: Scenario | None = None

    def check(self, parameters) -> SetParametersResult | None:
        """Validate the changes among ``parameters``; ``None`` if none is a scenario value."""
        changes = {p.name: p.value for p in parameters if p.name in self.names}
        if not changes:
            return None
        try:
            self._pending = scenario_with_parameters(self.scenario, changes)
        except UsageError as error:
            self._pending = None
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    @property
    def pending(self) -> Scenario | None:
        """Return the scenario that the last successful ``check`` would make current."""
        return self._pending

    def commit(self, parameters) -> bool:
        """Make the checked scenario current; returns True if it changed."""
        if self._pending is None or not any(p.name in self.names for p in parameters):
            return False
        self.scenario, self._pending = self._pending, None
        return True


class CountedLines:
    """
    Lines let through at most once per ``period`` s; the ones held back are counted.

    ``take(text)`` returns the line to log now (saying how many like it were held back since
    the last one) or ``None``; ``flush()`` the count still held, for the node's end. The caller
    logs what it returns at its own call site (rclpy refuses one call site at two
    severities). How a tuning session's thousands of diverged episodes reach ``/rosout`` as a
    line per period, not a line each.
    """

    def __init__(self, period: float) -> None:
        self.period = float(period)
        self.last = -math.inf
        self.held = 0
        self.latest = ''

    def take(self, text: str) -> str | None:
        """Return ``text`` (with the count held back) if a period has passed, else ``None``."""
        now = time.monotonic()
        if now - self.last < self.period:
            self.held += 1
            self.latest = text
            return None
        if self.held:
            text += f' ({self.held} more like it in the last {now - self.last:.0f} s)'
        self.last, self.held = now, 0
        return text

    def flush(self) -> str | None:
        """Return the line that reports what is still held back, or ``None``."""
        if not self.held:
            return None
        text = f'{self.held} more like it; the last: {self.latest}'
        self.held = 0
        return text


def make_executor(context=None):
    """
    Return the fastest dependable executor: the events executor, else the single-threaded one.

    The events executor must be driven by ``spin_once`` only (its ``spin()`` delivers nothing
    here). ``DIFFDRIVE_PID_EXECUTOR=single`` forces the single-threaded executor.
    """
    if os.environ.get(EXECUTOR_ENV, 'events') != 'single':
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor(context=context)
        except (ImportError, AttributeError, RuntimeError):
            pass
    return SingleThreadedExecutor(context=context)


def spin_until_shutdown(executor, stop: StopSignals, context=None) -> None:
    """Drive ``executor`` with ``spin_once`` until the context shuts down or a stop signal."""
    try:
        while rclpy.ok(context=context) and not stop.requested:
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass


def namespace_clock_remap(ros: Sequence[str]) -> list[str]:
    """
    Return ``ros`` with ``/clock`` moved under the namespace it gives (``-r __ns:=/robot1``).

    ``/clock`` is absolute, so two namespaced graphs would otherwise share it (each trajectory
    node answering both simulators' ticks); under a namespace the graph's clock is
    ``<namespace>/clock``, as ``InProcessGraph`` does. A remap of ``/clock`` given by the
    user wins. Without a namespace ``ros`` is returned as it is.
    """
    ros = list(ros)
    namespace = ''
    for index, token in enumerate(ros[:-1]):
        if token in ('-r', '--remap'):
            rule = ros[index + 1]
            if ':__ns:=' in rule:  # node-specific: simulator:__ns:=/robot1
                rule = rule.split(':', 1)[1]
            if rule.startswith('__ns:='):
                namespace = rule[len('__ns:='):].rstrip('/')
            elif rule.split(':=')[0] in ('/clock', 'clock'):
                return ros
    if not namespace:
        return ros
    return ros + ['--ros-args', '-r', f'/clock:={namespace}/clock']
