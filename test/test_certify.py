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

"""``certify`` and ``tuner --certify``: one verdict, every number, failed gains never passed."""

import hashlib
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

from diffdrive_pid.core.gains import certified_gains_file, gains_from_parameter_file
from diffdrive_pid.experiments.certification import certification_problem
from in_process import run_cli
import pytest
import yaml

# A small set like robust_default (the realistic preset, masses, wheel radius, start offsets)
SMALL_SET = Path(__file__).resolve().parent / 'data' / 'small_robust_set.yaml'
# Gains robust-tuned on robust_default (tuner --algo abc --scenarios robust_default, seed 0)
ROBUST = {'velocity': {'kp': 7.6233, 'ki': 4.664, 'kd': 0.9659},
          'azimuth': {'kp': 1.7419, 'ki': 7.9316, 'kd': 0.18171}, 'lateral_gain': 0.24693}
# Gains tuned on the paper's ideal loop: far past the realistic robot's delay and limit
NOMINAL = {'velocity': {'kp': 158.51, 'ki': 30.15, 'kd': 3.4},
           'azimuth': {'kp': 51.19, 'ki': 196.89, 'kd': 0.65}}


def run(*args, timeout=300):
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], capture_output=True,
                          text=True, timeout=timeout, env=os.environ.copy())


def write_gains(path, gains):
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': gains}}))
    return path


@pytest.fixture(scope='module')
def small_set():
    return SMALL_SET


def test_robust_gains_pass_with_every_number_in_the_certificate(small_set, tmp_path):
    gains = write_gains(tmp_path / 'gains.yaml', ROBUST)
    result = run('certify', str(gains), '--scenarios', str(small_set), '--plant', 'mujoco')
    assert result.returncode == 0, result.stderr
    assert 'certify: pass' in result.stdout
    certificate = json.loads((tmp_path / 'certificate.json').read_text())
    assert certificate['verdict'] == 'pass' and certificate['failed'] == []
    checks = {check['name']: check for check in certificate['checks']}
    assert set(checks) == {'phase_margin', 'delay_margin', 'gain_margin', 'disk_margin',
                           'holdout_tracked', 'mujoco_tracked', 'saturated_fraction',
                           'peak_torque'}
    assert checks['phase_margin']['value'] >= 30 and checks['delay_margin']['value'] >= 1
    assert 0 < checks['disk_margin']['value'] < 2 and not checks['disk_margin']['required']
    assert checks['holdout_tracked']['value'] == 1.0 and checks['mujoco_tracked']['passed']
    assert certificate['holdout']['scenarios'] == 6
    assert certificate['mujoco_holdout']['outcomes']['tracked'] == 6
    assert certificate['scenario_set']['file_sha256'] == hashlib.sha256(
        small_set.read_bytes()).hexdigest()
    assert certificate['scenario_set']['holdout_seed'] == 7
    assert certificate['code_version']['package'] == '0.1.0'
    assert len(certificate['gains']) == 7 and certificate['gains'][6] == 0.24693
    report = (tmp_path / 'certificate.md').read_text()
    assert report.startswith('# Certificate: PASS') and '| holdout_tracked | 1 | 1 | pass |' \
        in report
    page = (tmp_path / 'certificate.html').read_text()
    assert '<h1>Certificate: PASS</h1>' in page and '<td>holdout_tracked</td>' in page


def test_gains_past_their_margins_fail_one_line_per_check(small_set, tmp_path):
    gains = write_gains(tmp_path / 'gains.yaml', NOMINAL)
    result = run('certify', str(gains), '--scenarios', str(small_set), '-o',
                 str(tmp_path / 'out'))
    assert result.returncode == 1, result.stderr
    certificate = json.loads((tmp_path / 'out' / 'certificate.json').read_text())
    assert certificate['verdict'] == 'fail'
    failed = [line for line in result.stderr.splitlines() if 'failed: ' in line]
    assert len(failed) == len(certificate['failed']) >= 2
    assert any('phase margin' in line for line in failed)
    assert any('tracked' in line for line in failed)
    assert 'Traceback' not in result.stderr
    mujoco = next(c for c in certificate['checks'] if c['name'] == 'mujoco_tracked')
    assert mujoco['passed'] is None and 'not run' in mujoco['text']


@pytest.mark.parametrize('thresholds, message', [
    ({'min_phase_margin_deg': 200}, 'min_phase_margin_deg 200 cannot be met'),
    ({'min_tracked_fraction': 1.5}, 'min_tracked_fraction 1.5 cannot be met'),
    ({'min_phase': 30}, "unknown threshold 'min_phase'"),
    ({'min_disk_margin': 'high'}, 'min_disk_margin must be a finite number'),
])
def test_thresholds_that_cannot_be_met_are_refused(small_set, tmp_path, thresholds, message):
    gains = write_gains(tmp_path / 'gains.yaml', ROBUST)
    (tmp_path / 'thresholds.yaml').write_text(yaml.safe_dump(thresholds))
    result = run_cli('certify', str(gains), '--scenarios', str(small_set), '--thresholds',
                     str(tmp_path / 'thresholds.yaml'))
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert not (tmp_path / 'certificate.json').exists()


def test_a_stricter_threshold_fails_gains_that_passed(small_set, tmp_path):
    gains = write_gains(tmp_path / 'gains.yaml', ROBUST)
    (tmp_path / 'thresholds.yaml').write_text(yaml.safe_dump({'min_disk_margin': 1.5}))
    result = run('certify', str(gains), '--scenarios', str(small_set), '--thresholds',
                 str(tmp_path / 'thresholds.yaml'))
    assert result.returncode == 1
    assert 'failed: disk margin of the worse loop' in result.stderr
    assert '(at least 1.5)' in result.stderr


def test_a_gains_file_with_nan_is_refused(tmp_path):
    gains = dict(ROBUST, velocity={'kp': float('nan'), 'ki': 1.0, 'kd': 0.1})
    result = run('certify', str(write_gains(tmp_path / 'gains.yaml', gains)))
    assert result.returncode == 2 and 'Traceback' not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and 'finite' in result.stderr


def test_the_tuner_never_writes_failed_gains_as_gains_yaml(tmp_path):
    out = tmp_path / 'run'
    result = run('tuner', '--algo', 'abc', '--iterations', '5', '--certify', '--output',
                 str(out))
    assert result.returncode == 1, result.stderr
    assert not (out / 'gains.yaml').exists()
    text = (out / 'gains.uncertified.yaml').read_text()
    assert '# NOT CERTIFIED: ' in text
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['certificate']['verdict'] == 'fail'
    assert summary['gains_file'] == 'gains.uncertified.yaml'
    assert json.loads((out / 'certificate.json').read_text())['verdict'] == 'fail'
    assert '<h1>Certificate: FAIL</h1>' in (out / 'certificate.html').read_text()
    assert 'not certified: ' in result.stderr and 'certificate: fail' in result.stdout


def test_a_robot_without_a_torque_limit_gets_a_certificate_too(tmp_path):
    """No torque limit: the peak torque is reported, and the certificate is valid JSON."""
    gains = write_gains(tmp_path / 'gains.yaml', NOMINAL)
    ideal = tmp_path / 'ideal.yaml'
    ideal.write_text(yaml.safe_dump({'name': 'ideal', 'base': {'preset': 'default'},
                                     'sample': {'size': 1, 'seed': 0, 'paths': ['circle'],
                                                'ranges': {'robot.R': {'scale': [0.98, 1.02]}}},
                                     'holdout': {'size': 2, 'seed': 1}}))
    result = run('certify', str(gains), '--scenarios', str(ideal))
    assert result.returncode in (0, 1), result.stderr
    assert 'Traceback' not in result.stderr
    certificate = json.loads((tmp_path / 'certificate.json').read_text())
    peak = next(c for c in certificate['checks'] if c['name'] == 'peak_torque')
    assert peak['threshold'] is None and 'no torque limit' in peak['text']
    assert '| peak_torque |' in (tmp_path / 'certificate.md').read_text()


def test_the_shipped_certified_gains_pass_today_with_their_certificates_numbers(tmp_path):
    """``config/certified/robust_default`` (``bench/certified_gains.py``) is not stale."""
    gains_file = certified_gains_file()
    shipped = json.loads((gains_file.parent / 'certificate.json').read_text())
    gains = gains_from_parameter_file(gains_file)
    assert certification_problem(gains, gains_file) == ''  # it names these gains and passes
    assert shipped['scenario_set']['name'] == 'robust_default'
    assert shipped['mujoco_holdout']['outcomes']['tracked'] == 64  # made with --plant mujoco
    copy = tmp_path / 'gains.yaml'
    shutil.copy(gains_file, copy)
    result = run('certify', str(copy))  # today's code, on the model
    assert result.returncode == 0, result.stderr
    today = json.loads((tmp_path / 'certificate.json').read_text())
    assert today['verdict'] == 'pass' and today['gains_sha256'] == shipped['gains_sha256']
    values = {check['name']: check['value'] for check in shipped['checks']}
    for check in today['checks']:
        if check['name'] != 'mujoco_tracked':
            assert check['value'] == pytest.approx(values[check['name']], rel=1e-9), check
