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

r"""
The node graph for ROS 2 installs: ``simulator``, ``controller`` and ``trajectory``.

    ros2 launch diffdrive_pid graph.launch.py namespace:=/robot1 \
        params_file:=runs/<run>/gains.yaml simulator:=mujoco_simulator

(each argument optional). ``namespace`` puts the three nodes in one namespace (launch_ros
passes ``-r __ns:=``; each executable then moves its ``/clock`` to ``<ns>/clock`` itself,
``node_support``); ``params_file`` is a parameter file for all three (the tuner's
``gains.yaml`` sets the controller through its ``/**`` section; the default,
``config/graph.yaml``, sets nothing); ``simulator`` picks the plant's executable.
Then ``ros2 run diffdrive_pid episode --gains-file ...`` (with ``--ros-args -r __ns:=...``)
runs an episode on it. Needs ``launch_ros`` (a ROS 2 install; it is not on PyPI).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'diffdrive_pid'
NODES = ('simulator', 'controller', 'trajectory')


def generate_launch_description() -> LaunchDescription:
    """Return the three nodes, with the namespace, parameter file and simulator arguments."""
    default_params = os.path.join(get_package_share_directory(PACKAGE), 'config', 'graph.yaml')
    arguments = [
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the three nodes (e.g. /robot1)'),
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='parameter file for the three nodes'),
        DeclareLaunchArgument('simulator', default_value='simulator',
                              description='the plant: simulator or mujoco_simulator'),
    ]
    nodes = [Node(package=PACKAGE,
                  executable=LaunchConfiguration('simulator') if name == 'simulator' else name,
                  name=name, namespace=LaunchConfiguration('namespace'),
                  parameters=[LaunchConfiguration('params_file')], output='screen')
             for name in NODES]
    return LaunchDescription(arguments + nodes)
