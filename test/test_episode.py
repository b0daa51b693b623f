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

"""The batch episode kernel against single runs, the public pieces, its traces and metrics."""

import json
import os
import subprocess
import sys

from diffdrive_pid.core.control import PidPair, wrap_angle
from diffdrive_pid.core.episode import EpisodeRunner, run_episodes, TRACE_KEYS
from diffdrive_pid.core.gains import paper_gains
from diffdrive_pid.core.metrics import DIVERGED_COST, METRIC_KEYS, metrics_from_traces
from diffdrive_pid.core.model import rk4_step
from diffdrive_pid.core.references import reference
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
import numpy as np
import pytest

STABLE = np.array([158.51, 30.15, 3.4, 51.19, 196.89, 0.65])
MODEST = np.array([50.0, 1.0, 0.5, 30.0, 0.0, 0.5])
METRIC_ARRAYS = METRIC_KEYS + ('diverged', 't_diverged', 'cost')


def scenario(preset: str = 'default', **sections):
    """Return a preset with some sections overridden, e.g. ``sampling={'substeps': 2}``."""
    return scenario_from_dict(merge(load_scenario(preset).to_dict(), sections))


def mixed_gains(n: int = 70, seed: int = 0) -> np.ndarray:
    """Return stable, perturbed, published (diverging) and random gains: ``n`` rows."""
    rng = np.random.default_rng(seed)
    rows = [STABLE, MODEST, paper_gains('ga'), paper_gains('abc')]
    rows += list(STABLE * (1 + 0.2 * rng.uniform(-1, 1, (max(0, n // 2 - 4), 6))))
    rows += list(rng.uniform(0, 200, (max(0, n - len(rows)), 6)))
    return np.array(rows[:n])


def assert_same_metrics(a: dict, b: dict) -> None:
    """Assert bitwise equal metric arrays (NaN equals NaN)."""
    for key in METRIC_ARRAYS:
        assert np.array_equal(a[key], b[key], equal_nan=True), key


def simulate(scenario, gains):
    """
    Re-run one episode from the public scalar pieces: PidPair, rk4_step, the reference.

    The sensing (a list of past poses plus the scenario's noise) and the plant's torque limit
    (``np.clip``) are written here again, independently of the kernel.
    """
    pair = PidPair(gains[:6], h=scenario.control_dt, controller=scenario.controller)
    lateral_gain = gains[6] if len(gains) > 6 else scenario.controller.lateral_gain
    packed = scenario.robot.packed()
    ref = reference(scenario.trajectory, scenario.control_times())
    state = tuple(scenario.initial_state_vector())
    substeps = scenario.sampling.substeps
    noise = scenario.sensing_noise()
    delay = scenario.sensing.delay_samples * substeps
    compensate = scenario.controller.delay_compensation == 'reference_time'
    tau_max = scenario.robot.tau_max or np.inf
    poses, rows = [], []
    for k in range(scenario.n_steps + 1):
        for s in range(substeps):
            j = k * substeps + s
            r = max(j - delay, 0) if compensate else j
            x, y, theta = state[:3]
            errors = pair.errors(x, y, theta, ref.x[j], ref.y[j], ref.theta[j])
            poses.append((x, y, theta))
            seen = np.array(poses[max(j - delay, 0)]) + noise[j]
            seen_errors = list(pair.errors(*seen, ref.x[r], ref.y[r], ref.theta[r]))
            if lateral_gain > 0:  # MODEL.md: line of sight from the path frame of sample r
                cross = (-seen_errors[0] * np.sin(ref.theta[r])
                         + seen_errors[1] * np.cos(ref.theta[r]))
                seen_errors[2] = wrap_angle(ref.theta[r] + np.arctan(lateral_gain * cross)
                                            - seen[2])
            torques = np.clip(pair.step(seen_errors[3], seen_errors[2]), -tau_max, tau_max)
            if s == 0:
                rows.append((x, y, theta, ref.x[j], ref.y[j], ref.theta[j], *errors[:3],
                             seen_errors[3], *torques))
                if errors[0] ** 2 + errors[1] ** 2 > 100.0 or not np.isfinite(errors[:3]).all():
                    return np.array(rows)
                if k == scenario.n_steps:
                    return np.array(rows)
            state = rk4_step(*state, torques[0], torques[1], packed, scenario.control_dt)
    raise AssertionError('unreachable')


@pytest.fixture(scope='module')
def circle():
    return EpisodeRunner(load_scenario())


def test_known_episode_values():
    """Regression anchors of the brief (signed e_d): every deployable switch off, as before."""
    batch = EpisodeRunner(scenario(controller={'distance_error': 'signed'})).run(
        [STABLE, MODEST])
    assert batch.record(0)['mse'] == pytest.approx(8.709e-8, rel=1e-3)
    assert batch.record(1)['mse'] == pytest.approx(3.59e-5, rel=1e-2)
    assert not batch.metrics['diverged'].any()
    assert np.array_equal(batch.cost, batch.metrics['mse'])


@pytest.mark.parametrize('preset, shape', [('default', 'circle'), ('default', 'sine'),
                                           ('paper_literal', 'circle')])
def test_a_batch_equals_single_runs(preset, shape):
    runner = EpisodeRunner(load_scenario(preset, shape=shape))
    gains = mixed_gains(70)
    batch = runner.run(gains)  # 70 >= PARALLEL_THRESHOLD: the threaded kernel
    assert batch.metrics['diverged'].any()
    singles = [runner.run(row) for row in gains]  # one row: the serial kernel
    for key in METRIC_ARRAYS:
        stacked = np.concatenate([single.metrics[key] for single in singles])
        assert np.array_equal(batch.metrics[key], stacked, equal_nan=True), key


def test_serial_and_parallel_kernels_agree(circle):
    gains = mixed_gains(80, seed=1)
    serial = circle.run(gains, traces=True, parallel=False)
    parallel = circle.run(gains, traces=True, parallel=True)
    assert_same_metrics(serial.metrics, parallel.metrics)
    for key in TRACE_KEYS:
        assert np.array_equal(serial.traces[key], parallel.traces[key], equal_nan=True), key
    small = circle.run(gains[:3], parallel=True)
    assert_same_metrics(small.metrics, circle.run(gains[:3], parallel=False).metrics)


@pytest.mark.parametrize('sections', [{}, {'trajectory': {'shape': 'sine'}},
                                      {'sampling': {'substeps': 3}},
                                      {'controller': {'distance_error': 'signed'}},
                                      {'initial_state': 'rest'},
                                      {'robot': {'tau_max': 0.25}},
                                      {'controller': {'torque_limit': 0.3,
                                                      'antiwindup_strategy':
                                                          'conditional_integration'}},
                                      {'controller': {'torque_limit': 0.3,
                                                      'antiwindup_strategy': 'back_calculation',
                                                      'derivative_filter_time_constant': 0.02}},
                                      {'sensing': {'pose_noise_stddev': 0.001, 'seed': 3}},
                                      {'sensing': {'yaw_noise_stddev': 0.002, 'delay_samples': 2}},
                                      {'sensing': {'delay_samples': 1},
                                       'sampling': {'substeps': 2}},
                                      {'initial_offset': {'x': 0.03, 'y': -0.02, 'theta': 0.1}},
                                      {'controller': {'lateral_gain': 4.0},
                                       'initial_offset': {'y': 0.05}},
                                      {'controller': {'lateral_gain': 2.0,
                                                      'delay_compensation': 'reference_time'},
                                       'sensing': {'yaw_noise_stddev': 0.002, 'delay_samples': 2},
                                       'sampling': {'substeps': 2},
                                       'initial_offset': {'y': -0.04}},
                                      {'controller': {'delay_compensation': 'reference_time'},
                                       'sensing': {'delay_samples': 3}}])
def test_kernel_equals_the_public_scalar_pieces(sections):
    chosen = scenario(**sections)
    for gains in (STABLE, MODEST, paper_gains('ga'), np.append(MODEST, 6.0)):
        batch = EpisodeRunner(chosen).run(gains, traces=True)
        expected = simulate(chosen, gains)
        recorded = np.column_stack([batch.traces[key][0] for key in TRACE_KEYS[1:]])
        n = expected.shape[0]
        assert np.allclose(recorded[:n], expected, rtol=1e-12, atol=1e-12, equal_nan=True)
        assert np.isnan(recorded[n:]).all()  # nothing is recorded after a divergence


@pytest.mark.parametrize('shape', ['circle', 'sine'])
def test_traces_are_consistent_with_metrics_and_model_md(shape):
    chosen = load_scenario(shape=shape)
    gains = np.array([STABLE, MODEST])
    batch = EpisodeRunner(chosen).run(gains, traces=True)
    tr = batch.traces
    assert set(tr) == set(TRACE_KEYS)
    assert all(tr[key].shape == (2, 501) for key in TRACE_KEYS)
    ref = reference(chosen.trajectory, chosen.sample_times())
    assert np.array_equal(tr['t'][1], chosen.sample_times())
    assert np.array_equal(tr['x_d'][0], ref.x) and np.array_equal(tr['theta_d'][1], ref.theta)
    assert np.array_equal(tr['e_x'], tr['x_d'] - tr['x'])
    assert np.array_equal(tr['e_y'], tr['y_d'] - tr['y'])
    assert np.allclose(tr['e_theta'], np.angle(np.exp(1j * (tr['theta_d'] - tr['theta']))),
                       rtol=0, atol=1e-12)
    along = tr['e_x'] * np.cos(tr['theta']) + tr['e_y'] * np.sin(tr['theta'])
    lateral = -tr['e_x'] * np.sin(tr['theta']) + tr['e_y'] * np.cos(tr['theta'])
    assert np.array_equal(tr['e_d'], along)  # the default distance error is along-track
    m = batch.metrics
    assert np.allclose(m['mse_x'], np.mean(tr['e_x'] ** 2, axis=1), rtol=1e-12)
    assert np.allclose(m['mse_y'], np.mean(tr['e_y'] ** 2, axis=1), rtol=1e-12)
    assert np.allclose(m['mse_theta'], np.mean(tr['e_theta'] ** 2, axis=1), rtol=1e-12)
    assert np.allclose(m['mse_along'], np.mean(along ** 2, axis=1), rtol=1e-12)
    assert np.allclose(m['mse_lateral'], np.mean(lateral ** 2, axis=1), rtol=1e-12)
    eq12 = np.mean(np.hypot(tr['e_x'], tr['e_y']) ** 2 + tr['e_theta'] ** 2, axis=1)
    assert np.allclose(m['mse'], eq12, rtol=1e-12)
    assert np.allclose(m['mse'], m['mse_x'] + m['mse_y'] + m['mse_theta'], rtol=1e-14)
    # the torques are MODEL.md's PID pair and mixing over the recorded errors
    h = chosen.sampling.dt
    for i, row in enumerate(gains):
        u = []
        for (kp, ki, kd), e in ((row[:3], tr['e_d'][i]), (row[3:], tr['e_theta'][i])):
            previous = np.concatenate([[e[0]], e[:-1]])
            u.append(kp * e + ki * np.cumsum(e) * h + kd * (e - previous) / h)
        assert np.allclose(tr['tau_right'][i], u[0] + u[1], rtol=1e-9, atol=1e-12)
        assert np.allclose(tr['tau_left'][i], u[0] - u[1], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize('preset', ['default', 'paper_literal'])
def test_azimuth_error_is_wrapped_in_every_sample(preset):
    """Also in runaway episodes, where theta grows huge (a stale numba cache shows up here)."""
    batch = EpisodeRunner(load_scenario(preset)).run(mixed_gains(60, seed=3), traces=True)
    tr = batch.traces
    finite = np.isfinite(tr['e_theta'])
    assert np.abs(tr['theta'][finite]).max() > 1e3  # some robots spin away
    error = tr['e_theta'][finite]
    assert np.all((error > -np.pi) & (error <= np.pi))
    expected = [wrap_angle(d) for d in (tr['theta_d'] - tr['theta'])[finite]]
    assert np.array_equal(error, expected)


@pytest.mark.parametrize('shape', ['circle', 'sine'])
def test_first_sample_has_zero_error_when_matched(shape):
    batch = EpisodeRunner(load_scenario(shape=shape)).run(mixed_gains(5), traces=True)
    for key in ('e_x', 'e_y', 'e_theta', 'e_d', 'tau_right', 'tau_left'):
        assert np.all(batch.traces[key][:, 0] == 0.0), key
    assert np.all(np.hypot(batch.traces['e_x'], batch.traces['e_y'])[:2, 1] > 0)  # not all 0


def test_metrics_from_traces_equals_the_kernel(circle):
    gains = mixed_gains(12, seed=4)
    batch = circle.run(gains, traces=True)
    assert batch.metrics['diverged'].any() and not batch.metrics['diverged'].all()
    tr = batch.traces
    for i in range(gains.shape[0]):
        n = 501 if not batch.metrics['diverged'][i] else \
            int(round(batch.metrics['t_diverged'][i] / 0.01)) + 1
        applied = np.column_stack([tr['tau_right'][i, :n - 1], tr['tau_left'][i, :n - 1]])
        from_traces = metrics_from_traces(tr['e_x'][i, :n], tr['e_y'][i, :n],
                                          tr['e_theta'][i, :n], tr['theta'][i, :n], 0.01, 5.0,
                                          tr['e_d'][i, :n], applied)
        assert from_traces == batch.record(i)
        if not batch.metrics['diverged'][i]:  # the full (untrimmed) rows give the same
            assert metrics_from_traces(tr['e_x'][i], tr['e_y'][i], tr['e_theta'][i],
                                       tr['theta'][i], 0.01, 5.0, tr['e_d'][i],
                                       applied) == batch.record(i)


def test_metrics_from_traces_equals_the_kernel_with_every_switch_on():
    chosen = scenario('realistic', cost={'effort_weight': 0.1, 'smoothness_weight': 2.0})
    gains = mixed_gains(12, seed=5)
    batch = EpisodeRunner(chosen).run(gains, traces=True)
    tr = batch.traces
    assert batch.metrics['saturated_fraction'].max() > 0
    for i in range(gains.shape[0]):
        n = 501 if not batch.metrics['diverged'][i] else \
            int(round(batch.metrics['t_diverged'][i] / 0.01)) + 1
        applied = np.column_stack([tr['tau_right'][i, :n - 1], tr['tau_left'][i, :n - 1]])
        record = metrics_from_traces(tr['e_x'][i, :n], tr['e_y'][i, :n], tr['e_theta'][i, :n],
                                     tr['theta'][i, :n], 0.01, 5.0, tr['e_d'][i, :n], applied,
                                     chosen.saturation_limit, 0.1, 2.0)
        assert record == batch.record(i)


def test_effort_metrics_by_hand():
    chosen = scenario('realistic', cost={'effort_weight': 0.5, 'smoothness_weight': 3.0})
    batch = EpisodeRunner(chosen).run([MODEST], traces=True)
    record, tr = batch.record(0), batch.traces
    right, left = tr['tau_right'][0, :500], tr['tau_left'][0, :500]
    assert np.all(np.abs(tr['tau_right']) <= 0.25) and np.all(np.abs(tr['tau_left']) <= 0.25)
    assert record['peak_torque'] == pytest.approx(max(np.abs(right).max(), np.abs(left).max()))
    assert record['rms_torque'] == pytest.approx(np.sqrt(np.mean((right ** 2 + left ** 2) / 2)))
    variation = np.abs(np.diff(right)).sum() + np.abs(np.diff(left)).sum()
    assert record['torque_total_variation'] == pytest.approx(variation)
    saturated = np.mean((np.abs(right) >= 0.25) | (np.abs(left) >= 0.25))
    assert record['saturated_fraction'] == pytest.approx(saturated)
    e_d = tr['e_d'][0][tr['e_d'][0] != 0]
    assert record['distance_error_sign_changes'] == np.sum(e_d[1:] * e_d[:-1] < 0)
    effort = 0.5 * np.mean(right ** 2 + left ** 2) + 3.0 * np.mean(np.diff(right) ** 2
                                                                   + np.diff(left) ** 2)
    assert record['effort_cost'] == pytest.approx(effort)
    assert batch.cost[0] == pytest.approx(record['mse'] + effort, rel=1e-12)


def test_sensing_noise_is_common_to_every_candidate_and_seeded():
    noisy = scenario(sensing={'pose_noise_stddev': 0.001, 'yaw_noise_stddev': 0.002})
    first, again = noisy.sensing_noise(), noisy.sensing_noise()
    assert np.array_equal(first, again) and first.shape == (501, 3)
    assert np.std(first[:, :2]) == pytest.approx(0.001, rel=0.1)
    other = scenario(sensing={'pose_noise_stddev': 0.001, 'yaw_noise_stddev': 0.002, 'seed': 1})
    assert not np.array_equal(first, other.sensing_noise())
    runner = EpisodeRunner(noisy)
    twice = runner.run([MODEST, MODEST, STABLE])
    assert twice.cost[0] == twice.cost[1]
    assert np.array_equal(twice.cost, runner.run([MODEST, MODEST, STABLE]).cost)
    assert not np.any(twice.cost == EpisodeRunner(other).run([MODEST, MODEST, STABLE]).cost)


def test_substeps_switch_changes_the_episode_but_not_the_samples():
    one = EpisodeRunner(scenario()).run([STABLE, MODEST], traces=True)
    for substeps in (2, 4):
        chosen = scenario(sampling={'substeps': substeps})
        assert chosen.control_dt == pytest.approx(0.01 / substeps)
        many = EpisodeRunner(chosen).run([STABLE, MODEST], traces=True)
        assert many.traces['x'].shape == (2, 501)
        assert np.array_equal(many.traces['x_d'], one.traces['x_d'])
        assert np.array_equal(many.traces['t'], one.traces['t'])
        assert not np.array_equal(many.traces['x'], one.traces['x'])
        assert not np.any(many.metrics['mse'] == one.metrics['mse'])
        assert not many.metrics['diverged'].any()


def test_initial_state_switch():
    costs = {}
    for name in ('matched', 'v1', 'rest'):
        chosen = scenario(initial_state=name)
        batch = EpisodeRunner(chosen).run([STABLE, MODEST], traces=True)
        assert np.all(batch.traces['e_x'][:, 0] == 0.0)  # always on the start pose
        costs[name] = batch.cost
    v1 = scenario(initial_state='v1').initial_state_vector()
    rest = scenario(initial_state='rest').initial_state_vector()
    matched = scenario().initial_state_vector()
    assert np.allclose(v1[3:], [20.0, 20.0]) and np.array_equal(rest[3:], [0.0, 0.0])
    assert np.allclose(matched[3:], [(1 + 0.1 * 2 * np.pi / 5) / 0.05,
                                     (1 - 0.1 * 2 * np.pi / 5) / 0.05])
    assert not np.any(costs['matched'] == costs['v1'])
    assert not np.any(costs['matched'] == costs['rest'])
    assert not np.any(costs['v1'] == costs['rest'])
    assert np.all(costs['matched'] < costs['rest'])


def test_distance_error_modes_differ():
    costs = [EpisodeRunner(scenario(controller={'distance_error': mode})).run(MODEST).cost[0]
             for mode in ('signed', 'unsigned', 'along')]
    assert len(set(costs)) == 3


@pytest.mark.parametrize('preset', ['default', 'paper_literal'])
@pytest.mark.parametrize('shape', ['circle', 'sine'])
def test_published_gains_diverge(preset, shape):
    runner = EpisodeRunner(load_scenario(preset, shape=shape))
    published = np.array([paper_gains('ga'), paper_gains('abc')])
    batch = runner.run(published, traces=True)
    for i in range(2):
        record = batch.record(i)
        assert record['diverged'] is True
        assert record['t_diverged'] is not None and 0.0 < record['t_diverged'] < 5.0
        assert all(record[key] is None for key in METRIC_KEYS)
    assert np.all(batch.cost >= DIVERGED_COST)
    # the diverged cost ranks below every finite episode and earlier divergence is worse
    everything = runner.run(mixed_gains(40, seed=2))
    finite = ~everything.metrics['diverged']
    t_diverged = everything.metrics['t_diverged'][~finite]
    costs = everything.cost[~finite]
    assert np.min(batch.cost) > np.max(everything.cost[finite], initial=0.0)
    order = np.argsort(t_diverged, kind='stable')
    assert np.all(np.diff(costs[order]) <= 0)
    assert np.unique(t_diverged).size > 2


def test_bad_gains_shape_and_run_episodes():
    runner = EpisodeRunner(load_scenario())
    for columns in (5, 8):
        with pytest.raises(ValueError, match='shape'):
            runner.run(np.zeros((3, columns)))
    assert_same_metrics(run_episodes(load_scenario(), [STABLE]).metrics,
                        runner.run([STABLE]).metrics)


KERNEL_PROBE = """
import json, sys
import numba
import numpy as np
from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.scenario import load_scenario
runner = EpisodeRunner(load_scenario())
threaded = {}
for kind in sys.argv[1:]:
    runner.run(np.tile([50.0, 1.0, 0.5, 30.0, 0.0, 0.5], (2, 1)), parallel=kind == 'parallel')
    try:
        numba.threading_layer()
        threaded[kind] = True
    except ValueError:  # no parallel region has run in this process
        threaded[kind] = False
print(json.dumps(threaded))
"""


def probe_kernels(*kinds):
    """Run the kernels in ``kinds`` order in a fresh process; say which ran threads."""
    done = subprocess.run([sys.executable, '-c', KERNEL_PROBE, *kinds], env=os.environ.copy(),
                          capture_output=True, text=True, timeout=300, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_serial_and_parallel_kernels_keep_their_own_numba_cache_entries():
    """
    One Python function jitted twice shares one cache entry: the kernels would swap.

    In the package's numba cache (warm after ``bootstrap.sh``'s kernel warm-up, which made
    both entries; a cold cache is filled here, serial kernel first): had the two kernels one
    entry, each process would load the same code for both, and one of them would run the
    other's (the probe runs serial first: ``threading_layer`` answers for the whole process).
    """
    assert probe_kernels('serial', 'parallel') == {'serial': False, 'parallel': True}


def cross_track_at_the_end(sections: dict, gains) -> float:
    """Return |n| at the last sample (true pose, reference of now)."""
    tr = EpisodeRunner(scenario(**sections)).run(gains, traces=True).traces
    theta_d = tr['theta_d'][0, -1]
    return abs(-tr['e_x'][0, -1] * np.sin(theta_d) + tr['e_y'][0, -1] * np.cos(theta_d))


def test_the_lateral_gain_steers_the_robot_back_onto_the_path():
    """MODEL.md: without k_lat a 5 cm lateral offset stays; with it the robot converges."""
    offset = {'initial_offset': {'y': 0.05}}
    paper = cross_track_at_the_end(offset, MODEST)
    steered = cross_track_at_the_end(offset, np.append(MODEST, 5.0))
    assert paper > 0.02  # the paper's loop leaves most of it
    assert steered < 0.2 * paper
    # k_lat as the scenario's controller.lateral_gain is the seventh gain
    in_scenario = cross_track_at_the_end({**offset, 'controller': {'lateral_gain': 5.0}}, MODEST)
    assert in_scenario == steered


def test_the_seventh_gain_zero_is_the_paper_loop():
    runner = EpisodeRunner(load_scenario())
    assert_same_metrics(runner.run([np.append(MODEST, 0.0)]).metrics,
                        runner.run([MODEST]).metrics)


def test_reference_time_compensation_removes_the_delay_bias():
    """A pose d samples old against its own reference: the along-track bias goes."""
    gentle = [20.0, 2.0, 1.0, 5.0, 0.5, 0.2]  # MODEST has no delay margin for 2 samples
    delayed = {'sensing': {'delay_samples': 2}}
    none = EpisodeRunner(scenario(**delayed)).run([gentle]).record(0)
    compensated = EpisodeRunner(scenario(
        **delayed, controller={'delay_compensation': 'reference_time'})).run([gentle]).record(0)
    assert none['outcome'] == compensated['outcome'] == 'tracked'
    assert compensated['mse_along'] < 0.01 * none['mse_along']
    assert compensated['mse'] < 0.7 * none['mse']
    # without a delay there is nothing to compensate: the same episode
    assert_same_metrics(
        EpisodeRunner(scenario(controller={'delay_compensation': 'reference_time'})).run(
            [gentle]).metrics, EpisodeRunner(load_scenario()).run([gentle]).metrics)
