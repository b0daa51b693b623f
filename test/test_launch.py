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

"""``launch/graph.launch.py``: read as source everywhere, built where ``launch_ros`` is."""

import ast
from glob import glob
import importlib.util
from pathlib import Path

from diffdrive_pid.executables import EXECUTABLES
import pytest
import rclpy
import yaml

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / 'launch' / 'graph.launch.py'
ARGUMENTS = {'namespace', 'params_file', 'simulator'}


def declared_arguments(tree: ast.Module) -> set[str]:
    """Return the names given to ``DeclareLaunchArgument`` calls."""
    return {node.args[0].value for node in ast.walk(tree) if isinstance(node, ast.Call)
            and getattr(node.func, 'id', '') == 'DeclareLaunchArgument'}


def test_the_launch_file_names_our_executables_and_is_installed():
    tree = ast.parse(LAUNCH_FILE.read_text())
    constants = {target.id: ast.literal_eval(node.value) for node in tree.body
                 if isinstance(node, ast.Assign) for target in node.targets}
    assert constants['PACKAGE'] == 'diffdrive_pid'
    assert constants['NODES'] == ('simulator', 'controller', 'trajectory')
    assert set(constants['NODES']) | {'mujoco_simulator'} <= set(EXECUTABLES)
    assert declared_arguments(tree) == ARGUMENTS
    setup = (ROOT / 'setup.py').read_text()
    assert "glob('launch/*.launch.py')" in setup and "(f'share/{package_name}/launch'" in setup
    assert [Path(p).name for p in glob(str(ROOT / 'launch' / '*.launch.py'))] == [
        'graph.launch.py']


def test_the_default_parameter_file_sets_nothing_and_rcl_accepts_it():
    path = ROOT / 'config' / 'graph.yaml'
    assert yaml.safe_load(path.read_text()) == {'/**': {'ros__parameters': {}}}
    context = rclpy.Context()  # rcl parses --params-file at init: a bad file raises here
    rclpy.init(args=['graph', '--ros-args', '--params-file', str(path)], context=context)
    rclpy.shutdown(context=context)


@pytest.mark.skipif(importlib.util.find_spec('launch_ros') is None,
                    reason='launch_ros is not importable (it is not on PyPI; a ROS 2 install '
                           'has it)')
def test_the_launch_description_has_the_three_nodes():  # pragma: no cover (ROS installs)
    from launch.actions import DeclareLaunchArgument
    from launch_ros.actions import Node
    spec = importlib.util.spec_from_file_location('graph_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    entities = module.generate_launch_description().entities
    assert {e.name for e in entities if isinstance(e, DeclareLaunchArgument)} == ARGUMENTS
    assert len([e for e in entities if isinstance(e, Node)]) == 3
