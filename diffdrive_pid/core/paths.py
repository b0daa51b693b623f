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
Paths given by their geometry, and the speed profiles that turn them into references.

A ``Curve`` is a plane curve by arc length ``s`` in ``[0, length]``: position, tangent
direction ``theta`` (continuous, unwrapped) and signed curvature ``kappa`` (counter-clockwise
> 0). The shapes: the lemniscate of Gerono (``scale`` its half-width), a square with rounded
corners (``scale`` its side, ``corner_radius``) and a cubic spline through waypoints (scipy's
``CubicSpline`` over the chord length, periodic when the last point is the first). A profile
gives the arc length at each time: ``constant`` (``s = v t``), ``trapezoidal`` (from rest to
rest, at most ``v``, ``|dv/dt| <= a_max`` and ``v <= sqrt(a_lat_max / |kappa|)``) or
``stamps`` (the waypoints' own times, a monotone PCHIP through them). The reference is then
``x_d(s(t))``, ``theta_d`` the tangent's direction and ``omega_d = v_d kappa``. A closed path
goes round again; an open one stops at its end (``v_d = 0``).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
import functools
import math
import os
from pathlib import Path
from typing import Any

from diffdrive_pid.core.errors import UsageError
import numpy as np

MAX_POINTS = 10_000  # waypoints in one file
MAX_FILE_BYTES = 4_000_000  # a waypoint file larger than this is refused before it is read
TABLE_STEP = 1e-3  # the arc-length tables' spacing [m] (finer for short paths)
MIN_TABLE = 2_001  # rows of an arc-length table at least
MAX_TABLE = 2_000_001  # and at most
DOUBLING_BACK = math.radians(170.0)  # a turn at one waypoint sharper than this is refused
GEOMETRIC_SHAPES = ('lemniscate', 'square', 'waypoints', 'path')
FILE_SHAPES = ('waypoints', 'path')  # the shapes read from trajectory.file
PROFILES = ('constant', 'trapezoidal', 'stamps')


@dataclass(frozen=True)
class Curve:
    """A plane curve tabulated by arc length (``s`` strictly increasing from 0)."""

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    closed: bool
    knots: np.ndarray | None = None  # arc length at each waypoint (waypoints only)
    stamps: np.ndarray | None = None  # the waypoints' times, if the file gave them

    @property
    def length(self) -> float:
        """Return the curve's length [m]."""
        return float(self.s[-1])

    @property
    def turning(self) -> float:
        """Return the heading gained over one lap of a closed curve [rad] (0 if open)."""
        return float(self.theta[-1] - self.theta[0]) if self.closed else 0.0

    def at(self, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """
        Return ``(x, y, theta, kappa)`` at arc lengths ``s``.

        A closed curve is gone round again beyond its length (``theta`` gaining ``turning``
        each lap); an open one is held at its ends.
        """
        s = np.asarray(s, dtype=float)
        laps = np.zeros_like(s)
        if self.closed:
            laps = np.floor(s / self.length)
            s = s - laps * self.length
        s = np.clip(s, 0.0, self.length)
        return (np.interp(s, self.s, self.x), np.interp(s, self.s, self.y),
                np.interp(s, self.s, self.theta) + laps * self.turning,
                np.interp(s, self.s, self.kappa))


def _table_size(length: float) -> int:
    return int(min(MAX_TABLE, max(MIN_TABLE, math.ceil(length / TABLE_STEP) + 1)))


def _parametric(first, second, p: np.ndarray, position) -> tuple[np.ndarray, ...]:
    """Tabulate a curve given on parameter grid ``p``; returns (s, x, y, theta, kappa)."""
    dx, dy = first(p)
    ddx, ddy = second(p)
    speed = np.hypot(dx, dy)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(p))])
    x, y = position(p)
    theta = np.unwrap(np.arctan2(dy, dx))
    kappa = (dx * ddy - dy * ddx) / speed ** 3
    return s, x, y, theta, kappa


def _resample(s: np.ndarray, p: np.ndarray, first, second, position, closed: bool,
              **extra) -> Curve:
    """Put a parametric curve on a uniform arc-length grid (the parameter interpolated)."""
    grid = np.linspace(0.0, s[-1], _table_size(float(s[-1])))
    q = np.interp(grid, s, p)
    _, x, y, theta, kappa = _parametric(first, second, q, position)
    return Curve(grid, x, y, theta, kappa, closed, **extra)


def lemniscate(scale: float) -> Curve:
    """Return the lemniscate of Gerono ``x = a sin p``, ``y = a sin p cos p`` (``a = scale``)."""
    a = float(scale)
    p = np.linspace(0.0, 2.0 * math.pi, 20_001)
    first = (lambda q: (a * np.cos(q), a * np.cos(2.0 * q)))
    second = (lambda q: (-a * np.sin(q), -2.0 * a * np.sin(2.0 * q)))
    position = (lambda q: (a * np.sin(q), a * np.sin(q) * np.cos(q)))
    s = _parametric(first, second, p, position)[0]
    return _resample(s, p, first, second, position, closed=True)


def square(side: float, corner_radius: float) -> Curve:
    """
    Return a square of side ``side`` with quarter-circle corners, counter-clockwise.

    It starts at the middle of its bottom side, at the origin, heading along x.
    """
    if not 0.0 < corner_radius <= side / 2.0:
        raise UsageError(f'trajectory.corner_radius must be > 0 and at most half the side '
                         f'(scale / 2 = {side / 2.0:g}), got {corner_radius:g}')
    straight, arc = side - 2.0 * corner_radius, 0.5 * math.pi * corner_radius
    length = 4.0 * (straight + arc)
    s = np.linspace(0.0, length, _table_size(length))
    # start half a straight before the first corner; the side's pieces: straight, then arc
    u = (s + 0.5 * straight) % (straight + arc)
    side_index = np.floor((s + 0.5 * straight) / (straight + arc)).astype(int) % 4
    on_arc = u > straight
    angle = np.where(on_arc, (u - straight) / corner_radius, 0.0)
    heading = 0.5 * math.pi * side_index + angle
    half = side / 2.0
    # corner centres, counter-clockwise from the bottom right one
    centres = np.array([[half - corner_radius, corner_radius],
                        [half - corner_radius, side - corner_radius],
                        [-half + corner_radius, side - corner_radius],
                        [-half + corner_radius, corner_radius]])
    direction = np.stack([np.cos(0.5 * math.pi * side_index),
                          np.sin(0.5 * math.pi * side_index)], axis=1)
    normal = np.stack([-direction[:, 1], direction[:, 0]], axis=1)  # to the left, inward
    corner = centres[side_index]
    start = corner - corner_radius * normal - straight * direction  # the straight's start
    on_straight = start + u[:, None] * direction
    around = corner + corner_radius * np.stack([np.sin(heading), -np.cos(heading)], axis=1)
    xy = np.where(on_arc[:, None], around, on_straight)
    kappa = np.where(on_arc, 1.0 / corner_radius, 0.0)
    theta = np.unwrap(heading)
    return Curve(s, xy[:, 0].copy(), xy[:, 1].copy(), theta, kappa, closed=True)


def spline(points: np.ndarray, stamps: np.ndarray | None = None) -> Curve:
    """
    Return a cubic spline through ``points`` (N, 2), by chord length; periodic if it closes.

    Raises ``UsageError`` for fewer than 2 points, non-finite or repeated consecutive points
    and a path that doubles back in place.
    """
    from scipy.interpolate import CubicSpline  # here: scipy costs 0.3 s to import

    points = np.asarray(points, dtype=float)
    check_waypoints(points, stamps)
    chords = np.hypot(*np.diff(points, axis=0).T)
    u = np.concatenate([[0.0], np.cumsum(chords)])
    closed = len(points) > 3 and np.hypot(*(points[-1] - points[0])) <= 1e-9 * u[-1]
    if closed:
        points = points.copy()
        points[-1] = points[0]
    fitted = CubicSpline(u, points, bc_type='periodic' if closed else 'natural')
    velocity, acceleration = fitted.derivative(1), fitted.derivative(2)
    first = (lambda q: tuple(velocity(q).T))
    second = (lambda q: tuple(acceleration(q).T))
    position = (lambda q: tuple(fitted(q).T))
    dense = np.unique(np.concatenate([np.linspace(0.0, u[-1], 20_001), u]))
    s_dense = _parametric(first, second, dense, position)[0]
    knots = np.interp(u, dense, s_dense)
    return _resample(s_dense, dense, first, second, position, bool(closed), knots=knots,
                     stamps=stamps)


def check_waypoints(points: np.ndarray, stamps: np.ndarray | None) -> None:
    """Refuse waypoints no smooth path can follow (one ``UsageError`` line, the point named)."""
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 2:
        raise UsageError(f'a path needs at least 2 waypoints (x, y), got {len(points)}')
    if len(points) > MAX_POINTS:
        raise UsageError(f'a path of {len(points):,} waypoints is more than {MAX_POINTS:,}')
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if bad.size:
        raise UsageError(f'waypoint {bad[0]} is not finite: {points[bad[0]].tolist()}')
    steps = np.diff(points, axis=0)
    lengths = np.hypot(*steps.T)
    scale = max(float(np.ptp(points, axis=0).max()), 1e-300)
    repeated = np.flatnonzero(lengths <= 1e-9 * scale)
    if repeated.size:
        raise UsageError(f'waypoints {repeated[0]} and {repeated[0] + 1} are the same point '
                         f'{points[repeated[0]].tolist()}')
    headings = np.arctan2(steps[:, 1], steps[:, 0])
    turns = np.abs(np.angle(np.exp(1j * np.diff(headings))))
    back = np.flatnonzero(turns > DOUBLING_BACK)
    if back.size:
        raise UsageError(f'the path doubles back at waypoint {back[0] + 1} '
                         f'{points[back[0] + 1].tolist()} (a turn of '
                         f'{math.degrees(turns[back[0]]):.0f} deg in place)')
    if stamps is not None:
        if not np.isfinite(stamps).all() or not (np.diff(stamps) > 0).all():
            raise UsageError('waypoint times must be finite and strictly increasing')


def read_waypoints(file: str) -> tuple[np.ndarray, np.ndarray | None]:
    """
    Read ``x, y [, t]`` rows from a YAML list or a CSV file; returns (points, times or None).

    YAML: a list of ``[x, y]`` or ``[x, y, t]`` (or ``{x:, y:, t:}`` mappings), or a mapping
    with that list under ``points``. CSV: one row each, an optional header line.
    """
    path = Path(file)
    try:
        if not path.is_file():
            raise UsageError(f'trajectory.file {file!r}: not a file')
        if path.stat().st_size > MAX_FILE_BYTES:
            raise UsageError(f'trajectory.file {file!r} is larger than '
                             f'{MAX_FILE_BYTES // 1_000_000} MB')
        text = path.read_text(encoding='utf-8')
    except OSError as error:
        raise UsageError(f'trajectory.file {file!r}: {error.strerror or error}') from None
    except UnicodeDecodeError:
        raise UsageError(f'trajectory.file {file!r} is not UTF-8 text') from None
    if path.suffix.lower() == '.csv':
        rows = [row for row in csv.reader(text.splitlines()) if row and any(c.strip()
                                                                            for c in row)]
        if rows and not _numeric(rows[0][0]):
            rows = rows[1:]
    else:
        rows = _yaml_rows(text, file)
    return _table(rows, file)


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _yaml_rows(text: str, file: str) -> list:
    import yaml

    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise UsageError(f'trajectory.file {file!r} is not valid YAML: '
                         f'{str(error).splitlines()[0]}') from None
    if isinstance(data, dict) and 'points' in data:
        data = data['points']
    if not isinstance(data, list):
        raise UsageError(f'trajectory.file {file!r}: expected a list of [x, y] or [x, y, t] '
                         '(or a mapping with it under points)')
    rows = []
    for row in data:
        if isinstance(row, dict):
            row = [row.get('x'), row.get('y')] + ([row['t']] if 't' in row else [])
        rows.append(row)
    return rows


def _table(rows: list, file: str) -> tuple[np.ndarray, np.ndarray | None]:
    if len(rows) > MAX_POINTS:
        raise UsageError(f'trajectory.file {file!r}: {len(rows):,} waypoints is more than '
                         f'{MAX_POINTS:,}')
    widths = {len(row) if isinstance(row, (list, tuple)) else -1 for row in rows}
    if not rows or len(widths) != 1 or widths.pop() not in (2, 3):
        raise UsageError(f'trajectory.file {file!r}: every waypoint must be x, y or x, y, t')
    try:
        table = np.array([[_number(value) for value in row] for row in rows], dtype=float)
    except (TypeError, ValueError):
        raise UsageError(f'trajectory.file {file!r}: a waypoint is not numbers') from None
    return table[:, :2], (table[:, 2] if table.shape[1] == 3 else None)


def _number(value: Any) -> float:
    if isinstance(value, bool) or value is None:
        raise TypeError('not a number')
    return float(value)


@functools.lru_cache(maxsize=32)
def _curve(shape: str, scale: float, corner_radius: float, file: str, topic: str,
           stamp: tuple) -> Curve:
    if shape == 'lemniscate':
        return lemniscate(scale)
    if shape == 'square':
        return square(scale, corner_radius)
    if shape == 'path':
        from diffdrive_pid.core.plan import plan_points, read_plan  # it imports this module
        points, times = plan_points(read_plan(file, topic))
    else:
        points, times = read_waypoints(file)
    return spline(points, times)


def _file_stamp(params) -> tuple:
    """Return what identifies the file's contents (path, mtime, size) of a file shape."""
    if params.shape not in FILE_SHAPES:
        return ()
    if not params.file:
        raise UsageError('trajectory.shape waypoints needs trajectory.file (YAML or CSV '
                         'of x, y [, t])' if params.shape == 'waypoints' else
                         'trajectory.shape path needs trajectory.file (an MCAP recording '
                         'with a nav_msgs/Path on trajectory.topic)')
    try:
        status = os.stat(params.file)
        return (os.path.abspath(params.file), status.st_mtime_ns, status.st_size)
    except OSError:
        return (params.file,)


def curve(params) -> Curve:
    """Return the ``Curve`` of a scenario's ``trajectory`` section (a geometric shape)."""
    if params.shape in ('lemniscate', 'square') and not params.scale > 0:
        raise UsageError(f'trajectory.scale must be > 0 for the {params.shape}, got '
                         f'{params.scale:g}')
    return _curve(params.shape, float(params.scale), float(params.corner_radius),
                  params.file, params.topic if params.shape == 'path' else '',
                  _file_stamp(params))


@functools.lru_cache(maxsize=32)
def _profile(params, stamp: tuple) -> Profile | None:
    return profile(params, curve(params))


def cached_profile(params) -> Profile | None:
    """Return ``profile(params, curve(params))``, computed once per trajectory and file."""
    return _profile(params, _file_stamp(params))


@dataclass(frozen=True)
class Profile:
    """Arc length and speed at the times of a table (``t`` from 0); held after its end."""

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray

    @property
    def duration(self) -> float:
        """Return the time the profile takes to reach its end [s]."""
        return float(self.t[-1])

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Return ``(s, v)`` at the times ``t`` (held at the end after ``duration``).

        ``v`` is linear within a row and ``s`` its integral (quadratic), so ``ds/dt = v``.
        """
        t = np.clip(t, 0.0, self.duration)
        row = np.clip(np.searchsorted(self.t, t, side='right') - 1, 0, len(self.t) - 2)
        into, span = t - self.t[row], self.t[row + 1] - self.t[row]
        slope = (self.v[row + 1] - self.v[row]) / span
        return (self.s[row] + self.v[row] * into + 0.5 * slope * into ** 2,
                self.v[row] + slope * into)


def profile(params, path: Curve) -> Profile | None:
    """Return the ``trapezoidal`` or ``stamps`` profile of ``params`` (``None``: constant)."""
    if params.profile == 'constant':
        return None
    if params.profile == 'stamps':
        if path.stamps is None:
            raise UsageError('trajectory.profile stamps needs waypoint times (x, y, t rows) '
                             'or pose stamps that differ')
        from scipy.interpolate import PchipInterpolator

        t = path.stamps - path.stamps[0]
        grid = np.linspace(0.0, t[-1], max(MIN_TABLE, len(t) * 50))
        speed = PchipInterpolator(t, path.knots).derivative()(grid)
        # s the integral of the table's (linear) speed, so that Profile.at is consistent
        s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(grid))])
        return Profile(grid, np.minimum(s, path.length), speed)
    return trapezoidal(path, params.v, params.a_max, params.a_lat_max)


def trapezoidal(path: Curve, v_max: float, a_max: float, a_lat_max: float) -> Profile:
    """
    Return the profile from rest to rest under ``v_max``, ``a_max`` and ``a_lat_max``.

    ``v <= v_max``, ``|dv/dt| <= a_max`` and ``v^2 |kappa| <= a_lat_max``.

    The speed limit of each arc-length row, then a forward pass (acceleration) and a backward
    pass (braking) on ``v^2``; times from the mean speed of each row's step.
    """
    s = path.s
    ds = np.diff(s)
    limit = np.minimum(v_max, np.sqrt(a_lat_max / np.maximum(np.abs(path.kappa), 1e-12)))
    squared = limit ** 2
    squared[0] = squared[-1] = 0.0
    for i in range(1, len(s)):
        squared[i] = min(squared[i], squared[i - 1] + 2.0 * a_max * ds[i - 1])
    for i in range(len(s) - 2, -1, -1):
        squared[i] = min(squared[i], squared[i + 1] + 2.0 * a_max * ds[i])
    speed = np.sqrt(squared)
    mean = 0.5 * (speed[1:] + speed[:-1])
    t = np.concatenate([[0.0], np.cumsum(ds / np.maximum(mean, 1e-12))])
    return Profile(t, s.copy(), speed)


def constant_speed_check(params, path: Curve) -> None:
    """Refuse a constant speed whose lateral acceleration passes ``a_lat_max`` somewhere."""
    peak = float(np.max(np.abs(path.kappa)))
    if params.profile == 'constant' and params.v ** 2 * peak > params.a_lat_max * (1 + 1e-9):
        at, needed = float(path.s[np.argmax(np.abs(path.kappa))]), params.v ** 2 * peak
        raise UsageError(f'trajectory: a constant v = {params.v:g} m/s needs {needed:.3g} '
                         f'm/s^2 of lateral acceleration at s = {at:.3g} m (curvature '
                         f'{peak:.3g} 1/m), more than trajectory.a_lat_max = '
                         f'{params.a_lat_max:g}: lower v, widen the curve or use profile: '
                         'trapezoidal')


def duration(params) -> float:
    """Return the time the profile needs to reach the path's end (one lap if closed) [s]."""
    path, found = curve(params), cached_profile(params)
    return path.length / params.v if found is None else found.duration


def geometric_reference(t: np.ndarray, params) -> tuple[np.ndarray, ...]:
    """Return ``(x, y, theta, v, omega)`` of a geometric shape at the times ``t``."""
    # cached: the trajectory node samples one time per tick; a trapezoidal profile's passes
    # are a Python loop over its rows
    path, found = curve(params), cached_profile(params)
    if found is None:
        s, v = params.v * t, np.full_like(t, params.v)
        if not path.closed:
            v = np.where(s < path.length, v, 0.0)
    else:
        laps = np.floor(t / found.duration) if path.closed else np.zeros_like(t)
        s, v = found.at(t - laps * found.duration)
        s = s + laps * path.length
    x, y, theta, kappa = path.at(s)
    return x, y, theta, v, v * kappa


def random_waypoints(seed: int, points: int = 8, step: tuple = (0.7, 1.1),
                     turn: float = math.radians(50.0)) -> np.ndarray:
    """
    Return ``points`` seeded random waypoints (N, 2): a walk from the origin along x.

    Each step is ``U(step)`` m long and turns by ``U(-turn, turn)``: a path a spline through
    them can follow at 1 m/s (the shipped ``config/paths/random_*.yaml`` are these).
    """
    rng = np.random.default_rng(seed)
    heading, out = 0.0, [np.zeros(2)]
    for _ in range(points - 1):
        length = rng.uniform(*step)
        out.append(out[-1] + length * np.array([math.cos(heading), math.sin(heading)]))
        heading += rng.uniform(-turn, turn)
    return np.round(np.array(out), 6)


def path_name(params) -> str:
    """Return a name for a ``trajectory`` section: its shape, or its file's stem."""
    if params.shape in FILE_SHAPES and params.file:
        return Path(params.file).stem
    return params.shape


@dataclass(frozen=True)
class PathEntry:
    """One path of ``sample.paths`` or ``holdout.paths``: its label and trajectory overrides."""

    name: str
    overrides: dict


def path_entries(paths: Any, where: str, folder: Path | None) -> tuple:
    """
    Read a list of paths: shape names, or mappings of ``trajectory`` keys with a ``name``.

    E.g. ``[circle, {name: tight_square, shape: square, corner_radius: 0.2}]``; a relative
    ``file`` is relative to the set file's folder (``core.scenario_set`` validates each).
    """
    if paths is None:
        return ()
    if not isinstance(paths, list) or not paths:
        raise UsageError(f'{where} must be a non-empty list of trajectory shapes or '
                         f'mappings of trajectory keys, got {paths!r:.60}')
    out = []
    for index, path in enumerate(paths):
        entry = f'{where}[{index}]'
        if isinstance(path, str):
            out.append(PathEntry(path, {'trajectory.shape': path}))
            continue
        if not isinstance(path, dict) or 'shape' not in path:
            raise UsageError(f'{entry} must be a shape name or a mapping with shape (and '
                             f'name, trajectory keys), got {path!r:.60}')
        keys = {key: value for key, value in path.items() if key != 'name'}
        if keys.get('file') and folder is not None and not os.path.isabs(str(keys['file'])):
            keys['file'] = str(folder / str(keys['file']))
        name = path.get('name', path['shape'])
        if not isinstance(name, str) or not name.strip():
            raise UsageError(f'{entry}.name must be a non-empty string, got {name!r:.60}')
        out.append(PathEntry(name, {f'trajectory.{key}': value for key, value in keys.items()}))
    names = [path.name for path in out]
    if len(set(names)) != len(names):
        plain = all(isinstance(path, str) for path in paths)
        raise UsageError(f'{where} lists a shape twice' if plain else
                         f'{where} lists a path twice (give each a distinct name)')
    return tuple(out)
