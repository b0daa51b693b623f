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

"""The rule-based gains: placed poles, stable margins, no divergence, bounds, the CLIs."""

import json
import os
from pathlib import Path
import subprocess
import sys

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import LATERAL_GAIN_BOUNDS
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.core.scenario_set import load_scenario_set
from diffdrive_pid.tuning.margins import loop_margins, loop_plants, min_margins, path_speed
from diffdrive_pid.tuning.rule import (LATERAL_BANDWIDTH_FRACTION, lateral_rule_gain,
                                       placement_gains, rule_gains, rule_line,
                                       RULE_PHASE_MARGIN, set_rule_gains)
from in_process import run_cli
import numpy as np
import pytest


def run(*args, timeout=120):
    """Run ``python -m diffdrive_pid ARGS``."""
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], capture_output=True,
                          text=True, timeout=timeout, env=os.environ.copy())


def test_placement_puts_the_three_poles_at_minus_w():
    b, a, w = 121.2, 5.45, 17.0
    kp, ki, kd = placement_gains(b, a, w)
    roots = np.roots([1.0, a + b * kd, b * kp, b * ki])
    assert np.allclose(roots, -w, atol=1e-3 * w)


@pytest.mark.parametrize('preset', ['default', 'realistic'])
@pytest.mark.parametrize('shape', ['circle', 'sine'])
def test_rule_gains_are_stable_with_margins_and_track_both_paths(preset, shape):
    scenario = load_scenario(preset, shape=shape)
    rule = rule_gains([scenario])
    margins = loop_margins(scenario, rule.gains)
    assert all(loop['stable'] for loop in margins.values())
    phase, delay = min_margins(margins)
    assert phase >= RULE_PHASE_MARGIN and delay > 0.0
    assert phase == pytest.approx(min(rule.phase_margin_deg.values()))
    assert all(0.0 <= g <= 200.0 for g in rule.gains)
    record = EpisodeRunner(scenario).run([rule.gains]).record(0)
    assert not record['diverged'] and record['mse'] < 2e-3


def test_rule_gains_of_one_path_do_not_diverge_on_the_other():
    circle, sine = (load_scenario(shape=shape) for shape in ('circle', 'sine'))
    rule = rule_gains([circle, sine])
    for scenario in (circle, sine):
        assert min_margins(loop_margins(scenario, rule.gains))[0] >= RULE_PHASE_MARGIN
        assert not EpisodeRunner(scenario).run([rule.gains]).record(0)['diverged']


def test_the_bandwidth_is_the_fastest_that_meets_the_margin():
    scenario = load_scenario(shape='circle')
    b, a = loop_plants(scenario)['azimuth']
    # the azimuth loop with the lateral loop of the rule's k_lat at that bandwidth
    rule = rule_gains([scenario], upper=1e9)
    w = rule.bandwidth_rad_s['azimuth'] * 1.05
    faster = [0.0, 0.0, 0.0, *placement_gains(b, a, w), lateral_rule_gain(w, path_speed(scenario))]
    assert loop_margins(scenario, faster)['azimuth']['phase_margin_deg'] < RULE_PHASE_MARGIN
    # and the paper's loop (no lateral loop)
    rule = rule_gains([scenario], upper=1e9, lateral_fraction=0.0)
    faster = [0.0, 0.0, 0.0, *placement_gains(b, a, rule.bandwidth_rad_s['azimuth'] * 1.05)]
    assert loop_margins(scenario, faster)['azimuth']['phase_margin_deg'] < RULE_PHASE_MARGIN


def test_bounds_limit_the_gains_and_an_impossible_rule_is_a_usage_error():
    scenario = load_scenario(shape='circle')
    narrow = rule_gains([scenario], upper=10.0)
    assert max(narrow.gains) <= 10.0
    assert narrow.bandwidth_rad_s['velocity'] < rule_gains([scenario]).bandwidth_rad_s[
        'velocity']
    with pytest.raises(UsageError, match='the rule finds no bandwidth for the velocity loop'):
        rule_gains([scenario], upper=1e-4)


def test_set_rule_meets_the_sets_constraints_within_its_bounds():
    scenario_set = load_scenario_set('robust_default')
    rule = set_rule_gains(scenario_set)
    lower, upper = scenario_set.bounds
    assert all(lower <= g <= upper for g in rule.gains)
    for scenario in scenario_set.nominal:
        phase, delay = min_margins(loop_margins(scenario, rule.gains))
        assert phase >= scenario_set.constraints['min_phase_margin']
        assert delay >= scenario_set.constraints['min_delay_margin']


def test_evaluate_rule_gains_json_is_the_rule():
    result = run('evaluate', '--rule-gains', '--trajectory', 'sine', '--json')
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    rule = rule_gains([load_scenario(shape='sine')])
    assert data['rule']['gains'] == pytest.approx(list(rule.gains), rel=1e-12)
    assert data['margins']['azimuth']['stable'] and not data['diverged']


def test_tuner_warm_start_rule_scores_the_rule_first(tmp_path):
    out = tmp_path / 'run'
    result = run('tuner', '--algo', 'de', '--evaluations', '40', '--warm-start', 'rule',
                 '--output', str(out))
    assert result.returncode == 0, result.stderr
    summary = json.loads(Path(out / 'summary.json').read_text())
    # the tuner searches the six PID gains (k_lat the preset's): the rule's six for that loop
    rule = rule_gains([load_scenario(shape='circle')], lateral_fraction=None)
    assert summary['settings']['warm_start'] == pytest.approx(list(rule.pid_gains), rel=1e-12)
    rule_cost = EpisodeRunner(load_scenario(shape='circle')).run([rule.pid_gains]).cost[0]
    assert summary['history'][0]['best_cost'] <= rule_cost
    assert 'warm start: the rule' in result.stdout


@pytest.mark.parametrize('args, message', [
    (['--warm-start', 'rule', '1'], 'expected 6 arguments'),
    (['--warm-start', 'a', 'b', 'c', 'd', 'e', 'f'], 'expected six numbers or rule'),
    (['--warm-start', 'rule', '--ros-args', '-p', 'warm_start:=[1.0,2.0,3.0,4.0,5.0,6.0]'],
     'do not mix'),
])
def test_tuner_bad_warm_start_is_one_line_and_exit_2(args, message, tmp_path):
    result = run_cli('tuner', '--algo', 'abc', '--output', str(tmp_path / 'run'), *args)
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and 'Traceback' not in result.stderr


def offset_scenario(preset, shape, **sections):
    """Return the preset's scenario with a 5 cm lateral start offset."""
    return scenario_from_dict(merge(load_scenario(preset, None, shape).to_dict(),
                                    {'initial_offset': {'y': 0.05}, **sections}))


@pytest.mark.parametrize('preset', ['default', 'realistic'])
@pytest.mark.parametrize('shape', ['circle', 'sine'])
def test_k_lat_puts_the_lateral_crossover_a_fraction_below_the_azimuth_bandwidth(preset, shape):
    scenario = load_scenario(preset, shape=shape)
    rule = rule_gains([scenario])
    assert len(rule.gains) == 7 and rule.pid_gains == rule.gains[:6]
    w, v = rule.bandwidth_rad_s['azimuth'], path_speed(scenario)
    assert rule.lateral_gain == pytest.approx(LATERAL_BANDWIDTH_FRACTION * w / v, rel=1e-12)
    assert LATERAL_GAIN_BOUNDS[0] < rule.lateral_gain < LATERAL_GAIN_BOUNDS[1]
    assert rule.bandwidth_rad_s['lateral'] == pytest.approx(LATERAL_BANDWIDTH_FRACTION * w)
    azimuth = loop_margins(scenario, rule.gains)['azimuth']
    assert azimuth['lateral_crossover_rad_s'] == pytest.approx(rule.bandwidth_rad_s['lateral'])
    assert azimuth['phase_margin_deg'] >= RULE_PHASE_MARGIN
    # the lateral loop costs phase, so the azimuth loop is a little slower than without it
    paper_loop = rule_gains([scenario], lateral_fraction=0.0)
    assert paper_loop.lateral_gain == 0.0
    assert paper_loop.pid_gains[:3] == rule.pid_gains[:3]  # the velocity loop is unchanged
    assert 0.8 * paper_loop.bandwidth_rad_s['azimuth'] < w <= paper_loop.bandwidth_rad_s[
        'azimuth']
    assert f'k_lat {rule.lateral_gain:.3g} 1/m' in rule_line(rule)


def test_without_a_fraction_the_rule_keeps_the_scenarios_k_lat():
    scenario = load_scenario(shape='circle')
    assert rule_gains([scenario], lateral_fraction=None).gains == rule_gains(
        [scenario], lateral_fraction=0.0).gains
    steered = scenario_from_dict(merge(scenario.to_dict(), {'controller': {'lateral_gain': 1.5}}))
    rule = rule_gains([steered], lateral_fraction=None)
    assert rule.lateral_gain == 1.5
    assert min_margins(loop_margins(steered, rule.pid_gains))[0] >= RULE_PHASE_MARGIN


def test_the_lateral_rule_gain_is_clipped_to_its_bounds():
    assert lateral_rule_gain(10.0, 2.0) == pytest.approx(LATERAL_BANDWIDTH_FRACTION * 5.0)
    assert lateral_rule_gain(1e4, 1.0) == LATERAL_GAIN_BOUNDS[1]
    assert lateral_rule_gain(10.0, 0.0) == LATERAL_GAIN_BOUNDS[0]  # no path speed, no loop
    assert lateral_rule_gain(10.0, 1.0, 0.5, (0.0, 3.0)) == 3.0
    assert lateral_rule_gain(10.0, 1.0, 0.01, (0.5, 3.0)) == 0.5


@pytest.mark.parametrize('preset', ['default', 'realistic'])
@pytest.mark.parametrize('shape', ['circle', 'sine'])
def test_the_rules_k_lat_brings_a_lateral_offset_back_onto_the_path(preset, shape):
    """
    5 cm to the side at the start: with the rule's k_lat the offset goes, without it stays.

    Measured (cross-track RMS with / without k_lat): default 9.3 / 48.4 mm (circle), 6.0 /
    30.5 mm (sine); realistic 11.7 / 19.5 mm, 19.9 / 34.3 mm. On the realistic sine the slow
    azimuth loop (w2 7 rad/s) lags the sine's changing curvature, and the proportional
    lateral loop leaves about 1 cm of that lag at t_end with or without the start offset.
    """
    scenario = offset_scenario(preset, shape)
    rule = rule_gains([load_scenario(preset, shape=shape)])
    batch = EpisodeRunner(scenario).run([rule.gains, [*rule.pid_gains, 0.0]], traces=True)
    steered, paper = batch.record(0), batch.record(1)
    assert steered['outcome'] == 'tracked'
    assert steered['cross_track_rms'] < 0.7 * paper['cross_track_rms']
    n = np.abs(-batch.traces['e_x'] * np.sin(batch.traces['theta_d'])
               + batch.traces['e_y'] * np.cos(batch.traces['theta_d']))[:, -1]
    if (preset, shape) != ('realistic', 'sine'):
        assert n[0] < 0.001 and n[1] > 0.01  # at t_end: on the path with k_lat, not without
