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
The gains ``[kp1, ki1, kd1, kp2, ki2, kd2]`` (and ``k_lat``): the rule they obey, their files.

A gains vector has 6 entries (the PID pair; ``k_lat`` is then the scenario's
``controller.lateral_gain``) or 7 (``k_lat`` last, MODEL.md "Converging to the path").

Loop 1 (velocity, ``kp1 ki1 kd1``) acts on ``e_d``, loop 2 (azimuth, ``kp2 ki2 kd2``) on
``e_theta``. A gains file is a ROS parameter file of the controller node, keyed ``/**`` so
that it applies to the controller wherever it runs (``/controller``, ``/robot1/controller``, a
renamed node); the other nodes declare none of its parameters, so they ignore it::

    /**:
      ros__parameters:
        velocity: {kp: ..., ki: ..., kd: ...}
        azimuth: {kp: ..., ki: ..., kd: ...}
        lateral_gain: ...      # k_lat, with the rest of the controller section

Files keyed by the node's name (``controller``, ``/robot1/controller``, ``/**/controller``)
are read too.

``GAIN_BOUNDS`` is the paper's search space, every PID gain in [0, 200]: the default bounds of
the problems, the optimizers' settings, the rule and a scenario set without its own;
``LATERAL_GAIN_BOUNDS`` ``k_lat``'s own, [0, 20] 1/m.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Sequence

from diffdrive_pid.core.control import ALL_GAIN_NAMES, GAIN_NAMES
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.parameters import LATERAL_GAIN_BOUNDS  # noqa: F401  (its home here)
from diffdrive_pid.core.scenario import config_dir, read_yaml
import numpy as np

GAIN_BOUNDS = (0.0, 200.0)  # the paper's search space: (lower, upper) of every gain


def gain_error(name: str, value: Any) -> str | None:
    """Return why ``value`` is not a valid gain (a finite number >= 0), or ``None``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f'{name} must be a number, got {value!r}'
    if not math.isfinite(value):
        return f'{name} must be finite, got {value}'
    if value < 0:
        return f'{name} must be >= 0, got {value}'
    return None


def check_gains(values: Sequence[Any], where: str = 'gains') -> list[float]:
    """Return 6 or 7 (``k_lat`` last) finite, non-negative gains or raise ``UsageError``."""
    if len(values) not in (len(GAIN_NAMES), len(ALL_GAIN_NAMES)):
        raise UsageError(f'{where}: expected 6 gains ({" ".join(GAIN_NAMES)}) or 7 (and '
                         f'{ALL_GAIN_NAMES[-1]}), got {len(values)}')
    gains = []
    for name, value in zip(ALL_GAIN_NAMES, values):
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise UsageError(f'{where}: {name} is not a number: {value!r}') from None
        problem = gain_error(name, number)
        if problem:
            raise UsageError(f'{where}: {problem}')
        gains.append(number)
    return gains


def gains_matrix(gains: Any, lateral_gain: float = 0.0) -> np.ndarray:
    """
    Return gains as the kernels' contiguous (N, 7) array: rows of 6 get ``lateral_gain``.

    Raises ``ValueError`` for any other shape.
    """
    matrix = np.atleast_2d(np.asarray(gains, dtype=float))
    if matrix.ndim != 2 or matrix.shape[1] not in (len(GAIN_NAMES), len(ALL_GAIN_NAMES)):
        raise ValueError(f'gains must have shape (N, 6) or (N, 7), got {matrix.shape}')
    if matrix.shape[1] == len(GAIN_NAMES):
        matrix = np.hstack([matrix, np.full((len(matrix), 1), float(lateral_gain))])
    return np.ascontiguousarray(matrix)


def paper_gains(which: str) -> list[float]:
    """Return the published gains: ``ga`` (Table 3) or ``abc`` (Table 5)."""
    table = read_yaml(config_dir() / 'paper_gains.yaml')
    if which not in table:
        raise UsageError(f'unknown published gains {which!r} (known: {", ".join(table)})')
    return check_gains(table[which], f'paper gains {which}')


def certified_gains_file(name: str = 'robust_default') -> Path:
    """
    Return the shipped certified gains ``config/certified/NAME/gains.yaml``.

    Its ``certificate.json`` is beside it (``bench/certified_gains.py`` makes both): the
    gains to start a real robot or a real-time graph with.
    """
    path = config_dir() / 'certified' / name / 'gains.yaml'
    if not path.is_file():
        raise UsageError(f'no certified gains {name!r} shipped (looked for {path})')
    return path


GAINS_FILE_KEY = '/**'  # every node: a namespaced or renamed controller too


def gains_from_parameter_file(path: str | os.PathLike) -> list[float]:
    """
    Read the gains from a controller parameter file (as the tuner writes it).

    Takes the first node section (``/**``, ``controller``, ``/robot1/controller``, ...) whose
    ``ros__parameters`` hold ``velocity`` and ``azimuth`` gains, nested (``velocity: {kp:
    ...}``) or flat (``velocity.kp: ...``): six, and ``lateral_gain`` seventh when the file
    has it.
    """
    data = read_yaml(path)
    for section in (data.values() if isinstance(data, dict) else ()):
        params = section.get('ros__parameters') if isinstance(section, dict) else None
        if not isinstance(params, dict):
            continue
        try:
            values = [_gain(params, loop, term) for loop in ('velocity', 'azimuth')
                      for term in ('kp', 'ki', 'kd')]
        except (KeyError, TypeError):
            continue
        if 'lateral_gain' in params:
            values.append(params['lateral_gain'])
        return check_gains(values, str(path))
    raise UsageError(f'{path}: not a controller parameter file (expected /**: (or controller:) '
                     'ros__parameters: velocity/azimuth: {kp, ki, kd})')


def _gain(params: dict, loop: str, term: str) -> Any:
    """Return ``params[loop][term]`` or the flat ``params['loop.term']``."""
    flat = f'{loop}.{term}'
    return params[flat] if flat in params else params[loop][term]


def gains_parameters(gains: Sequence[float], controller: dict | None = None) -> dict:
    """
    Return the controller parameter file structure for ``gains``.

    ``controller`` is the scenario's ``controller`` section (``distance_error``,
    ``torque_limit``, anti-windup, filter): gains are only meaningful with the controller they
    were tuned with, so the file carries it as the node's parameters.
    """
    params: dict[str, Any] = {
        'velocity': dict(zip(('kp', 'ki', 'kd'), map(float, gains[:3]))),
        'azimuth': dict(zip(('kp', 'ki', 'kd'), map(float, gains[3:6]))),
    }
    params.update(controller or {})
    if len(gains) > len(GAIN_NAMES):  # k_lat is the controller's lateral_gain
        params['lateral_gain'] = float(gains[6])
    return {GAINS_FILE_KEY: {'ros__parameters': params}}
