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

"""``validate``: the model against MuJoCo, open and closed loop, written as a report."""

import json
import re
import subprocess
import sys

from chromium_page import assert_renders, CHROMIUM, self_contained_figures, SKIP_REASON
from diffdrive_pid.core.metrics import OUTCOMES
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.core.scenario_set import load_scenario_set
from diffdrive_pid.experiments.validation import (compare_open_loop, NotCompared, open_loop,
                                                  OpenLoop, tuned_scenarios, Validation,
                                                  with_contact, write_validation)
from diffdrive_pid.physics import episode_runner
from in_process import run_cli
import numpy as np
import pytest


@pytest.fixture(scope='module')
def validation(tmp_path_factory):
    output = tmp_path_factory.mktemp('validate')
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'validate', '--output',
                             str(output), '--json'], capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stderr
    return output, json.loads(result.stdout)


SMALL_SET = 'test/data/small_robust_set.yaml'
# ABC's robust-tuned gains on SMALL_SET (validate --seed 0): they hold its realistic nominal
# scenario (torque limit, delay) and diverge at t = 0.25 s on the default preset, where validate
# once replayed them open loop and ended in a traceback.
SMALL_SET_ROBUST = [200.0, 6.35831855355881, 7.072529692149091, 5.128533348789218, 200.0,
                    4.295025976651913]


def test_open_loop_mujoco_stays_within_millimetres_of_the_model(validation):
    _, data = validation
    for shape in ('circle', 'sine'):
        summary = data['open_loop']['nominal-tuned'][shape]
        assert summary['final_position_difference_m'] < 0.02  # 4.6-5.6 mm measured
        assert summary['max_heading_difference_rad'] < 0.05
        assert summary['scenario'] == 'default' and summary['not_compared'] is None
        robust = data['open_loop_default_contact']['robust-tuned'][shape]
        assert robust['scenario'] == 'robust_default nominal'  # where they were tuned


def test_the_open_loop_runs_each_tuned_set_on_the_scenario_it_was_tuned_for():
    scenario_set = load_scenario_set(SMALL_SET)
    scenarios = tuned_scenarios(scenario_set)
    for index, shape in enumerate(('circle', 'sine')):
        where, scenario = scenarios['nominal-tuned'][shape]
        assert where == 'default' and scenario == load_scenario(shape=shape)
        where, scenario = scenarios['robust-tuned'][shape]
        assert where == 'small_robust nominal' and scenario == scenario_set.nominal[index]
        assert scenario.trajectory.shape == shape


def test_gains_that_diverge_on_the_model_are_a_row_not_compared_in_a_whole_report(tmp_path):
    """Not a traceback: the row says why, validation.json and the report are written whole."""
    nominal = load_scenario_set(SMALL_SET).nominal[0]
    diverging = compare_open_loop('default', load_scenario(shape='circle'), SMALL_SET_ROBUST)
    assert diverging == NotCompared('default', 'these gains diverge on the model at t = 0.25 s')
    compared = compare_open_loop('small_robust nominal', with_contact(nominal, 'stiff'),
                                 SMALL_SET_ROBUST)
    assert isinstance(compared, OpenLoop) and compared.scenario == 'small_robust nominal'
    assert np.all(np.isfinite(compared.mujoco)) and compared.summary()['not_compared'] is None
    validation = Validation(0, 'small_robust', open_loop={'robust-tuned': {
        'circle': compared, 'sine': diverging}})
    report = write_validation(validation, tmp_path).read_text()
    assert ('| robust-tuned gains | stiff | default | sine | not compared: these gains diverge '
            'on the model at t = 0.25 s | n/a | n/a |') in report
    assert (f'| robust-tuned gains | stiff | small_robust nominal | circle | '
            f'{compared.summary()["max_position_difference_m"] * 1e3:.2f} |') in report
    data = json.loads((tmp_path / 'validation.json').read_text())
    assert data['open_loop']['robust-tuned']['sine'] == {
        'scenario': 'default', 'not_compared': 'these gains diverge on the model at t = 0.25 s',
        'max_position_difference_m': None, 'final_position_difference_m': None,
        'max_heading_difference_rad': None, 'final_heading_difference_rad': None}
    assert data['open_loop']['robust-tuned']['circle'] == compared.summary()
    assert (tmp_path / 'report.html').stat().st_size > 1000
    assert (tmp_path / 'open_loop_position_difference.png').stat().st_size > 1000


def test_robust_gains_hold_on_mujoco_and_nominal_ones_lose_more(validation):
    _, data = validation
    rows = {(r['gains_label'], r['scenario'], r['path']): r for r in data['closed_loop']}
    for shape in ('circle', 'sine'):
        for where in ('default', 'robust_default nominal'):
            robust = rows[('robust-tuned', where, shape)]
            assert not robust['mujoco']['diverged'], (where, shape)
            assert robust['mse_ratio'] < 5.0, (where, shape)
        # the paper's idealised gains, at the edge of stability, lose most on MuJoCo's circle
        assert rows[('nominal-tuned', 'default', 'circle')]['mse_ratio'] > \
            rows[('robust-tuned', 'default', 'circle')]['mse_ratio']
        assert rows[('published ABC', 'default', shape)]['model']['diverged']


def test_the_report_holds_what_the_code_computes(validation):
    output, data = validation
    report = (output / 'report.md').read_text()
    for name in ('open_loop_position_difference.png', 'paths_circle.png', 'paths_sine.png'):
        assert (output / name).stat().st_size > 1000
        assert f']({name})' in report
    assert json.loads((output / 'validation.json').read_text()) == data
    gains = data['gains']['robust-tuned']['sine']
    scenario = load_scenario_set('robust_default').nominal[1]
    assert scenario.trajectory.shape == 'sine'
    mujoco = episode_runner(scenario, 'mujoco', threads=1).run([gains]).record(0)
    row = [r for r in data['closed_loop'] if r['gains_label'] == 'robust-tuned'
           and r['scenario'] == 'robust_default nominal' and r['path'] == 'sine'][0]
    assert row['mujoco']['mse'] == pytest.approx(mujoco['mse'], rel=1e-12)
    assert f'{row["mujoco"]["mse"]:.3e}' in report


def test_the_report_page_is_self_contained(validation):
    output, _ = validation
    links = re.findall(r'!\[[^\]]*\]\(([^)]+)\)', (output / 'report.md').read_text())
    assert len(links) >= 3
    figures = [(output / link).read_bytes() for link in links]
    assert self_contained_figures(output / 'report.html') == figures


@pytest.mark.skipif(CHROMIUM is None, reason=SKIP_REASON)
def test_the_report_page_renders_in_chromium(validation):
    output, _ = validation
    figures = len(re.findall(r'!\[', (output / 'report.md').read_text()))
    assert_renders(output / 'report.html', output / 'screenshot.png', figures)


def test_both_mujoco_variants_run_every_gain_set_with_and_without_k_lat(validation):
    _, data = validation
    rows = {(r['gains_label'], r['scenario'], r['path']): r for r in data['closed_loop']}
    labels = {r['gains_label'] for r in data['closed_loop']}
    assert {'rule', 'rule, k_lat 0', 'robust-tuned', 'nominal-tuned'} <= labels
    assert any(label.startswith('robust-tuned, k_lat') for label in labels)
    for row in data['closed_loop']:
        for key in ('model', 'mujoco', 'mujoco_default_contact'):
            assert row[key]['outcome'] in OUTCOMES
        ratio = row['mse_ratio_default_contact']
        if not row['model']['diverged'] and not row['mujoco_default_contact']['diverged']:
            assert ratio == pytest.approx(row['mujoco_default_contact']['mse'] /
                                          row['model']['mse'], rel=1e-12)
        assert row['k_lat'] == (row['gains'][6] if len(row['gains']) > 6 else 0.0)
    for shape in ('circle', 'sine'):
        rule, plain = rows[('rule', 'default', shape)], rows[('rule, k_lat 0', 'default', shape)]
        assert rule['k_lat'] > 0.0 and plain['k_lat'] == 0.0
        assert rule['gains'][:6] == plain['gains'][:6]
        # the soft contact's creep, open loop: far more than the stiff contact's
        soft = data['open_loop_default_contact']['robust-tuned'][shape]
        stiff = data['open_loop']['robust-tuned'][shape]
        assert soft['final_position_difference_m'] > 3 * stiff['final_position_difference_m']
        # closed loop on the creeping plant, lateral feedback holds the path
        assert (rule['mujoco_default_contact']['cross_track_rms'] <
                plain['mujoco_default_contact']['cross_track_rms'])


def test_the_default_contact_rows_are_what_a_fresh_run_gives(validation):
    output, data = validation
    report = (output / 'report.md').read_text()
    row = [r for r in data['closed_loop'] if r['gains_label'] == 'rule'
           and r['scenario'] == 'robust_default nominal' and r['path'] == 'circle'][0]
    scenario = with_contact(load_scenario_set('robust_default').nominal[0], 'default')
    assert scenario.trajectory.shape == 'circle'
    record = episode_runner(scenario, 'mujoco', threads=1).run([row['gains']]).record(0)
    assert row['mujoco_default_contact']['mse'] == pytest.approx(record['mse'], rel=1e-12)
    assert f'{record["mse"]:.3e} ({row["mse_ratio_default_contact"]:.2f})' in report
    assert 'MuJoCo default contact' in report
    for name in ('cross_track_circle.png', 'cross_track_sine.png'):
        assert (output / name).stat().st_size > 1000
        assert f']({name})' in report


def test_open_loop_refuses_diverging_gains():
    with pytest.raises(ValueError, match='do not diverge on the model .these diverge at t = '):
        open_loop(load_scenario(), [100.0, 0.0, 4.5167, 200.0, 0.0, 9.0333])


@pytest.mark.parametrize('argv, message', [
    (['--scenarios', 'no_such_set'], 'no_such_set'),
    (['--seed', '-1'], '--seed must be in'),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, argv, message):
    result = run_cli('validate', '--output', str(tmp_path / 'out'), *argv)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert not (tmp_path / 'out').exists()
