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
Reference trajectories (eqs 15 and 16, and paths by their geometry) and a registry for more.

A reference maps sample times ``t`` (array) to the desired pose ``(x_d, y_d, theta_d)`` and
the path speed ``v_d`` and turn rate ``omega_d`` (used for the ``matched`` initial state).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from diffdrive_pid.core.paths import geometric_reference, GEOMETRIC_SHAPES, PROFILES
from diffdrive_pid.core.schema import setting
import numpy as np


# name -> reference function (``register_reference``); ``trajectory.shape`` is one of them
REFERENCES: dict[str, Callable] = {}


@dataclass(frozen=True)
class TrajectoryParams:
    """The ``trajectory`` section of a scenario (its schema as in ``core.parameters``)."""

    shape: str = setting('circle', 'reference path', choices=REFERENCES)
    t_end: float = setting(5.0, 'episode length', unit='s',
                           note=' (> 0), a whole number of samples; 0 for a lemniscate, '
                           'square, waypoints or path: the time its profile needs (one lap)',
                           low=0)
    v: float = setting(1.0, 'reference speed (the top speed of a trapezoidal profile)',
                       unit='m/s')
    scale: float = setting(1.0, "size: the circle's laps in t_end, the lemniscate's "
                           "half-width [m], the square's side [m]")
    corner_radius: float = setting(0.25, "the square's corner radius", unit='m',
                                   note=' (> 0, at most scale / 2)', low=0, low_open=True)
    file: str = setting('', 'waypoints: a YAML list or CSV of x, y [, t] in the odom frame; '
                        'path: an MCAP recording (relative to the working directory)')
    topic: str = setting('/plan', 'path: the topic of the nav_msgs/Path in trajectory.file '
                         '(its last message; frame odom)')
    profile: str = setting('constant', 'speed along lemniscate, square, waypoints and path: '
                           'constant v; trapezoidal (from rest to rest, a_max, a_lat_max); '
                           "stamps (the waypoints' or poses' times)", choices=PROFILES)
    a_max: float = setting(0.5, 'trapezoidal profile: acceleration and braking', unit='m/s^2',
                           low=0, low_open=True)
    a_lat_max: float = setting(5.0, 'the lateral acceleration v^2 |kappa| a profile may ask',
                               unit='m/s^2', low=0, low_open=True)


@dataclass(frozen=True)
class ReferenceSamples:
    """Desired pose and velocities at the times ``t`` (all arrays of one shape)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray


ReferenceFunction = Callable[[np.ndarray, TrajectoryParams], ReferenceSamples]


def register_reference(name: str) -> Callable[[ReferenceFunction], ReferenceFunction]:
    """Add a reference shape under ``name`` (usable as ``trajectory.shape`` in a scenario)."""
    def decorate(function: ReferenceFunction) -> ReferenceFunction:
        REFERENCES[name] = function
        return function
    return decorate


@register_reference('circle')
def circle(t: np.ndarray, params: TrajectoryParams) -> ReferenceSamples:
    """Eq 15: ``theta_d = Omega t``, ``Omega = 2 pi scale / t_end``, radius ``v / Omega``."""
    t = np.asarray(t, dtype=float)
    rate = 2.0 * np.pi * params.scale / params.t_end
    radius = params.v / rate
    return ReferenceSamples(t=t, x=radius * np.sin(rate * t), y=radius * (1.0 - np.cos(rate * t)),
                            theta=rate * t, v=np.full_like(t, params.v),
                            omega=np.full_like(t, rate))


@register_reference('sine')
def sine(t: np.ndarray, params: TrajectoryParams) -> ReferenceSamples:
    """
    Eq 16: ``x_d = t``, ``y_d = sin(phi)``, ``theta_d = atan(2 pi cos(phi) / t_end)``.

    ``phi = 2 pi t / t_end``. The path speed is ``sqrt(1 + (2 pi/t_end cos phi)^2)``, not the
    1 m/s the paper states; ``v`` and ``scale`` do not enter this shape.
    """
    t = np.asarray(t, dtype=float)
    a = 2.0 * np.pi / params.t_end
    phi = a * t
    slope = a * np.cos(phi)
    return ReferenceSamples(t=t, x=t.copy(), y=np.sin(phi), theta=np.arctan(slope),
                            v=np.sqrt(1.0 + slope ** 2),
                            omega=-a * a * np.sin(phi) / (1.0 + slope ** 2))


def _geometric(t: np.ndarray, params: TrajectoryParams) -> ReferenceSamples:
    """Sample a path by its geometry and speed profile (``core.paths``)."""
    x, y, theta, v, omega = geometric_reference(t, params)
    return ReferenceSamples(t=t, x=x, y=y, theta=theta, v=v, omega=omega)


for _shape in GEOMETRIC_SHAPES:
    register_reference(_shape)(_geometric)


def reference(params: TrajectoryParams, t: np.ndarray | float) -> ReferenceSamples:
    """Sample the reference named by ``params.shape`` at the times ``t``."""
    return REFERENCES[params.shape](np.atleast_1d(np.asarray(t, dtype=float)), params)
