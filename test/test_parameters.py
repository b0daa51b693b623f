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

"""Each node parameter has its own descriptor: name, description, fixed type, range, read-only."""

import math
import re
import time

from diffdrive_pid.core.references import REFERENCES
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.ros.controller import GAIN_PARAMETERS
from diffdrive_pid.ros.graph import InProcessGraph
from diffdrive_pid.ros.tuner import TunerNode
import pytest
from rcl_interfaces.msg import ParameterType
import rclpy
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient


@pytest.fixture(scope='module')
def graph():
    rclpy.init()
    with InProcessGraph(load_scenario(), quiet=True, namespace='/describe') as graph:
        yield graph
    rclpy.shutdown()


def answer(graph, future, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not future.done():
        assert time.monotonic() < deadline, 'no answer from the parameter service'
        graph.spin_once(0.05)
    return future.result()


def client(graph, name):
    node = graph.client().node
    parameters = AsyncParameterClient(node, f'/describe/{name}')
    deadline = time.monotonic() + 10
    while not parameters.services_are_ready():
        assert time.monotonic() < deadline
        graph.spin_once(0.05)
    return parameters


@pytest.mark.parametrize('name', ['simulator', 'controller', 'trajectory'])
def test_every_parameter_describes_itself(graph, name):
    parameters = client(graph, name)
    names = [n for n in answer(graph, parameters.list_parameters()).result.names
             if n != 'use_sim_time']
    descriptors = answer(graph, parameters.describe_parameters(names)).descriptors
    assert [d.name for d in descriptors] == names  # not one object shared by all
    for descriptor in descriptors:
        assert descriptor.description, descriptor.name
        assert not descriptor.dynamic_typing, descriptor.name
        assert descriptor.type != ParameterType.PARAMETER_NOT_SET, descriptor.name
    if name == 'controller':
        by_name = {d.name: d for d in descriptors}
        for gain in GAIN_PARAMETERS:
            descriptor = by_name[gain]
            assert descriptor.type == ParameterType.PARAMETER_DOUBLE
            assert descriptor.floating_point_range[0].from_value == 0.0
            assert math.isinf(descriptor.floating_point_range[0].to_value)
            assert gain.split('.')[0] in descriptor.description
        assert 'derivative' in by_name['velocity.kd'].description
        assert 'proportional' in by_name['azimuth.kp'].description
        assert by_name['antiwindup_strategy'].additional_constraints.startswith('one of none')
    if name == 'simulator':
        by_name = {d.name: d for d in descriptors}
        assert by_name['sensing.seed'].integer_range[0].to_value == 2 ** 63 - 1
        assert 'lockstep' in by_name['mode'].additional_constraints
    # every node that declares trajectory.shape lists the registered shapes, from the schema
    shape = {d.name: d for d in descriptors}['trajectory.shape']
    assert shape.additional_constraints == f'one of {", ".join(sorted(REFERENCES))}'
    assert {'circle', 'sine', 'lemniscate', 'square', 'waypoints', 'path'} <= set(REFERENCES)


def test_a_gain_keeps_its_type(graph):
    parameters = client(graph, 'controller')
    for value, successful in ((120, False), ('7', False), (-1.0, False), (120.0, True)):
        result = answer(graph, parameters.set_parameters(
            [Parameter('velocity.kp', value=value)])).results[0]
        assert result.successful == successful, (value, result.reason)
    assert graph.controller.get_parameter('velocity.kp').value == 120.0
    assert graph.controller.pair.gains[0] == 120.0


def test_the_tuner_options_are_read_only():
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = TunerNode({'seed': 3, 'algo': 'abc'}, context=context)
        result = node.set_parameters([Parameter('seed', value=4)])[0]
        assert not result.successful
        assert node.get_parameter('seed').value == 3
        assert node.describe_parameter('seed').read_only
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def flat_parameters(tree: dict, prefix: str = '') -> dict:
    """Return a parameter file's nested ``ros__parameters`` as ``{'velocity.kp': 50.0, ...}``."""
    flat = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            flat.update(flat_parameters(value, f'{prefix}{key}.'))
        else:
            flat[f'{prefix}{key}'] = value
    return flat


def files_claiming_defaults() -> dict:
    """Return ``{config file: node}`` of each ``config/*.yaml`` saying it is a node's defaults."""
    from diffdrive_pid.core.scenario import config_dir
    claims = {}
    for path in sorted(config_dir().glob('*.yaml')):
        first = path.read_text(encoding='utf-8').splitlines()[0]
        match = re.match(r"# The (\w+) node's default parameters", first)
        if match:
            claims[path] = match.group(1)
    return claims


def test_a_parameter_file_that_claims_the_node_defaults_holds_them(graph):
    """
    Each such file (config/controller.yaml) equals what the node declares without it.

    A new node, as its executable makes it with no options (the default preset's scenario),
    asked through its parameter service.
    """
    from diffdrive_pid.core.scenario import read_yaml
    from diffdrive_pid.ros.controller import ControllerNode
    from diffdrive_pid.ros.simulator import SimulatorNode
    from diffdrive_pid.ros.trajectory import TrajectoryNode
    nodes = {'controller': ControllerNode, 'simulator': SimulatorNode,
             'trajectory': TrajectoryNode}
    claims = files_claiming_defaults()
    assert [path.name for path in claims] == ['controller.yaml']
    for path, name in claims.items():
        expected = flat_parameters(read_yaml(path)['/**']['ros__parameters'])
        assert {'velocity.kp', 'azimuth.kd', 'distance_error'} <= set(expected), path
        node = nodes[name](load_scenario(), namespace='/bare')
        graph.add_node(node)
        try:
            parameters = AsyncParameterClient(graph.client().node, f'/bare/{name}')
            deadline = time.monotonic() + 10
            while not parameters.services_are_ready():
                assert time.monotonic() < deadline
                graph.spin_once(0.05)
            values = answer(graph, parameters.get_parameters(list(expected))).values
        finally:
            graph.executor.remove_node(node)
            node.destroy_node()
        declared = {key: parameter_value_to_python(value)
                    for key, value in zip(expected, values)}
        assert declared == expected, path
        assert all(type(declared[key]) is type(value) for key, value in expected.items()), path
