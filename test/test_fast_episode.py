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

"""The vectorised batch kernel held to ``EpisodeRunner``, scenario by scenario; its pieces."""

import json
import math
from pathlib import Path

from diffdrive_pid.core.control import wrap_angle
from diffdrive_pid.core.episode import _episodes_serial, EpisodeRunner
from diffdrive_pid.core.fast_episode import (atan, BLOCK, divide, FastRunner, NEAR, run_batch,
                                             sincos, SINCOS_LIMIT, turn, wrap)
from diffdrive_pid.core.gains import gains_matrix, paper_gains
from diffdrive_pid.core.metrics import (finalize, OUTCOMES, S_APPLIED, S_SATURATED,
                                        S_SETTLED_SATURATED, S_SETTLED_STEPS, S_SIGN_CHANGES,
                                        SUM_SIZE)
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from numba import njit
import numpy as np
import pytest

STABLE = np.array([158.51, 30.15, 3.4, 51.19, 196.89, 0.65])
# gains that stay off the torque limit of the realistic preset (riding it is chaotic)
GENTLE = (np.array([3.0, 0.3, 0.3, 2.0, 0.1, 0.1]), np.array([10.0, 1.0, 0.5, 5.0, 0.2, 0.1]))
RELATIVE = 1e-9  # the fast kernel's promise on well-conditioned episodes
NUDGE = 1e-12  # m: a start-pose nudge that must change the plain MSE by < 1e-10 relative


def scenario(preset: str = 'default', **sections):
    """Return a preset with some sections overridden, e.g. ``sampling={'substeps': 2}``."""
    return scenario_from_dict(merge(load_scenario(preset).to_dict(), sections))


def nudged(chosen):
    """Return ``chosen`` with its start pose moved ``NUDGE`` m along x."""
    data = chosen.to_dict()
    data['initial_offset']['x'] += NUDGE
    return scenario_from_dict(data)


def mixed_gains(n: int = 60, seed: int = 0) -> np.ndarray:
    """Return stable gains +-20 %, the published (diverging) ones and random ones in [0, 200]."""
    rng = np.random.default_rng(seed)
    rows = [STABLE, paper_gains('ga'), paper_gains('abc')]
    rows += list(STABLE * (1 + 0.2 * rng.uniform(-1, 1, (n // 2, 6))))
    rows += list(rng.uniform(0, 200, (n - len(rows), 6)))
    return np.array(rows)


def gentle_gains(n: int = 40, seed: int = 0) -> np.ndarray:
    """Return the two gentle gain sets +-20 %: ``n`` rows."""
    rng = np.random.default_rng(seed)
    return np.vstack([base * (1 + 0.2 * rng.uniform(-1, 1, (n // 2, 6))) for base in GENTLE])


def with_lateral_gains(gains: np.ndarray, seed: int = 0, high: float = 10.0) -> np.ndarray:
    """Return ``gains`` (N, 6) and a column ``k_lat``: 0 every third row, else U(0, high)."""
    rng = np.random.default_rng(seed)
    lateral = rng.uniform(0.0, high, len(gains))
    lateral[::3] = 0.0
    return np.column_stack([gains, lateral])


def well_conditioned(chosen, gains, plain: dict) -> np.ndarray:
    """Return the episodes that did not diverge and barely move under a ``NUDGE``."""
    moved = EpisodeRunner(nudged(chosen)).run(gains).metrics['mse']
    with np.errstate(invalid='ignore', divide='ignore'):
        change = np.abs(moved / plain['mse'] - 1.0)
    return ~plain['diverged'] & (change < 1e-10)


def assert_matches(fast: dict, plain: dict, well: np.ndarray) -> None:
    """Assert ``fast`` (one scenario's column) within ``RELATIVE`` on ``well``, same divergence."""
    assert set(fast) == set(plain)
    assert np.array_equal(fast['diverged'], plain['diverged'])
    diverged = plain['diverged']
    assert np.array_equal(fast['t_diverged'][diverged], plain['t_diverged'][diverged])
    for key, expected in plain.items():
        if key == 'diverged':
            continue
        got = fast[key][well]
        expected = expected[well]
        assert np.array_equal(np.isnan(got), np.isnan(expected)), key
        finite = ~np.isnan(expected)
        assert np.all(np.abs(got[finite] - expected[finite])
                      <= RELATIVE * np.abs(expected[finite])), key


def assert_same(a: dict, b: dict) -> None:
    """Assert bitwise equal metric arrays (NaN equals NaN)."""
    assert set(a) == set(b)
    for key in a:
        assert np.array_equal(a[key], b[key], equal_nan=True), key


CASES = {
    'default': (scenario(), mixed_gains),
    'paper_literal': (scenario('paper_literal'), mixed_gains),
    'signed': (scenario(controller={'distance_error': 'signed'}), mixed_gains),
    'unsigned': (scenario(controller={'distance_error': 'unsigned'}), mixed_gains),
    'sine': (scenario(trajectory={'shape': 'sine'}), mixed_gains),
    'substeps': (scenario(sampling={'substeps': 2}), mixed_gains),
    'offset': (scenario(initial_offset={'x': 0.03, 'y': -0.02, 'theta': 0.1}), mixed_gains),
    'realistic': (scenario('realistic'), gentle_gains),
    'realistic_stable': (scenario('realistic'), mixed_gains),
    'realistic_signed_delay': (scenario('realistic', controller={'distance_error': 'signed'},
                                        sensing={'delay_samples': 2},
                                        sampling={'substeps': 2}), gentle_gains),
    'realistic_unsigned': (scenario('realistic', controller={'distance_error': 'unsigned'}),
                           gentle_gains),
    # off the start pose and clamped at 0.1 N m, the gentle gains saturate half the time
    'conditional': (scenario(controller={'torque_limit': 0.1,
                                         'antiwindup_strategy': 'conditional_integration'},
                             initial_offset={'x': 0.2, 'theta': 0.5}), gentle_gains),
    'back_calculation': (scenario(controller={'torque_limit': 0.1,
                                              'antiwindup_strategy': 'back_calculation'},
                                  initial_state='rest'), gentle_gains),
    'effort': (scenario('realistic', cost={'effort_weight': 0.1, 'smoothness_weight': 0.01},
                        robot={'c': 0.001, 'k': 0.9}), gentle_gains),
    'clamp_only': (scenario('realistic', controller={'antiwindup_strategy': 'none'}),
                   gentle_gains),
    'plant_only': (scenario(robot={'tau_max': 0.25}, controller={'torque_limit': 0.0}),
                   gentle_gains),
    'plant_below_clamp': (scenario('realistic', controller={'torque_limit': 0.3}),
                          gentle_gains),
    # a yaw noise beyond NEAR / 2 and a turn rate beyond NEAR / (h / 2): sincos, not turn
    'large_yaw_noise': (scenario('realistic', sensing={'yaw_noise_stddev': 0.5}),
                        gentle_gains),
    'circle_50_turns': (scenario(trajectory={'scale': 50.0}), gentle_gains),
    'circle_10_turns': (scenario(trajectory={'scale': 10.0}), mixed_gains),
    'delay_only': (scenario(sensing={'delay_samples': 3}), gentle_gains),
    # converging to the path: the line of sight without and with sensing, reference_time
    # compensation of 1-3 samples, every switch at once, the outcome's thresholds
    'lateral_2': (scenario(controller={'lateral_gain': 2.0}, initial_offset={'y': 0.05}),
                  mixed_gains),
    'lateral_8_sine': (scenario(controller={'lateral_gain': 8.0}, trajectory={'shape': 'sine'},
                                initial_offset={'x': 0.03, 'y': -0.05}), gentle_gains),
    'lateral_8_realistic': (scenario('realistic', controller={'lateral_gain': 8.0},
                                     initial_offset={'y': 0.05}), gentle_gains),
    'compensated_1': (scenario(sensing={'delay_samples': 1},
                               controller={'delay_compensation': 'reference_time'}),
                      gentle_gains),
    'compensated_3_signed': (scenario(sensing={'delay_samples': 3}, sampling={'substeps': 2},
                                      controller={'delay_compensation': 'reference_time',
                                                  'distance_error': 'signed'}), gentle_gains),
    'compensated_2_realistic': (scenario('realistic', sensing={'delay_samples': 2},
                                         controller={'delay_compensation': 'reference_time'}),
                                gentle_gains),
    'compensated_2_unsigned': (scenario('realistic', sensing={'delay_samples': 2},
                                        controller={'delay_compensation': 'reference_time',
                                                    'distance_error': 'unsigned'}),
                               gentle_gains),
    'every_switch': (scenario('realistic', sensing={'delay_samples': 2},
                              controller={'delay_compensation': 'reference_time',
                                          'lateral_gain': 4.0},
                              initial_offset={'x': 0.02, 'y': -0.04}), gentle_gains),
    'lost': (scenario(controller={'lateral_gain': 1.0}, initial_offset={'y': 0.1},
                      cost={'settle_time': 0.5, 'lost_distance': 0.03}), gentle_gains),
}


@pytest.mark.parametrize('case', sorted(CASES))
def test_fast_kernel_matches_episode_runner(case):
    chosen, make_gains = CASES[case]
    gains = make_gains()
    fast = FastRunner(chosen).run(gains)
    assert all(value.shape == (len(gains), 1) for value in fast.values())
    plain = EpisodeRunner(chosen).run(gains).metrics
    well = well_conditioned(chosen, gains, plain)
    assert_matches({key: value[:, 0] for key, value in fast.items()}, plain, well)
    if case in ('paper_literal', 'unsigned', 'realistic_unsigned', 'compensated_2_unsigned'):
        assert plain['diverged'].all()  # eq 11's unsigned e_d cannot brake
    elif case != 'realistic_stable':  # riding the torque limit, most of those are chaotic
        assert well.sum() >= len(gains) // 3
    if make_gains is mixed_gains and chosen.robot.tau_max == 0:  # diverging episodes too
        assert plain['diverged'][1:3].all() and plain['diverged'].sum() >= 10


def test_one_call_runs_many_different_scenarios():
    masses = [scenario(robot={'m': 2.0 * factor}) for factor in (0.8, 1.2)]
    offsets = [scenario(initial_offset={'x': 0.05, 'y': -0.03, 'theta': 0.2}),
               scenario(trajectory={'shape': 'sine'}, initial_offset={'theta': -0.15})]
    sensed = [scenario('realistic', sensing={'seed': seed}, robot={'m': m})
              for seed, m in ((1, 1.6), (2, 2.4))]
    modes = [scenario('paper_literal'), scenario(controller={'distance_error': 'signed'},
                                                 cost={'effort_weight': 0.5})]
    chosen = masses + offsets + sensed + modes
    gains = np.vstack([mixed_gains(40, seed=2), gentle_gains(20, seed=3)])
    fast = run_batch(chosen, gains)
    assert all(value.shape == (len(gains), len(chosen)) for value in fast.values())
    for s, one in enumerate(chosen):
        plain = EpisodeRunner(one).run(gains).metrics
        column = {key: value[:, s] for key, value in fast.items()}
        assert_matches(column, plain, well_conditioned(one, gains, plain))
    # the columns differ: each scenario was run with its own parameters
    assert len({float(np.nansum(fast['mse'][:, s])) for s in range(len(chosen))}) == len(chosen)


def test_a_lane_does_not_depend_on_its_block_serial_equals_threaded():
    chosen = [scenario(), scenario('realistic'), scenario(robot={'m': 1.7}),
              scenario('realistic', sensing={'seed': 4, 'yaw_noise_stddev': 0.02})]
    gains = np.vstack([mixed_gains(2 * BLOCK + 5, seed=4), gentle_gains(20, seed=5)])
    runner = FastRunner(chosen)
    batch = runner.run(gains)
    assert_same(batch, runner.run(gains, parallel=False))
    order = np.random.default_rng(6).permutation(len(gains))
    shuffled = runner.run(gains[order])
    assert_same({key: value[order] for key, value in batch.items()}, shuffled)
    for rows in ([0], [len(gains) - 1], list(range(BLOCK - 1)), list(range(3, BLOCK + 4))):
        part = runner.run(gains[rows], parallel=len(rows) > 1)
        assert_same({key: value[rows] for key, value in batch.items()}, part)


def test_one_call_mixes_lateral_gains_compensation_and_outcome_thresholds():
    offset = {'x': 0.02, 'y': 0.05}
    lateral = [scenario(controller={'lateral_gain': k}, initial_offset=offset)
               for k in (0.0, 2.0, 8.0)]
    compensated = [scenario('realistic', sensing={'delay_samples': 2},
                            controller={'delay_compensation': 'reference_time',
                                        'lateral_gain': k}, initial_offset=offset)
                   for k in (0.0, 4.0)]
    delayed = [scenario(sensing={'delay_samples': 2}, controller={'lateral_gain': 3.0}),
               scenario(controller={'lateral_gain': 2.0}, initial_offset={'y': 0.1},
                        cost={'settle_time': 0.5, 'lost_distance': 0.03,
                              'max_saturated_fraction': 0.2})]
    chosen = lateral + compensated + delayed
    runner = FastRunner(chosen)
    assert len(runner.groups) == 4  # the lateral gain is a row, not a group
    six = np.vstack([mixed_gains(30, seed=14), gentle_gains(30, seed=15)])
    seven = with_lateral_gains(gentle_gains(60, seed=16), seed=17)
    rms = {}
    for gains in (six, seven):
        fast = runner.run(gains)
        for s, one in enumerate(chosen):
            plain = EpisodeRunner(one).run(gains).metrics
            column = {key: value[:, s] for key, value in fast.items()}
            assert_matches(column, plain, well_conditioned(one, gains, plain))
        assert {OUTCOMES[code] for code in fast['outcome'].ravel()} >= {'tracked', 'lost'}
        rms[gains.shape[1]] = [float(np.nansum(fast['cross_track_rms'][:, s]))
                               for s in range(len(chosen))]
    assert len(set(rms[6])) == len(chosen)  # six gains: each scenario's own k_lat
    # seven: the row's k_lat, whatever the scenario's (the first three differ in it alone)
    assert rms[7][0] == rms[7][1] == rms[7][2] and rms[7][3] == rms[7][4]
    assert len(set(rms[7])) == 4


def test_lanes_of_any_lateral_gain_do_not_depend_on_their_block():
    chosen = [scenario(controller={'lateral_gain': 2.0}),
              scenario('realistic', sensing={'delay_samples': 2},
                       controller={'delay_compensation': 'reference_time'})]
    gains = with_lateral_gains(np.vstack([mixed_gains(BLOCK + 5, seed=18),
                                          gentle_gains(20, seed=19)]), seed=20)
    runner = FastRunner(chosen)
    batch = runner.run(gains)
    assert_same(batch, runner.run(gains, parallel=False))
    order = np.random.default_rng(21).permutation(len(gains))
    assert_same({key: value[order] for key, value in batch.items()}, runner.run(gains[order]))
    for rows in ([0], [1], list(range(3, BLOCK + 4))):  # k_lat 0 alone, > 0 alone, mixed
        part = runner.run(gains[rows], parallel=len(rows) > 1)
        assert_same({key: value[rows] for key, value in batch.items()}, part)


def test_outcomes_under_every_switch_are_the_plain_kernels_limit_cycles_too():
    chosen, make_gains = CASES['every_switch']  # the torque limit with its anti-windup
    gains = make_gains()
    fast = FastRunner(chosen).run(gains)
    plain = EpisodeRunner(chosen).run(gains).metrics
    assert np.array_equal(fast['outcome'][:, 0], plain['outcome'])
    assert {OUTCOMES[code] for code in plain['outcome']} == {'tracked', 'lost', 'limit_cycle'}
    for key in ('cross_track_rms', 'cross_track_max'):
        assert np.allclose(fast[key][:, 0], plain[key], rtol=RELATIVE, atol=0.0), key


def plain_sums(chosen, gains) -> tuple[np.ndarray, np.ndarray]:
    """Return the plain kernel's raw sums and diverged indices (``EpisodeRunner.run``'s call)."""
    runner = EpisodeRunner(chosen)
    matrix = gains_matrix(gains, chosen.controller.lateral_gain)
    sums = np.zeros((len(matrix), SUM_SIZE))
    diverged_index = np.empty(len(matrix), dtype=np.int64)
    _episodes_serial(matrix, runner.ref_x, runner.ref_y, runner.ref_theta, runner.initial,
                     runner.params, chosen.control_dt, chosen.sampling.substeps, runner.mode,
                     chosen.n_steps, runner.settings, chosen.robot.tau_max,
                     chosen.saturation_limit, runner.noise, chosen.delay_steps,
                     chosen.sensing.active, runner.compensate, *chosen.settle_indices, False,
                     np.full((1, 1, 12), np.nan), sums, diverged_index)
    return sums, diverged_index


def test_every_lane_leaves_the_plain_kernels_sums_diverged_ones_too():
    counts = [S_APPLIED, S_SETTLED_STEPS]
    sensed = scenario(sensing={'delay_samples': 2, 'pose_noise_stddev': 0.0005},
                      sampling={'substeps': 2}, cost={'settle_time': 0.03},
                      controller={'delay_compensation': 'reference_time', 'lateral_gain': 3.0})
    limited = ('every_switch', 'conditional')  # a torque limit: nothing diverges
    for name in ('default', 'lateral_2', 'compensated_1', 'sensed') + limited:
        chosen = sensed if name == 'sensed' else CASES[name][0]
        gains = np.vstack([mixed_gains(40, seed=22), gentle_gains(24, seed=23)])
        fast, fast_index, rerun = FastRunner(chosen).kernel_sums(gains)
        kept = ~rerun[0]  # runaway angles are the plain kernel's to run
        assert kept.sum() >= 30, name
        plain, plain_index = plain_sums(chosen, gains[kept])
        fast, fast_index, gains = fast[0][kept], fast_index[0][kept], gains[kept]
        assert np.array_equal(fast_index, plain_index), name
        assert np.array_equal(fast[:, counts], plain[:, counts]), name
        steps = np.where(plain_index < 0, chosen.n_steps, plain_index) * chosen.sampling.substeps
        assert np.array_equal(plain[:, S_APPLIED], steps)
        assert np.array_equal(plain[:, S_SETTLED_STEPS],
                              np.maximum(0, steps - chosen.settle_indices[1]))
        diverged = plain_index >= 0
        assert diverged.any() or name in limited
        well = diverged | well_conditioned(chosen, gains, EpisodeRunner(chosen).run(gains).metrics)
        exact = [S_SATURATED, S_SETTLED_SATURATED, S_SIGN_CHANGES]
        assert np.array_equal(fast[well][:, exact], plain[well][:, exact]), name
        assert np.allclose(fast[well], plain[well], rtol=1e-6, atol=0.0), name


def test_runaway_angles_and_huge_references_fall_back_to_the_plain_kernel():
    spun = scenario(initial_offset={'theta': 2.0 * SINCOS_LIMIT})  # beyond sincos' range
    far = scenario(trajectory={'scale': 2e11})  # theta_d beyond 1e12 rad
    gains = mixed_gains(20, seed=7)
    fast = FastRunner([spun, far]).run(gains)
    for s, one in enumerate((spun, far)):
        plain = EpisodeRunner(one).run(gains).metrics
        assert_same({key: value[:, s] for key, value in fast.items()}, plain)


def test_result_keys_are_finalize_keys_and_bad_input_is_refused():
    fast = FastRunner(scenario()).run(STABLE)
    empty = finalize(np.zeros((1, SUM_SIZE)), np.array([-1]), 501, 0.01, 5.0)
    assert set(fast) == set(empty)
    assert fast['mse'].shape == (1, 1) and not fast['diverged'][0, 0]
    with pytest.raises(ValueError):
        FastRunner([scenario(), scenario(sampling={'dt': 0.005})])
    with pytest.raises(ValueError):
        FastRunner([scenario(), scenario(sampling={'substeps': 2})])
    with pytest.raises(ValueError):
        FastRunner([scenario(), scenario(trajectory={'t_end': 4.0})])
    with pytest.raises(ValueError):
        FastRunner([])
    with pytest.raises(ValueError):
        FastRunner(scenario()).run(np.ones((3, 5)))
    with pytest.raises(ValueError):
        FastRunner(scenario()).run(np.ones((3, 8)))
    with pytest.raises(ValueError):
        FastRunner(scenario()).run(np.ones((0, 7)))


SAVED_OUTPUTS = Path(__file__).resolve().parent / 'data' / 'fast_episode_outputs.json'
# the cases whose outputs are saved: every stage variant of the block (plain PID, the
# clamp and each anti-windup, the plant's limit, sensing with every distance-error mode, the
# far-angle paths, a non-ideal robot, substeps) and blocks that mix scenarios
SAVED_CASES = ('default', 'realistic', 'realistic_signed_delay', 'realistic_unsigned',
               'conditional', 'back_calculation', 'effort', 'plant_only', 'large_yaw_noise',
               'circle_50_turns', 'signed', 'clamp_only')


def saved_cases() -> dict:
    """Return ``{name: (scenarios, gains)}`` of the saved outputs (16 gains each)."""
    cases = {name: ([CASES[name][0]], CASES[name][1](16, seed=11)) for name in SAVED_CASES}
    mixed = [scenario(), scenario('realistic', sensing={'seed': 3}), scenario(robot={'m': 1.7}),
             scenario('realistic', controller={'distance_error': 'signed'})]
    cases['mixed_blocks'] = (mixed, np.vstack([mixed_gains(12, seed=12),
                                               gentle_gains(12, seed=13)]))
    return cases


def encoded(metrics: dict) -> dict:
    """Return every metric array as a list of exact hexadecimal floats."""
    return {key: [float(v).hex() for v in np.asarray(value, dtype=float).ravel()]
            for key, value in metrics.items()}


def test_outputs_are_bitwise_the_saved_ones():
    """
    The kernel's outputs on ``saved_cases`` are bit for bit those saved in ``SAVED_OUTPUTS``.

    They were written by the kernel of f51c4b5, before its body was split into stage
    functions: that commit's ``FastRunner`` run on ``saved_cases()``, ``encoded`` and dumped
    as JSON. Any change to the kernel's arithmetic shows here.
    """
    saved = json.loads(SAVED_OUTPUTS.read_text())
    cases = saved_cases()
    assert set(saved) == set(cases)
    for name, (scenarios, gains) in cases.items():
        for parallel in (True, False):
            got = encoded(FastRunner(scenarios).run(gains, parallel=parallel))
            # the keys saved then (not the cross-track metrics and outcome added since)
            assert set(saved[name]) < set(got), name
            assert {key: got[key] for key in saved[name]} == saved[name], (name, parallel)


@njit(cache=True)
def _sincos_many(x):
    sine = np.empty_like(x)
    cosine = np.empty_like(x)
    for i in range(x.shape[0]):
        sine[i], cosine[i] = sincos(x[i])
    return sine, cosine


@njit(cache=True)
def _turn_many(theta, delta):
    sine = np.empty_like(theta)
    cosine = np.empty_like(theta)
    for i in range(theta.shape[0]):
        s, c = sincos(theta[i])
        sine[i], cosine[i] = turn(s, c, delta[i])
    return sine, cosine


@njit(cache=True)
def _divide_many(a, b):
    out = np.empty_like(a)
    reciprocal = 1.0 / b
    for i in range(a.shape[0]):
        out[i] = divide(a[i], b, reciprocal)
    return out


@njit(cache=True)
def _wrap_many(x):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = wrap(x[i])
    return out


@njit(cache=True)
def _wrap_angle_many(x):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = wrap_angle(x[i])
    return out


def test_polynomial_sin_cos_are_within_an_ulp_of_libm():
    x = np.linspace(-math.pi, math.pi, 1_000_001)
    sine, cosine = _sincos_many(x)
    assert np.max(np.abs(sine - np.sin(x))) < 2e-16
    assert np.max(np.abs(cosine - np.cos(x))) < 2e-16
    rng = np.random.default_rng(8)
    for size in (10.0, 1e3, SINCOS_LIMIT):
        x = np.concatenate([np.linspace(-size, size, 400_001), rng.uniform(-size, size, 200_000)])
        sine, cosine = _sincos_many(x)
        for got, expected in ((sine, np.sin(x)), (cosine, np.cos(x))):
            assert np.all(np.abs(got - expected) <= np.spacing(np.abs(expected))), size
            assert np.mean(got != expected) < 0.1  # mostly the correctly rounded value
    tiny = np.array([0.0, -0.0, 1e-300, -5e-324, 1e-9, 2.0 ** -27])
    sine, cosine = _sincos_many(tiny)
    assert np.array_equal(sine, tiny) and np.all(np.signbit(sine) == np.signbit(tiny))
    assert np.array_equal(cosine, np.cos(tiny))
    sine, cosine = _sincos_many(np.array([np.nan, np.inf, -np.inf]))
    assert np.isnan(sine).all() and np.isnan(cosine).all()


def test_turned_sin_cos_are_within_an_ulp_of_libm():
    rng = np.random.default_rng(9)
    theta = rng.uniform(-10.0, 10.0, 500_000)
    turned = theta + rng.uniform(-NEAR, NEAR, 500_000)
    sine, cosine = _turn_many(theta, turned - theta)  # as the kernel turns: exact increments
    assert np.max(np.abs(sine - np.sin(turned))) < 2.3e-16
    assert np.max(np.abs(cosine - np.cos(turned))) < 2.3e-16
    same, _ = _turn_many(theta, np.zeros_like(theta))
    assert np.array_equal(same, _sincos_many(theta)[0])


def test_divide_is_the_correctly_rounded_quotient():
    rng = np.random.default_rng(10)
    a = rng.standard_normal(1_000_000) * np.exp(rng.uniform(-40.0, 40.0, 1_000_000))
    divisors = [0.01, 0.005, 0.03, 0.2, 2.0 * math.pi, 0.0038 ** 2 - 0.0016 ** 2, 3.0, 7.0]
    for b in divisors + list(rng.uniform(0.5, 2.0, 20)):
        assert np.array_equal(_divide_many(a, b), a / b), b
    special = np.array([np.inf, -np.inf, np.nan, 0.0, -0.0])
    got = _divide_many(special, 0.01)
    assert np.array_equal(got, special / 0.01, equal_nan=True)
    assert np.array_equal(np.signbit(got[3:]), [False, True])


def test_wrap_equals_wrap_angle():
    rng = np.random.default_rng(11)
    multiples = np.arange(-20, 21) * math.pi
    x = np.concatenate([np.linspace(-50.0, 50.0, 200_001), multiples,
                        np.nextafter(multiples, np.inf), np.nextafter(multiples, -np.inf),
                        rng.uniform(-1e12, 1e12, 100_000), rng.uniform(-1e6, 1e6, 100_000),
                        [np.nan, np.inf, -np.inf, 0.0, -0.0]])
    assert np.array_equal(_wrap_many(x), _wrap_angle_many(x), equal_nan=True)


@njit(cache=True)
def _atan_many(x):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = atan(x[i])
    return out


@njit(cache=True)
def _libm_atan_many(x):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = math.atan(x[i])
    return out


def test_branch_free_atan_is_within_an_ulp_of_libm():
    rng = np.random.default_rng(12)
    bounds = np.array([0.4375, 0.6875, 1.1875, 2.4375, 2.0 ** 66])  # fdlibm's intervals
    x = np.concatenate([np.linspace(-10.0, 10.0, 2_000_001), rng.uniform(-3.0, 3.0, 500_000),
                        np.geomspace(1e-300, 1e300, 200_001), bounds,
                        np.nextafter(bounds, 0.0), np.nextafter(bounds, np.inf)])
    x = np.concatenate([x, -x])
    got, expected = _atan_many(x), _libm_atan_many(x)
    assert np.all(np.abs(got - expected) <= np.spacing(np.abs(expected)))
    assert np.mean(got != expected) < 0.1  # mostly the correctly rounded value
    tiny = np.array([0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-20, 2.0 ** -28])
    got = _atan_many(tiny)
    assert np.array_equal(got, tiny) and np.array_equal(np.signbit(got), np.signbit(tiny))
    got = _atan_many(np.array([np.inf, -np.inf, 1e308, -1e308, np.nan]))
    assert np.array_equal(got[:4], [math.pi / 2, -math.pi / 2, math.pi / 2, -math.pi / 2])
    assert np.isnan(got[4])
