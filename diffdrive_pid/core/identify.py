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
The robot's parameters from a recording of its wheels: equation-error least squares.

MODEL.md's model in its ``(v, theta_dot)`` form is linear in the parameters. Integrated over
a window ``[t_a, t_b]`` (so the measured wheel speeds are never differentiated)::

    m dv + Iw 2/R^2 dv + c 2/R^2 int(v) - mc d int(theta_dot^2) - k 2/R int(u_v) = 0
    I dw + Iw 2 L^2/R^2 dw + c 2 L^2/R^2 int(theta_dot) + mc d int(theta_dot v)
         - k 2 L/R int(u_theta) = 0

with ``v = R (wR + wL)/2``, ``theta_dot = R (wR - wL)/(2L)`` (eq 4), ``dv``, ``dw`` the
changes of ``v`` and ``theta_dot`` over the window, ``u_v = (tauR + tauL)/2``,
``u_theta = (tauR - tauL)/2`` (held over each sample, as the simulator applies them) and ``I``
the total yaw inertia (``robot.I``). The parameters that can be fitted are ``m``, ``I``, ``c``,
``d`` (with ``mc`` as given: only ``mc d`` enters), ``k`` and ``Iw``; the others, ``R`` and
``L`` among them, are taken from the base scenario. ``k`` scales every other term: it is
determined only with the inertias fixed, and ``Iw`` only with ``m`` or ``I`` fixed; the
identifiability check says so rather than returning numbers.

The two equations are weighted by their residuals' spread (two passes: least squares, then
weighted least squares, ``scipy.linalg.lstsq``); standard errors and correlations come from
the weighted normal matrix, confidence intervals from a block bootstrap over the windows
(``scipy.stats.bootstrap``: blocks of consecutive windows, since model error is correlated in
time). The fit uses the first part of the recording; the rest is held out and simulated with
the fitted and the base parameters (``simulate_windows``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import Sequence

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.parameters import RobotParams
import numpy as np

PARAMETERS = ('m', 'I', 'c', 'd', 'k', 'Iw')
DEFAULT_PARAMETERS = ('m', 'I', 'c', 'd')
# What a parameter needs the recording to show (the refusal's reason).
EXCITES = {
    'm': 'the speed was not excited (the wheels never sped up or slowed down together)',
    'I': 'the yaw was not excited (the turn rate never changed)',
    'c': 'the damping was not excited (no speed held long enough for friction to show)',
    'd': 'the robot never turned while driving (mc d couples speed and turn rate)',
    'k': 'k scales every inertia: fit it with m, I and Iw fixed',
    'Iw': 'Iw enters only with m and I: fit it with one of them fixed',
}
MIN_SAMPLES = 50
MAX_RELATIVE_ERROR = 0.1   # a parameter's standard error beyond this share: not determined
MAX_CONDITION = 1e4        # of the normalised regressors: beyond it two parameters blur
MAX_INTERVAL_SHARE = 0.2   # the interval's half width beyond this share: not determined
POSITIVE = ('m', 'I', 'k', 'Iw')  # masses, inertias and the motor gain
BLOCK_WINDOWS = 10         # windows per bootstrap block


class IdentificationError(UsageError):
    """The recording does not determine what was asked; the message is one line."""


@dataclass(frozen=True)
class WheelRecording:
    """
    Samples of the wheels, checked when made.

    ``t`` (s, increasing), ``omega`` (n, 2) wheel speeds ``[wR, wL]`` (rad/s) at ``t``,
    ``tau`` (n, 2) the torques applied from ``t[k]`` to ``t[k+1]`` (N m), ``pose`` (n, 3)
    ``[x, y, theta]`` at ``t`` or ``None``.
    """

    t: np.ndarray
    omega: np.ndarray
    tau: np.ndarray
    pose: np.ndarray | None = None

    def __post_init__(self) -> None:
        """Check the shapes and values once, here."""
        n = len(self.t)
        if n < MIN_SAMPLES:
            raise IdentificationError(f'{n} samples: identification needs at least '
                                      f'{MIN_SAMPLES}')
        for name, value in (('wheel speeds', self.omega), ('efforts', self.tau),
                            ('poses', self.pose)):
            if value is None:
                continue
            if value.shape[0] != n:
                raise IdentificationError(f'{value.shape[0]} {name} for {n} stamps')
            if not np.isfinite(value).all():
                bad = int((~np.isfinite(value)).any(axis=1).sum())
                raise IdentificationError(f'{bad} samples with non-finite {name}')
        if not (np.diff(self.t) > 0).all():
            raise IdentificationError('the stamps do not increase')

    def part(self, start: int, stop: int) -> 'WheelRecording':
        """Return samples ``start`` to ``stop`` (exclusive)."""
        pose = None if self.pose is None else self.pose[start:stop]
        return WheelRecording(self.t[start:stop], self.omega[start:stop],
                              self.tau[start:stop], pose)


@dataclass(frozen=True)
class Regressors:
    """Every parameter's column in the two window equations: ``columns`` (2 W, 6)."""

    columns: np.ndarray
    window_start: np.ndarray   # (W,) the windows' first times [s]

    @property
    def windows(self) -> int:
        """Return the number of windows."""
        return len(self.window_start)


def regressors(recording: WheelRecording, robot: RobotParams, width: int) -> Regressors:
    """Build the window equations over non-overlapping windows of ``width`` samples."""
    R, L = robot.R, robot.L
    t, omega, tau = recording.t, recording.omega, recording.tau
    v = R * (omega[:, 0] + omega[:, 1]) / 2.0
    turn = R * (omega[:, 0] - omega[:, 1]) / (2.0 * L)
    u_v = (tau[:, 0] + tau[:, 1]) / 2.0
    u_theta = (tau[:, 0] - tau[:, 1]) / 2.0
    h = np.diff(t)
    starts = np.arange(0, len(t) - width, width)
    ends = starts + width

    def trapezoid(values: np.ndarray) -> np.ndarray:
        cumulative = np.concatenate([[0.0], np.cumsum(h * (values[1:] + values[:-1]) / 2.0)])
        return cumulative[ends] - cumulative[starts]

    def held(values: np.ndarray) -> np.ndarray:
        cumulative = np.concatenate([[0.0], np.cumsum(h * values[:-1])])
        return cumulative[ends] - cumulative[starts]

    dv, dturn = v[ends] - v[starts], turn[ends] - turn[starts]
    coupling = robot.mc if robot.centripetal else 0.0
    speed_eq = np.column_stack([
        dv, np.zeros_like(dv), 2.0 / R ** 2 * trapezoid(v), -coupling * trapezoid(turn ** 2),
        -2.0 / R * held(u_v), 2.0 / R ** 2 * dv])
    turn_eq = np.column_stack([
        np.zeros_like(dturn), dturn, 2.0 * L ** 2 / R ** 2 * trapezoid(turn),
        coupling * trapezoid(turn * v), -2.0 * L / R * held(u_theta),
        2.0 * L ** 2 / R ** 2 * dturn])
    return Regressors(np.vstack([speed_eq, turn_eq]), t[starts])


def parameter_values(robot: RobotParams) -> np.ndarray:
    """Return the robot's values of ``PARAMETERS`` (``I`` the total yaw inertia)."""
    return np.array([robot.m, robot.inertia, robot.c, robot.d, robot.k, robot.Iw])


def with_parameters(robot: RobotParams, values: dict[str, float]) -> RobotParams:
    """
    Return ``robot`` with the given parameters and its yaw inertia ``I`` given directly.

    ``I`` is frozen at its value before (unless given): a fitted ``d`` would otherwise change
    the inertia computed from the parts, which the fit held fixed.
    """
    changed = {name: float(value) for name, value in values.items()}
    changed.setdefault('I', float(robot.inertia))
    return replace(robot, **changed)


@dataclass(frozen=True)
class Fit:
    """What a fit found: estimates, their spread and how well the data determined them."""

    names: tuple[str, ...]
    estimate: np.ndarray
    standard_error: np.ndarray
    low: np.ndarray            # the confidence interval (block bootstrap)
    high: np.ndarray
    correlation: np.ndarray
    condition: float
    residual_rms: tuple[float, float]   # of the speed and the turn equations
    windows: int
    confidence: float

    def values(self) -> dict[str, float]:
        """Return ``name -> estimate``."""
        return dict(zip(self.names, (float(v) for v in self.estimate)))


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    from scipy.linalg import lstsq
    return lstsq(a, b)[0]


def fit(recording: WheelRecording, robot: RobotParams,
        names: Sequence[str] = DEFAULT_PARAMETERS, width: int = 5,
        confidence: float = 0.95, resamples: int = 400, seed: int = 0) -> Fit:
    """
    Fit ``names`` to the recording with the rest of ``robot`` fixed, or raise.

    Raises :class:`IdentificationError` naming the parameter the data do not determine.
    """
    names = tuple(names)
    unknown = [n for n in names if n not in PARAMETERS]
    if unknown or not names or len(set(names)) != len(names):
        raise IdentificationError(f'parameters {",".join(names)!r}: choose distinct ones of '
                                  f'{", ".join(PARAMETERS)}')
    if 'd' in names and not robot.centripetal:
        raise IdentificationError('robot.d enters only through the centripetal term, which '
                                  'robot.centripetal switches off')
    reg = regressors(recording, robot, width)
    if reg.windows < 4 * len(names):
        raise IdentificationError(f'{reg.windows} windows of {width} samples for '
                                  f'{len(names)} parameters')
    fitted = [PARAMETERS.index(n) for n in names]
    fixed = [i for i in range(len(PARAMETERS)) if i not in fitted]
    base = parameter_values(robot)
    a = reg.columns[:, fitted]
    b = -reg.columns[:, fixed] @ base[fixed]
    windows = reg.windows
    weights = _equation_weights(a, b, windows)
    aw, bw = a * weights[:, None], b * weights
    estimate = _solve(aw, bw)
    residual = (a @ estimate - b)
    dof = max(1, len(b) - len(names))
    scale2 = float(((aw @ estimate - bw) ** 2).sum() / dof)
    normal = aw.T @ aw
    covariance = scale2 * np.linalg.pinv(normal)
    standard_error = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    spread = np.sqrt(np.outer(np.diag(covariance), np.diag(covariance)))
    correlation = np.divide(covariance, spread, out=np.zeros_like(covariance),
                            where=spread > 0)
    norms = np.linalg.norm(aw, axis=0)
    condition = (float(np.linalg.cond(aw / np.where(norms > 0, norms, 1.0)))
                 if (norms > 0).all() else math.inf)
    scales = _scales(names, estimate, base[fitted], recording, robot)
    _check_determined(names, estimate, standard_error, scales, correlation, condition, norms)
    low, high = _bootstrap(aw, bw, windows, estimate, confidence, resamples, seed)
    _check_spread(names, estimate, low, high, scales, confidence)
    rms = (float(np.sqrt(np.mean(residual[:windows] ** 2))),
           float(np.sqrt(np.mean(residual[windows:] ** 2))))
    return Fit(names, estimate, standard_error, low, high, correlation, condition, rms,
               windows, confidence)


def _equation_weights(a: np.ndarray, b: np.ndarray, windows: int) -> np.ndarray:
    """Weight each equation by the inverse spread of its residual (a first, unweighted fit)."""
    first = _solve(a, b)
    residual = a @ first - b
    weights = np.empty(len(b))
    for rows in (slice(0, windows), slice(windows, None)):
        spread = float(np.sqrt(np.mean(residual[rows] ** 2)))
        size = float(np.sqrt(np.mean(b[rows] ** 2))) or 1.0
        weights[rows] = 1.0 / max(spread, 1e-9 * size, 1e-300)
    return weights


def _scales(names, estimate, base, recording: WheelRecording, robot: RobotParams) -> np.ndarray:
    """
    Return the size each standard error is judged against: the estimate, or the base value.

    Damping and the centre of mass may truly be 0, so each has a floor: for ``c`` the damping
    whose friction at the recording's typical wheel speed equals its typical torque, for
    ``d`` the axle's half length ``L``.
    """
    floors = {'c': float(np.sqrt(np.mean(recording.tau ** 2))
                         / max(float(np.sqrt(np.mean(recording.omega ** 2))), 1e-12)),
              'd': robot.L}
    return np.array([max(abs(estimate[i]), abs(base[i]), floors.get(name, 0.0), 1e-12)
                     for i, name in enumerate(names)])


def _check_determined(names, estimate, standard_error, scales, correlation, condition,
                      norms) -> None:
    for i, name in enumerate(names):
        if norms[i] == 0.0:
            raise IdentificationError(f'robot.{name} is not determined by this recording: '
                                      f'{EXCITES[name]}')
        relative = standard_error[i] / scales[i]
        if not np.isfinite(relative) or relative > MAX_RELATIVE_ERROR:
            raise IdentificationError(
                f'robot.{name} is not determined by this recording (estimate '
                f'{estimate[i]:.4g}, standard error {standard_error[i]:.2g}): {EXCITES[name]}')
    if condition > MAX_CONDITION:
        off = np.abs(correlation - np.eye(len(names)))
        i, j = np.unravel_index(int(np.argmax(off)), off.shape)
        raise IdentificationError(
            f'the recording does not separate robot.{names[i]} from robot.{names[j]} '
            f'(condition number {condition:.3g}, correlation {correlation[i, j]:+.3f})')


def _check_spread(names, estimate, low, high, scales, confidence: float) -> None:
    """
    Refuse a parameter that is not physical, or whose interval is wide against its size.

    The standard error assumes every window tells the same; when only a few do (a tracking
    run on a circle accelerates only at its start), the block bootstrap's interval is wide
    where the standard error is not.
    """
    for i, name in enumerate(names):
        if name in POSITIVE and estimate[i] <= 0:
            raise IdentificationError(
                f'robot.{name} is not determined by this recording (estimate '
                f'{estimate[i]:.4g} is not positive): {EXCITES[name]}')
        share = (high[i] - low[i]) / 2.0 / scales[i]
        if share > MAX_INTERVAL_SHARE:
            raise IdentificationError(
                f'robot.{name} is not determined by this recording ({100 * confidence:g} % '
                f'interval [{low[i]:.4g}, {high[i]:.4g}], +-{100 * share:.0f} % of '
                f'{scales[i]:.4g}: only a few parts of it show the parameter): '
                f'{EXCITES[name]}')


def _bootstrap(aw, bw, windows, estimate, confidence, resamples, seed):
    """Percentile interval of the estimates over resampled blocks of consecutive windows."""
    from scipy.stats import bootstrap
    blocks = np.arange(windows) // BLOCK_WINDOWS
    count = int(blocks[-1]) + 1
    rows = [np.concatenate([np.flatnonzero(blocks == k), windows + np.flatnonzero(blocks == k)])
            for k in range(count)]
    if count < 4:
        return estimate.copy(), estimate.copy()

    def statistic(chosen):
        take = np.concatenate([rows[int(k)] for k in chosen])
        return _solve(aw[take], bw[take])

    result = bootstrap((np.arange(count),), statistic, vectorized=False,
                       n_resamples=resamples, confidence_level=confidence,
                       method='percentile', rng=np.random.default_rng(seed))
    interval = result.confidence_interval
    return (np.minimum(np.asarray(interval.low), estimate),
            np.maximum(np.asarray(interval.high), estimate))


def simulate_windows(recording: WheelRecording, robot: RobotParams, horizon: int
                     ) -> tuple[np.ndarray, np.ndarray | None]:
    """
    Simulate ``robot`` with the recorded torques, restarted from the record every ``horizon``.

    Returns the simulated wheel speeds (n, 2) and, with poses recorded, the poses (n, 3).
    """
    from diffdrive_pid.core.model import rk4_step
    params = robot.packed()
    n = len(recording.t)
    omega = np.empty((n, 2))
    pose = np.empty((n, 3)) if recording.pose is not None else None
    state = None
    for k in range(n):
        if k % horizon == 0:
            start = recording.pose[k] if recording.pose is not None else (0.0, 0.0, 0.0)
            state = (float(start[0]), float(start[1]), float(start[2]),
                     float(recording.omega[k, 0]), float(recording.omega[k, 1]))
        omega[k] = state[3], state[4]
        if pose is not None:
            pose[k] = state[:3]
        if k + 1 < n:
            state = rk4_step(*state, float(recording.tau[k, 0]), float(recording.tau[k, 1]),
                             params, float(recording.t[k + 1] - recording.t[k]))
    return omega, pose
