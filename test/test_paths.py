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

"""Paths by their geometry (core.paths): consistent references, profiles and bad input."""

import json
import math
import os
from pathlib import Path

from diffdrive_pid.__main__ import main as dispatch
from diffdrive_pid.core import paths
from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.holdout import path_lines, set_summary
from diffdrive_pid.core.references import reference
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.core.scenario_set import load_scenario_set
import numpy as np
import pytest
import yaml

S_CURVE = [[0, 0], [1, 0], [2, 1], [3, 1], [4, 0]]
LOOP = [[0, 0], [2, 0], [2, 2], [0, 2], [0, 0]]


def scenario(tmp_path=None, points=None, suffix='.yaml', **trajectory):
    """Return the default scenario with ``trajectory`` overrides (waypoints to a file)."""
    if points is not None:
        file = tmp_path / f'points{suffix}'
        if suffix == '.csv':
            file.write_text('x,y' + (',t' if len(points[0]) == 3 else '') + '\n' +
                            ''.join(','.join(map(str, row)) + '\n' for row in points))
        else:
            file.write_text(''.join(f'- {list(row)}\n' for row in points))
        trajectory = dict(trajectory, shape='waypoints', file=str(file))
    return scenario_from_dict(merge(load_scenario().to_dict(), {'trajectory': trajectory}))


SHAPES = {
    'lemniscate': {'shape': 'lemniscate'},
    'lemniscate_trapezoidal': {'shape': 'lemniscate', 'profile': 'trapezoidal', 't_end': 0},
    'square': {'shape': 'square', 'corner_radius': 0.3, 't_end': 6},
    'square_trapezoidal': {'shape': 'square', 'profile': 'trapezoidal', 't_end': 0},
    'waypoints': {'points': S_CURVE},
    'waypoints_loop': {'points': LOOP, 'v': 0.5, 't_end': 0},
    'waypoints_stamps': {'points': [[0, 0, 0], [1, 0, 1.5], [2, 1, 3], [3, 1, 4], [4, 0, 6]],
                         'suffix': '.csv', 'profile': 'stamps', 't_end': 0},
}


@pytest.mark.parametrize('name', SHAPES)
def test_theta_is_the_tangent_and_omega_is_v_kappa(tmp_path, name):
    """Finite differences of the sampled reference give its own theta_d, v_d and omega_d."""
    found = scenario(tmp_path, **SHAPES[name])
    t = np.arange(0.0, found.trajectory.t_end, 1e-4)
    ref = reference(found.trajectory, t)
    dx, dy = np.gradient(ref.x, t), np.gradient(ref.y, t)
    speed = np.hypot(dx, dy)
    moving = speed > 0.05
    # the tangent's direction, where the reference moves
    heading_error = np.angle(np.exp(1j * (np.arctan2(dy, dx) - ref.theta)))
    assert np.abs(heading_error[moving]).max() < 2e-3
    # v_d jumps where a constant profile stops at an open path's end, omega_d = v_d kappa
    # where the square's curvature jumps at its joints: finite differences are off there
    jumps = (np.abs(np.diff(ref.omega, prepend=ref.omega[0])) > 0.05) | (
        np.abs(np.diff(ref.v, prepend=ref.v[0])) > 0.05)
    smooth = ~(np.convolve(jumps, np.ones(5), mode='same') > 0)
    smooth[[0, -1]] = False
    assert np.abs(speed - ref.v)[smooth].max() < 2e-3
    turn_rate = np.gradient(ref.theta, t)
    assert np.abs(turn_rate - ref.omega)[smooth].max() < 1e-2
    assert np.all(np.isfinite(ref.theta)) and np.abs(np.diff(ref.theta)).max() < 0.01


@pytest.mark.parametrize('name', ['lemniscate', 'square', 'waypoints_loop'])
def test_a_closed_path_goes_round_again_continuously(tmp_path, name):
    found = scenario(tmp_path, **dict(SHAPES[name], t_end=0))
    lap = paths.duration(found.trajectory)
    t = np.linspace(0.0, 2.5 * lap, 20001)
    ref = reference(found.trajectory, t)
    assert np.hypot(np.diff(ref.x), np.diff(ref.y)).max() < 1.5 * found.trajectory.v * t[1]
    back = reference(found.trajectory, np.array([0.0, lap]))
    assert abs(back.x[1] - back.x[0]) < 1e-6 and abs(back.y[1] - back.y[0]) < 1e-6
    turning = paths.curve(found.trajectory).turning
    assert back.theta[1] - back.theta[0] == pytest.approx(turning, abs=1e-6)


def test_the_shapes_have_their_size():
    lemniscate = paths.lemniscate(2.0)
    assert lemniscate.x.max() == pytest.approx(2.0, abs=1e-6)  # scale: the half-width
    assert lemniscate.y.max() == pytest.approx(1.0, abs=1e-6)  # a sin p cos p <= a / 2
    assert lemniscate.turning == pytest.approx(0.0, abs=1e-9)  # a figure eight
    side, radius = 2.0, 0.4
    square = paths.square(side, radius)
    assert square.length == pytest.approx(4 * (side - 2 * radius) + 2 * math.pi * radius)
    assert (square.x.min(), square.x.max(), square.y.min(), square.y.max()) == pytest.approx(
        (-1.0, 1.0, 0.0, 2.0), abs=1e-6)
    assert square.turning == pytest.approx(2 * math.pi)
    assert set(np.round(np.unique(np.round(square.kappa, 9)), 9)) == {0.0, 2.5}


def test_t_end_0_is_the_profile_s_time_in_whole_samples(tmp_path):
    found = scenario(tmp_path, shape='square', profile='trapezoidal', t_end=0)
    needed = paths.duration(found.trajectory)
    dt = found.sampling.dt
    assert needed <= found.trajectory.t_end < needed + dt
    assert round(found.trajectory.t_end / dt) * dt == pytest.approx(found.trajectory.t_end)
    ref = reference(found.trajectory, found.sample_times())
    assert ref.v[0] == 0.0 and ref.v[-1] < 0.05  # from rest to rest
    assert ref.v.max() <= found.trajectory.v + 1e-12
    accel = np.diff(ref.v) / dt
    assert np.abs(accel).max() <= found.trajectory.a_max * 1.05


def test_a_trapezoidal_profile_slows_for_curvature(tmp_path):
    found = scenario(tmp_path, shape='square', corner_radius=0.1, v=1.0, profile='trapezoidal',
                     a_max=2.0, a_lat_max=2.0, t_end=0)
    ref = reference(found.trajectory, np.linspace(0, found.trajectory.t_end, 5001))
    lateral = ref.v * np.abs(ref.omega)  # v^2 kappa
    assert lateral.max() <= 2.0 * 1.02
    assert ref.v.max() == pytest.approx(1.0, abs=1e-3)  # full speed on the straights


def test_an_open_path_stops_at_its_end(tmp_path):
    found = scenario(tmp_path, points=[[0, 0], [1, 0]], t_end=3)
    ref = reference(found.trajectory, np.array([0.0, 0.5, 2.0, 3.0]))
    assert ref.x.tolist() == pytest.approx([0.0, 0.5, 1.0, 1.0])
    assert ref.v.tolist() == [1.0, 1.0, 0.0, 0.0] and not ref.omega.any()


def test_the_robot_starts_on_the_reference_and_tracks_every_shape(tmp_path):
    gains = [[50.0, 1.0, 0.5, 30.0, 0.0, 0.5, 2.0]]
    for name, trajectory in SHAPES.items():
        found = scenario(tmp_path, **trajectory)
        start = reference(found.trajectory, 0.0)
        state = found.initial_state_vector()
        assert state[:3].tolist() == [start.x[0], start.y[0], start.theta[0]]
        record = EpisodeRunner(found).run(gains).record(0)
        assert record['outcome'] == 'tracked', (name, record)


@pytest.mark.parametrize('trajectory, message', [
    ({'points': [[0, 0]]}, 'a path needs at least 2 waypoints'),
    ({'points': [[0, 0], [1, 0], [1, 0], [2, 1]]}, 'waypoints 1 and 2 are the same point'),
    ({'points': [[0, 0], [1, float('nan')], [2, 1]]}, 'waypoint 1 is not finite'),
    ({'points': [[0, 0], [1, 0], [0.2, 0.01]]}, 'the path doubles back at waypoint 1'),
    ({'points': [[0, 0, 0], [1, 0, 2], [2, 1, 1]], 'suffix': '.csv', 'profile': 'stamps'},
     'waypoint times must be finite and strictly increasing'),
    ({'points': S_CURVE, 'profile': 'stamps'}, 'profile stamps needs waypoint times'),
    ({'points': [[0, 0], [0.2, 0.5], [0.4, 0]], 'v': 2.0},
     'lower v, widen the curve or use profile: trapezoidal'),
    ({'shape': 'square', 'corner_radius': 0.0}, 'trajectory.corner_radius must be > 0'),
    ({'shape': 'square', 'corner_radius': 0.6}, 'at most half the side'),
    ({'shape': 'square', 'scale': -1.0}, 'trajectory.scale must be > 0 for the square'),
    ({'shape': 'lemniscate', 'v': 0.0}, 'trajectory.v must be > 0 for the lemniscate'),
    ({'shape': 'waypoints'}, 'trajectory.shape waypoints needs trajectory.file'),
    ({'shape': 'waypoints', 'file': '/nonexistent/points.yaml'}, 'not a file'),
    ({'shape': 'circle', 'profile': 'trapezoidal'}, 'the circle keeps its own timing'),
    ({'shape': 'sine', 't_end': 0}, 'trajectory.t_end must be > 0 for the sine'),
    ({'shape': 'square', 'profile': 'sometimes'}, 'trajectory.profile'),
])
def test_bad_paths_are_one_line_usage_errors(tmp_path, trajectory, message):
    with pytest.raises(UsageError, match=None) as raised:
        scenario(tmp_path, **trajectory)
    assert message in str(raised.value) and '\n' not in str(raised.value)


@pytest.mark.parametrize('text, message', [
    ('- [0, 0]\n- [1, yes]\n', 'a waypoint is not numbers'),
    ('points: 3\n', 'expected a list of [x, y]'),
    ('- [0, 0]\n- [1, 0, 2, 3]\n', 'every waypoint must be x, y or x, y, t'),
    ('- [0, 0\n', 'is not valid YAML'),
])
def test_bad_waypoint_files_are_one_line(tmp_path, text, message):
    file = tmp_path / 'bad.yaml'
    file.write_text(text)
    with pytest.raises(UsageError) as raised:
        paths.read_waypoints(str(file))
    assert message in str(raised.value)


@pytest.mark.parametrize('kind, message', [
    ('directory', 'not a file'),
    ('fifo', 'not a file'),  # opening a FIFO would wait for a writer for ever
    ('latin-1', 'is not UTF-8 text'),
    ('binary', 'is not UTF-8 text'),
])
def test_hostile_waypoint_files_are_one_line(tmp_path, kind, message):
    file = tmp_path / 'points.yaml'
    if kind == 'directory':
        file.mkdir()
    elif kind == 'fifo':
        os.mkfifo(file)
    elif kind == 'latin-1':
        file.write_bytes('# caf\xe9\n- [0, 0]\n- [1, 0]\n'.encode('latin-1'))
    else:
        file.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(UsageError) as raised:
        scenario(**{'shape': 'waypoints', 'file': str(file)})
    assert message in str(raised.value) and '\n' not in str(raised.value)


def test_ten_million_waypoints_are_refused_before_they_are_read(tmp_path):
    file = tmp_path / 'huge.csv'
    with open(file, 'w') as out:
        out.write('0,0\n' * 1_100_000)  # 4.4 MB: the size check refuses it unread
    with pytest.raises(UsageError, match='larger than 4 MB'):
        paths.read_waypoints(str(file))
    rows = tmp_path / 'many.csv'
    rows.write_text(''.join(f'{i},0\n' for i in range(paths.MAX_POINTS + 1)))
    with pytest.raises(UsageError, match='waypoints is more than 10,000'):
        paths.read_waypoints(str(rows))


# --- scenario sets across paths ---------------------------------------------------------------

def test_the_shipped_random_paths_are_the_generator_s():
    folder = Path(__file__).resolve().parent.parent / 'config' / 'paths'
    for seed in (1, 2, 3):
        points, times = paths.read_waypoints(str(folder / f'random_{seed}.yaml'))
        assert times is None
        np.testing.assert_array_equal(points, paths.random_waypoints(seed))
    assert not np.array_equal(paths.random_waypoints(1), paths.random_waypoints(2))


def test_any_path_trains_on_some_paths_and_holds_out_others():
    found = load_scenario_set('any_path')
    assert [s.trajectory.shape for s in found.training[:3]] == ['circle', 'sine', 'lemniscate']
    held = [s.trajectory for s in found.holdout[:4]]
    assert [t.shape for t in held] == ['square', 'waypoints', 'waypoints', 'waypoints']
    assert held[0].scale == 1.5 and held[0].corner_radius == 0.3
    assert held[1].file.endswith('config/paths/random_1.yaml') and os.path.isabs(held[1].file)
    assert len(found.training) == 4 * 3 and len(found.holdout) == 8 * 4
    assert found.holdout_labels[1].startswith('random_1 ')
    # the base on each training path, for the margins and the rule
    assert [(s.trajectory.shape, s.trajectory.scale) for s in found.nominal] == [
        ('circle', 1.0), ('sine', 1.0), ('lemniscate', 1.5)]


def test_a_set_names_the_path_of_every_scenario():
    found = load_scenario_set('any_path')
    assert found.training_paths == ['circle', 'sine', 'lemniscate'] * 4
    assert found.holdout_paths == ['square', 'random_1', 'random_2', 'random_3'] * 8
    assert found.nominal_paths == ['circle', 'sine', 'lemniscate']
    assert [paths.path_name(s.trajectory) for s in found.holdout[:4]] == [
        'square', 'random_1', 'random_2', 'random_3']  # a file's stem
    plain = load_scenario_set('robust_default')
    assert plain.training_paths == [s.trajectory.shape for s in plain.training]
    assert {'circle', 'sine'} == set(plain.training_paths)  # explicit scenarios: the shape


def test_the_summary_has_each_path_s_outcomes_and_cross_track_errors():
    records = [{'diverged': False, 'mse': 1.0, 'outcome': 'tracked', 'cross_track_rms': 0.01},
               {'diverged': False, 'mse': 3.0, 'outcome': 'tracked', 'cross_track_rms': 0.03},
               {'diverged': False, 'mse': 2.0, 'outcome': 'lost', 'cross_track_rms': 0.2}]
    summary = set_summary(records, ['square', 'square', 'random_1'])
    assert summary['scenarios'] == 3 and not summary['passed']
    square, random_1 = summary['by_path']['square'], summary['by_path']['random_1']
    assert square['scenarios'] == 2 and square['passed']
    assert square['cross_track_rms_median'] == pytest.approx(0.02)
    assert random_1['outcomes']['lost'] == 1 and not random_1['passed']
    assert path_lines(summary) == [
        'square: 2 scenarios, 100 % tracked, MSE median 2 p90 2.8 worst 3, cross-track RMS '
        'median 20 mm p90 28 mm',
        'random_1: 1 scenarios, 0 % tracked, 100 % lost, MSE median 2 p90 2 worst 2, '
        'cross-track RMS median 200 mm p90 200 mm']
    assert 'by_path' not in set_summary(records, ['circle'] * 3) and path_lines({}) == []
    with pytest.raises(ValueError, match='3 records but 2 path names'):
        set_summary(records, ['a', 'b'])


def test_evaluate_prints_each_path_of_a_set(capsys, tmp_path):
    data = {'name': 'two', 'sample': {'size': 2, 'paths': [
        'circle', {'name': 'small_square', 'shape': 'square', 'scale': 1.2, 't_end': 0,
                   'profile': 'trapezoidal', 'a_lat_max': 1.5}],
        'ranges': {'robot.R': {'scale': [0.95, 1.05]}}}, 'holdout': False}
    (tmp_path / 'set.yaml').write_text(yaml.safe_dump(data))
    args = ('evaluate', '--gains', '50', '1', '0.5', '30', '0', '0.5', '2',
            '--scenarios', str(tmp_path / 'set.yaml'))
    status, out, err = in_process(capsys, *args, '--json')
    assert status == 0, err
    summary = json.loads(out)['summary']
    assert list(summary['by_path']) == ['circle', 'small_square']
    assert [part['scenarios'] for part in summary['by_path'].values()] == [2, 2]
    status, out, err = in_process(capsys, *args)
    lines = out.splitlines()
    assert status == 0 and lines[-2].startswith('    circle: 2 scenarios, ')
    assert lines[-1].startswith('    small_square: 2 scenarios, ')


def write_set(tmp_path, sample_paths, holdout_paths=None):
    data = {'name': 'paths', 'sample': {'size': 1, 'paths': sample_paths,
                                        'ranges': {'robot.R': {'scale': [0.95, 1.05]}}},
            'holdout': {'size': 1, 'seed': 1}}
    if holdout_paths is not None:
        data['holdout']['paths'] = holdout_paths
    path = tmp_path / 'set.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_set_s_waypoint_file_is_relative_to_the_set(tmp_path):
    (tmp_path / 'here.yaml').write_text('- [0, 0]\n- [1, 0]\n- [2, 0.5]\n')
    found = load_scenario_set(write_set(tmp_path, ['circle'], [
        {'name': 'mine', 'shape': 'waypoints', 'file': 'here.yaml'}]))
    assert found.holdout[0].trajectory.file == str(tmp_path / 'here.yaml')
    assert found.training[0].trajectory.shape == 'circle'


@pytest.mark.parametrize('sample_paths, holdout_paths, message', [
    (['circle', {'shape': 'square', 'corner_radius': 0}], None,
     'sample.paths: square: trajectory.corner_radius must be > 0'),
    (['circle', {'name': 'x'}], None, 'must be a shape name or a mapping with shape'),
    ([{'shape': 'square'}, {'shape': 'square'}], None, 'lists a path twice'),
    (['circle'], [{'shape': 'waypoints', 'file': 'missing.yaml'}], 'not a file'),
    (['circle'], [], 'holdout.paths must be a non-empty list'),
])
def test_bad_set_paths_are_one_line(tmp_path, sample_paths, holdout_paths, message):
    with pytest.raises(UsageError) as raised:
        load_scenario_set(write_set(tmp_path, sample_paths, holdout_paths))
    assert message in str(raised.value) and '\n' not in str(raised.value)


# --- through the executables ------------------------------------------------------------------

def in_process(capsys, *args):
    """Run ``python -m diffdrive_pid ARGS`` here; return (status, out, err)."""
    try:
        status = dispatch(list(args))
    except SystemExit as exit_:
        status = exit_.code
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.mark.parametrize('trajectory, message', [
    ({'shape': 'waypoints', 'file': 'one.yaml'}, 'a path needs at least 2 waypoints'),
    ({'shape': 'square', 'corner_radius': 0}, 'trajectory.corner_radius must be > 0'),
    ({'shape': 'lemniscate', 'scale': 0.5}, 'lower v, widen the curve'),
    ({'shape': 'waypoints', 'file': 'huge.csv'}, 'larger than 4 MB'),
    ({'shape': 'path', 'file': 'one.yaml'}, 'is not an MCAP recording'),
])
def test_evaluate_refuses_a_bad_path_in_one_line(capsys, tmp_path, monkeypatch, trajectory,
                                                 message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'one.yaml').write_text('- [0, 0]\n')
    (tmp_path / 'huge.csv').write_text('0,0\n' * 1_100_000)
    (tmp_path / 'c.yaml').write_text(yaml.safe_dump({'trajectory': trajectory}))
    status, out, err = in_process(capsys, 'evaluate', '--gains', '50', '1', '0.5', '30', '0',
                                  '0.5', '--config', 'c.yaml')
    lines = err.strip().splitlines()
    assert status == 2 and out == '' and len(lines) == 1 and message in lines[0], err


def test_evaluate_runs_a_waypoint_path(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'w.csv').write_text('x,y\n0,0\n1,0\n2,1\n3,1\n')
    (tmp_path / 'c.yaml').write_text(yaml.safe_dump({'trajectory': {
        'shape': 'waypoints', 'file': 'w.csv', 'profile': 'trapezoidal', 't_end': 0}}))
    status, out, err = in_process(capsys, 'evaluate', '--gains', '50', '1', '0.5', '30', '0',
                                  '0.5', '2', '--config', 'c.yaml', '--json')
    assert status == 0, err
    record = json.loads(out)
    found = scenario_from_dict(merge(load_scenario().to_dict(), {'trajectory': {
        'shape': 'waypoints', 'file': str(tmp_path / 'w.csv'), 'profile': 'trapezoidal',
        't_end': 0}}))
    expected = EpisodeRunner(found).run([[50, 1, 0.5, 30, 0, 0.5, 2]]).record(0)
    assert record['mse'] == expected['mse'] and record['outcome'] == 'tracked'
