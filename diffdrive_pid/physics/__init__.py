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
An independent physics plant: the robot in MuJoCo (``mujoco`` from PyPI).

``mjcf`` writes the robot's MJCF from ``robot.*``; ``mujoco_plant`` loads it (or the user's
``plant.mjcf``) and steps it as a ``core.plant.Plant``. Nothing in ``diffdrive_pid.core``
imports this package: the core stays numpy.
"""

from __future__ import annotations

import os

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.extras import import_extra
from diffdrive_pid.core.scenario import quote, Scenario

PLANTS = ('model', 'mujoco')


def check_plant(name: str) -> str:
    """Return ``name`` if it is a plant (``model`` or ``mujoco``), else raise ``UsageError``."""
    if name not in PLANTS:
        raise UsageError(f'unknown plant {quote(name)} (known: {", ".join(PLANTS)})')
    if name == 'mujoco':
        import_extra('mujoco')  # missing: one line before any output is made
    return name


def episode_runner(scenario: Scenario, plant: str = 'model', threads: int | None = None):
    """
    Return the runner of ``scenario`` on ``plant``: ``run(gains) -> EpisodeBatch``.

    ``model``: the core's batch kernel; ``mujoco``: ``PlantEpisodeRunner`` over MuJoCo, one
    ``MjData`` per thread (``threads`` default: the CPUs).
    """
    if check_plant(plant) == 'model':
        return EpisodeRunner(scenario)
    from diffdrive_pid.physics.mujoco_plant import mujoco_runner
    return mujoco_runner(scenario, threads or os.cpu_count() or 1)


def runner_factory(plant: str):
    """Return ``scenario -> runner`` for ``plant`` (what ``evaluate_scenarios`` takes)."""
    check_plant(plant)
    return lambda scenario: episode_runner(scenario, plant)


def make_plant(scenario: Scenario, plant: str = 'model'):
    """Return one ``core.plant.Plant`` of ``scenario``: the core's model or MuJoCo."""
    if check_plant(plant) == 'model':
        from diffdrive_pid.core.plant import ModelPlant
        return ModelPlant(scenario)
    from diffdrive_pid.physics.mujoco_plant import MujocoModel, MujocoPlant
    return MujocoPlant(MujocoModel(scenario))
