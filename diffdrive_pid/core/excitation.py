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
A safe excitation run for identification: torque sequences on the sum and the difference.

The open-loop part (seeded) is, one after another over ``duration``: a quasi-static ramp of
the summed torque ``u_v = (tauR + tauL)/2`` (up, down through zero and back), doublet steps of
``u_v``, doublet steps of the difference ``u_theta = (tauR - tauL)/2``, a chirp of
``u_theta`` (0.3 to 4 Hz), a PRBS on both, and a chirp of ``u_v`` under a PRBS of
``u_theta`` (turning while driving shows the centripetal coupling). Each part is at most
half the amplitude, so ``|tauR|, |tauL| <= amplitude``. A weak feedback on the distance driven
from the start and on the speeds keeps the robot near its start; it adds to the torques, which
are recorded as applied, so identification does not depend on it. The run stops (torques
zero, the reason kept) when the robot leaves the box around its start or passes a speed or
turn-rate limit: what a safe first run on a real robot must do; a plant that cannot step
any more (``PlantStopped``: a graph's episode ended) ends it the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.plant import Plant, PlantStopped
import numpy as np

DEFAULT_AMPLITUDE = 0.1    # N m per wheel without a torque limit
LIMIT_SHARE = 0.8          # of robot.tau_max, with one
PARTS = ('quasi-static ramp of the sum', 'steps of the sum', 'steps of the difference',
         'chirp of the difference', 'PRBS of both', 'chirp of the sum, PRBS of the difference')


@dataclass(frozen=True)
class ExcitationSettings:
    """How long, how hard and within which limits to excite the robot."""

    duration: float = 20.0       # s
    amplitude: float = 0.0       # N m per wheel; 0 = 0.8 robot.tau_max (0.1 without a limit)
    box: float = 1.5             # m: half the side of the square around the start
    max_speed: float = 1.5       # m/s
    max_turn_rate: float = 8.0   # rad/s
    seed: int = 0

    def checked(self) -> 'ExcitationSettings':
        """Return the settings, or raise ``UsageError`` naming the bad one."""
        for name in ('duration', 'box', 'max_speed', 'max_turn_rate'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise UsageError(f'{name.replace("_", "-")} must be a finite number > 0, '
                                 f'got {value!r}')
        if not (math.isfinite(self.amplitude) and self.amplitude >= 0):
            raise UsageError(f'amplitude must be a finite number >= 0, got {self.amplitude!r}')
        return self

    def amplitude_for(self, tau_max: float) -> float:
        """Return the per-wheel amplitude: as given, else from the robot's torque limit."""
        if self.amplitude > 0:
            return min(self.amplitude, tau_max) if tau_max > 0 else self.amplitude
        return LIMIT_SHARE * tau_max if tau_max > 0 else DEFAULT_AMPLITUDE


def _doublets(n: int, dt: float, periods: tuple[float, ...]) -> np.ndarray:
    """``+1, -1, -1, +1`` quarter periods, each period in turn: no net speed or distance."""
    out = np.zeros(n)
    k = 0
    while k < n:
        for period in periods:
            quarter = max(1, round(period / 4 / dt))
            for sign in (1.0, -1.0, -1.0, 1.0):
                out[k:k + quarter] = sign
                k += quarter
                if k >= n:
                    return out
    return out


def _prbs(n: int, dt: float, rng: np.random.Generator) -> np.ndarray:
    """Return a seeded random binary sequence, each level held 0.05 to 0.4 s."""
    out = np.empty(n)
    k, level = 0, 1.0
    while k < n:
        hold = max(1, round(rng.uniform(0.05, 0.4) / dt))
        out[k:k + hold] = level
        level = -level
        k += hold
    return out


def _chirp(n: int, dt: float, f0: float, f1: float) -> np.ndarray:
    from scipy.signal import chirp
    t = np.arange(n) * dt
    return chirp(t, f0, max(t[-1], dt), f1, method='logarithmic') if n > 1 else np.zeros(n)


def open_loop(settings: ExcitationSettings, dt: float, amplitude: float) -> np.ndarray:
    """Return ``[u_v, u_theta]`` (n, 2) of the open-loop parts, ``n = duration / dt``."""
    rng = np.random.default_rng(settings.seed)
    n = max(1, int(round(settings.duration / dt)))
    bounds = np.linspace(0, n, len(PARTS) + 1).round().astype(int)
    u = np.zeros((n, 2))
    half = amplitude / 2.0
    for index, (start, stop) in enumerate(zip(bounds[:-1], bounds[1:])):
        size = stop - start
        if size == 0:
            continue
        phase = np.linspace(0.0, 1.0, size, endpoint=False)
        if index == 0:
            u[start:stop, 0] = half * np.sin(2 * np.pi * phase)  # slow: one period
        elif index == 1:
            u[start:stop, 0] = half * _doublets(size, dt, (0.4, 0.8, 1.6))
        elif index == 2:
            u[start:stop, 1] = half * _doublets(size, dt, (0.3, 0.6, 1.2))
        elif index == 3:
            u[start:stop, 1] = half * _chirp(size, dt, 0.3, 4.0)
        elif index == 4:
            u[start:stop, 0] = half * _prbs(size, dt, rng)
            u[start:stop, 1] = half * _prbs(size, dt, rng)
        else:
            u[start:stop, 0] = half * _chirp(size, dt, 0.2, 2.0)
            u[start:stop, 1] = half * _prbs(size, dt, rng)
    return u


@dataclass(frozen=True)
class ExcitationRun:
    """The run: ``t`` (n,), ``state`` (n, 5) at ``t``, ``tau`` (n, 2) applied after ``t``."""

    t: np.ndarray
    state: np.ndarray
    tau: np.ndarray
    amplitude: float
    stopped: str | None   # why the run ended early, or None


def excite(plant: Plant, start: tuple, settings: ExcitationSettings, dt: float, R: float,
           L: float, tau_max: float) -> ExcitationRun:
    """Run the excitation on ``plant`` from ``start`` (x, y, theta, wR, wL)."""
    settings = settings.checked()
    amplitude = settings.amplitude_for(tau_max)
    u = open_loop(settings, dt, amplitude)
    state = plant.reset(tuple(float(v) for v in start))
    x0, y0 = state[0], state[1]
    # the keeping-near feedback: full amplitude at half the box, at the speed limits
    distance_gain = amplitude / 2.0 / (settings.box / 2.0)
    speed_gain = amplitude / 2.0 / settings.max_speed
    turn_gain = amplitude / 2.0 / settings.max_turn_rate
    n = len(u)
    states = np.empty((n + 1, 5))
    torques = np.zeros((n + 1, 2))
    stopped = None
    k = 0
    for k in range(n + 1):
        states[k] = state
        x, y, theta, omega_right, omega_left = state
        v = R * (omega_right + omega_left) / 2.0
        turn = R * (omega_right - omega_left) / (2.0 * L)
        stopped = _limit_passed(x - x0, y - y0, v, turn, settings)
        if stopped or k == n or not all(math.isfinite(s) for s in state):
            stopped = stopped or (None if k == n else 'the state is not finite')
            break
        forward = (x - x0) * math.cos(theta) + (y - y0) * math.sin(theta)
        u_v = u[k, 0] - distance_gain * forward - speed_gain * v
        u_theta = u[k, 1] - turn_gain * turn
        u_v = min(max(u_v, -amplitude / 2.0 * 1.5), amplitude / 2.0 * 1.5)
        u_theta = max(-(amplitude - abs(u_v)), min(amplitude - abs(u_v), u_theta))
        torques[k] = (u_v + u_theta, u_v - u_theta)
        try:
            state = plant.step(*torques[k])
        except PlantStopped as reason:
            stopped = str(reason)
            break
    last = k + 1
    torques[k] = 0.0
    return ExcitationRun(np.arange(last) * dt, states[:last], torques[:last], amplitude,
                         stopped)


def _limit_passed(dx: float, dy: float, v: float, turn: float,
                  settings: ExcitationSettings) -> str | None:
    if max(abs(dx), abs(dy)) > settings.box:
        return f'left the {settings.box:g} m box around its start'
    if abs(v) > settings.max_speed:
        return f'passed the speed limit {settings.max_speed:g} m/s ({v:+.2f})'
    if abs(turn) > settings.max_turn_rate:
        return f'passed the turn-rate limit {settings.max_turn_rate:g} rad/s ({turn:+.2f})'
    return None
