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

"""``reproduce``: the report exists, links its figures, and its numbers are the runs'."""

import os
from pathlib import Path
import re
import subprocess
import sys

from chromium_page import assert_renders, CHROMIUM, self_contained_figures, SKIP_REASON
from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.experiments.html_page import report_files
from diffdrive_pid.tuning.problem import TrackingProblem
from diffdrive_pid.tuning.runs import algorithm_settings, TuningRun
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp('reproduce')
    result = subprocess.run([sys.executable, str(ROOT / 'launch_scripts' / 'reproduce_paper.py'),
                             '--seeds', '2', '--output', str(out)], capture_output=True,
                            text=True, timeout=300, env=os.environ.copy())
    assert result.returncode == 0, result.stderr
    return out, (out / 'report.md').read_text()


def test_figures_linked_and_non_empty(report):
    out, text = report
    links = re.findall(r'!\[[^\]]*\]\(([^)]+)\)', text)
    assert len(links) == 14  # per path: convergence, path, e_x, e_y, e_theta, 2 torques
    for link in links:
        data = (out / link).read_bytes()
        assert data.startswith(b'\x89PNG') and len(data) > 10_000


def test_the_report_page_is_self_contained_and_made_from_the_markdown(report):
    out, text = report
    links = re.findall(r'!\[[^\]]*\]\(([^)]+)\)', text)
    assert self_contained_figures(out / 'report.html') == [(out / link).read_bytes()
                                                           for link in links]
    assert (out / 'report.html').read_text() == report_files(out / 'report.md',
                                                             text)[out / 'report.html']
    assert not [p.name for p in out.iterdir() if p.name.startswith('.')]  # no temps


@pytest.mark.skipif(CHROMIUM is None, reason=SKIP_REASON)
def test_the_report_page_renders_in_chromium(report):
    out, text = report
    check = assert_renders(out / 'report.html', out / 'screenshot.png',
                           len(re.findall(r'!\[[^\]]*\]\(', text)))
    assert all(i['src'].startswith('data:image/png;base64,') for i in check.images)


def test_numbers_are_the_runs(report):
    _, text = report
    scenario = load_scenario(shape='circle')
    problem = TrackingProblem(scenario)
    costs = [TuningRun('abc', algorithm_settings('abc'), seed, problem).run().best_cost
             for seed in range(2)]
    section = text.split('## Circle')[1].split('## Sine')[0]
    row = next(line for line in section.splitlines() if line.startswith('| ABC |'))
    cells = [cell.strip() for cell in row.split('|')]
    assert cells[3] == f'{min(costs):.4e}'  # best
    assert cells[5] == f'{max(costs):.4e}'  # worst


def test_published_gains_reported_diverged(report):
    _, text = report
    published = text.split('## The published gains in this model')[1].split('\n## ')[0]
    rows = [line for line in published.splitlines() if line.startswith('| default')
            or line.startswith('| paper_literal')]
    assert len(rows) == 4
    assert all(row.count('diverged at t =') == 2 for row in rows)
    record = EpisodeRunner(load_scenario('paper_literal', shape='sine')).run(
        [[99.4610, 0.1287, 4.5571, 191.7988, 1.3629, 8.9214]]).record(0)
    assert f'diverged at t = {record["t_diverged"]:.2f} s' in rows[-1]


def test_robustness_table_is_the_core_on_each_plant(report):
    from diffdrive_pid.experiments.paper_report import robustness
    from diffdrive_pid.experiments.runner import scaled_masses
    _, text = report
    section = text.split('## Robustness')[1].split('\n## ')[0]
    circle = section.split('### Circle')[1].split('### Sine')[0]
    rows = [line for line in circle.splitlines() if line.startswith('| ')][1:]
    assert [row.split('|')[1].strip() for row in rows] == [
        'default', 'realistic', 'default, masses 0.8x', 'default, masses 1.2x',
        'realistic, masses 0.8x', 'realistic, masses 1.2x']
    results = robustness('circle', 2, log=lambda line: None)
    gains, records = results['realistic']
    light = scaled_masses(load_scenario('realistic', shape='circle'), 0.8)
    assert light.robot.m == pytest.approx(1.6) and light.robot.Iw == pytest.approx(0.0008)
    assert records['realistic, masses 0.8x'] == EpisodeRunner(light).run([gains]).record(0)
    for row, (plant, record) in zip(rows, records.items()):
        cell = row.split('|')[3].strip()
        if record['diverged']:
            assert cell == f'diverged at {record["t_diverged"]:.2f} s', plant
        else:
            assert cell.startswith(f'MSE {record["mse"]:.3e}; peak '
                                   f'{record["peak_torque"]:.3g} N m'), plant
            assert record['peak_torque'] <= 0.25 or not plant.startswith('realistic')


def test_scenarios_section_compares_nominal_and_robust_tuned_gains(tmp_path):
    from diffdrive_pid.tuning.robust import evaluate_scenarios
    from diffdrive_pid.core.scenario_set import holdout_summary, load_scenario_set
    import yaml
    set_file = tmp_path / 'tiny.yaml'
    set_file.write_text(yaml.safe_dump({
        'name': 'tiny', 'base': {'preset': 'realistic'}, 'bounds': {'upper': 10.0},
        'sample': {'size': 1, 'seed': 2, 'paths': ['circle', 'sine'],
                   'ranges': {'robot.R': {'scale': [0.95, 1.05]}}},
        'holdout': {'size': 2, 'seed': 5}}))
    out = tmp_path / 'report'
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'reproduce', '--seeds', '1',
                             '--scenarios', str(set_file), '--output', str(out)],
                            capture_output=True, text=True, timeout=600, env=os.environ.copy())
    assert result.returncode == 0, result.stderr
    text = (out / 'report.md').read_text()
    section = text.split('## Robust tuning on the scenario set `tiny`')[1].split('\n## ')[0]
    assert (out / 'holdout_mse_tiny.png').read_bytes().startswith(b'\x89PNG')
    rows = {line.split('|')[1].strip(): [c.strip() for c in line.split('|')[2:4]]
            for line in section.splitlines() if line.startswith('| ')}
    gains = [float(g) for g in rows['gains'][1].strip('[]').split(',')]
    assert all(0.0 <= g <= 10.0 for g in gains)  # the set's bounds
    holdout = evaluate_scenarios(load_scenario_set(set_file).holdout, gains)
    summary = holdout_summary(holdout)
    assert rows['held-out diverged'][1] == f'{sum(r["diverged"] for r in holdout)} of 4'
    if summary['mse_median'] is not None:  # 4 significant digits of the gains: 1e-2 relative
        median = float(rows['held-out MSE median / p90 / worst'][1].split(' / ')[0])
        assert median == pytest.approx(summary['mse_median'], rel=2e-2)


def test_bad_seed_count_exit_2():
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'reproduce', '--seeds', '0'],
                            capture_output=True, text=True, timeout=60, env=os.environ.copy())
    assert result.returncode == 2 and '--seeds must be at least 1' in result.stderr
