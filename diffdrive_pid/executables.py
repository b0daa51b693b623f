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
The package's executables: ``name -> module:function``.

``setup.py`` installs each as a script under ``lib/diffdrive_pid`` (what ``ros2 run`` runs);
``python -m diffdrive_pid <name>`` runs the same function. This file holds only the table.
"""

EXECUTABLES = {
    'evaluate': 'diffdrive_pid.cli.evaluate:main',
    'tuner': 'diffdrive_pid.cli.tuner:main',
    'recorder': 'diffdrive_pid.records.recorder:main',
    'replay': 'diffdrive_pid.records.replay:main',
    'reproduce': 'diffdrive_pid.cli.reproduce:main',
    'simulator': 'diffdrive_pid.nodes.simulator:main',
    'mujoco_simulator': 'diffdrive_pid.nodes.mujoco_simulator:main',
    'validate': 'diffdrive_pid.cli.validate:main',
    'controller': 'diffdrive_pid.nodes.controller:main',
    'trajectory': 'diffdrive_pid.nodes.trajectory:main',
    'episode': 'diffdrive_pid.cli.episode:main',
}
