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
``mujoco_simulator``: the ``simulator`` node with MuJoCo as its plant, a drop-in for it.

    mujoco_simulator [--preset NAME] [--config FILE] [--trajectory SHAPE]
                     [--mode lockstep|realtime] [--no-autostart] [--ros-args ...]

The same node name (``simulator``), topics, services, modes, episode end, reset and sensing
as ``simulator``; each control step is ``h / plant.timestep`` MuJoCo steps of the robot's MJCF
(``plant.mjcf``, or the one generated from ``robot.*``: ``diffdrive_pid.physics``). Besides
the simulator's parameters it has the ``plant.*`` ones.
"""

from __future__ import annotations

from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.physics.mujoco_plant import MujocoModel, MujocoPlant
from diffdrive_pid.ros.node_support import SIMULATOR_SECTIONS
from diffdrive_pid.ros.simulator import SimulatorNode


class MujocoSimulatorNode(SimulatorNode):
    """``SimulatorNode`` over ``MujocoPlant``; the compiled model is kept while it applies."""

    SECTIONS = SIMULATOR_SECTIONS + ('plant',)

    def make_plant(self, scenario: Scenario) -> MujocoPlant:
        """Return a MuJoCo plant of ``scenario`` (compiled again only if the robot changed)."""
        key = (scenario.robot, scenario.plant, scenario.sampling)
        if getattr(self, '_model_key', None) != key:
            self._model = MujocoModel(scenario)
            self._model_key = key
        return MujocoPlant(self._model)

    def check_plant(self, scenario: Scenario) -> None:
        """Raise ``UsageError`` if MuJoCo cannot build ``scenario``'s plant."""
        MujocoModel(scenario)
