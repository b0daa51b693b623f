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

"""``evaluate``: its table and JSON, ``python -m`` dispatch, and one-line errors for bad input."""

import json
import os
from pathlib import Path
import subprocess
import sys

from diffdrive_pid.__main__ import main as dispatch
from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.gains import paper_gains
from diffdrive_pid.core.scenario import load_scenario
import pytest

ROOT = Path(__file__).resolve().parents[1]
STABLE = ['158.51', '30.15', '3.4', '51.19', '196.89', '0.65']


def evaluate(capsys, *args):
    """Run ``python -m diffdrive_pid evaluate ARGS`` in this process; return (status, out, err)."""
    argv = sys.argv[:]
    try:
        status = dispatch(['evaluate', *args])
    except SystemExit as exit_:
        status = exit_.code
    finally:
        sys.argv = argv  # the dispatcher sets it for the executable
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_json_is_the_core_record(capsys):
    status, out, _ = evaluate(capsys, '--gains', *STABLE, '--trajectory', 'sine', '--json')
    assert status == 0
    record = json.loads(out)
    expected = EpisodeRunner(load_scenario(shape='sine')).run([[float(g) for g in STABLE]])
    assert set(record.pop('margins')) == {'velocity', 'azimuth'}  # test_robust checks them
    assert record == expected.record(0)
    assert set(record) == {'mse_x', 'mse_y', 'mse_theta', 'mse', 'mse_along', 'mse_lateral',
                           'diverged', 't_diverged', 'effort_cost', 'peak_torque', 'rms_torque',
                           'torque_total_variation', 'saturated_fraction',
                           'distance_error_sign_changes', 'cross_track_rms', 'cross_track_max',
                           'outcome'}


def test_table_reports_the_effort_and_the_switches(capsys):
    status, out, _ = evaluate(capsys, '--gains', '3', '0.3', '0.3', '2', '0.1', '0.1',
                              '--preset', 'realistic')
    record = EpisodeRunner(load_scenario('realistic')).run([[3, 0.3, 0.3, 2, 0.1, 0.1]]).record(0)
    assert status == 0
    assert 'tau_max 0.25 N m' in out and 'back_calculation' in out and 'delay 1 sample' in out
    for label, key, form in (('peak torque', 'peak_torque', '.4f'),
                             ('torque total variation', 'torque_total_variation', '.4g'),
                             ('saturated fraction', 'saturated_fraction', '.3f'),
                             ('e_d sign changes', 'distance_error_sign_changes', 'd')):
        line = next(line for line in out.splitlines() if line.strip().startswith(label))
        assert format(record[key], form) in line, label


def test_table_lists_every_mse_and_the_divergence(capsys):
    status, out, _ = evaluate(capsys, '--gains', *STABLE)
    record = EpisodeRunner(load_scenario()).run([[float(g) for g in STABLE]]).record(0)
    assert status == 0
    for label, key in (('e_x', 'mse_x'), ('e_theta', 'mse_theta'), ('total (eq 12)', 'mse'),
                       ('lateral', 'mse_lateral')):
        line = next(line for line in out.splitlines() if line.strip().startswith(label))
        assert line.split()[-1] == f'{record[key]:.4e}'
    status, out, _ = evaluate(capsys, '--paper-gains', 'abc', '--preset', 'paper_literal')
    assert status == 0 and 'DIVERGED at t = 0.09 s' in out and 'distance_error=unsigned' in out


def test_gains_file_and_config_file(capsys, tmp_path):
    gains_file = tmp_path / 'gains.yaml'
    gains_file.write_text('controller:\n  ros__parameters:\n'
                          '    velocity: {kp: 158.51, ki: 30.15, kd: 3.4}\n'
                          '    azimuth: {kp: 51.19, ki: 196.89, kd: 0.65}\n')
    config = tmp_path / 'scenario.yaml'
    config.write_text('sampling: {substeps: 4}\ninitial_state: rest\n')
    status, out, _ = evaluate(capsys, '--gains-file', str(gains_file), '--config', str(config),
                              '--json')
    assert status == 0
    scenario = load_scenario(config_file=config)
    assert scenario.sampling.substeps == 4 and scenario.initial_state == 'rest'
    expected = EpisodeRunner(scenario).run([[float(g) for g in STABLE]]).record(0)
    record = json.loads(out)
    del record['margins']
    assert record == expected


def test_paper_gains_are_tables_3_and_5():
    assert paper_gains('ga') == [99.4610, 0.1287, 4.5571, 191.7988, 1.3629, 8.9214]
    assert paper_gains('abc') == [100.0007, 0.0, 4.5167, 200.0, 0.0, 9.0333]


@pytest.mark.parametrize('args, files, message', [
    (['--gains', '1', '2', '3'], {}, 'expected 6 gains'),
    (['--gains', '1', '2', '3', '4', '5', '6', '7', '8'], {}, 'expected 6 gains'),
    (['--gains', '1', '2', '3', '4', '5', 'nan'], {}, 'kd2 must be finite'),
    (['--gains', '1', '2', '3', '4', '5', 'inf'], {}, 'kd2 must be finite'),
    (['--gains', '1', '-2', '3', '4', '5', '6'], {}, 'ki1 must be >= 0'),
    (['--gains', '1', '2', 'x', '4', '5', '6'], {}, 'kd1 is not a number'),
    (['--paper-gains', 'pso'], {}, "invalid choice: 'pso'"),
    ([], {}, 'one of the arguments --gains --paper-gains --gains-file --rule-gains is required'),
    (['--trajectory', 'triangle'], {}, "unknown trajectory 'triangle'"),
    (['--preset', 'nope'], {}, "unknown preset 'nope'"),
    (['--config', 'missing.yaml'], {}, 'missing.yaml: no such file'),
    (['--config', 'bad.yaml'], {'bad.yaml': 'robot: {R: [1, 2\n'}, 'malformed YAML'),
    (['--config', 'key.yaml'], {'key.yaml': 'robot: {wheelbase: 1}\n'},
     'unknown config key robot.wheelbase'),
    (['--config', 'dt.yaml'], {'dt.yaml': 'sampling: {dt: 0}\n'}, 'sampling.dt must be > 0'),
    (['--config', 'dt.yaml'], {'dt.yaml': 'sampling: {dt: -0.01}\n'}, 'sampling.dt must be > 0'),
    (['--config', 'tend.yaml'], {'tend.yaml': 'trajectory: {t_end: 5.005}\n'},
     'must be a whole number of samples'),
    (['--gains-file', 'g.yaml'], {'g.yaml': 'controller: {}\n'}, 'not a controller parameter'),
    (['--config', 'c.yaml'], {'c.yaml': 'robot: {tau_max: -0.2}\n'},
     'robot.tau_max must be >= 0'),
    (['--config', 'c.yaml'], {'c.yaml': 'controller: {derivative_filter_time_constant: -1}\n'},
     'controller.derivative_filter_time_constant must be >= 0'),
    (['--config', 'c.yaml'], {'c.yaml': 'controller: {tracking_time_constant: -1}\n'},
     'controller.tracking_time_constant must be >= 0'),
    (['--config', 'c.yaml'], {'c.yaml': 'controller: {antiwindup_strategy: clamping}\n'},
     'controller.antiwindup_strategy must be one of'),
    (['--config', 'c.yaml'], {'c.yaml': 'sensing: {delay_samples: 0.5}\n'},
     'sensing.delay_samples must be a whole number'),
    (['--config', 'c.yaml'], {'c.yaml': 'sensing: {delay_samples: -2}\n'},
     'sensing.delay_samples must be >= 0'),
    (['--config', 'c.yaml'], {'c.yaml': 'sensing: {pose_noise_stddev: .nan}\n'},
     'sensing.pose_noise_stddev must be finite'),
])
def test_bad_input_is_one_line_and_status_2(capsys, tmp_path, monkeypatch, args, files,
                                            message):
    monkeypatch.chdir(tmp_path)
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    if not any(a in args for a in ('--gains', '--paper-gains', '--gains-file')) and args:
        args = ['--gains', *STABLE, *args]
    status, out, err = evaluate(capsys, *args)
    assert status == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and 'error:' in lines[0] and message in lines[0], err
    assert out == ''


def test_the_real_process_prints_no_traceback():
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'evaluate', '--gains', '1'],
                            capture_output=True, text=True, timeout=120, env=os.environ.copy())
    assert result.returncode == 2
    assert result.stderr.strip() == ('diffdrive_pid evaluate: error: --gains: expected 6 gains '
                                     '(kp1 ki1 kd1 kp2 ki2 kd2) or 7 (and k_lat), got 1')


@pytest.mark.parametrize('executable', ['evaluate', 'episode', 'excite', 'identify',
                                        'reproduce', 'tuner', 'simulator', 'controller',
                                        'trajectory', 'mujoco_simulator'])
def test_help_names_every_shipped_preset(capsys, executable):
    from diffdrive_pid.core.scenario import presets
    with pytest.raises(SystemExit) as exit_status:
        dispatch([executable, '--help'])
    assert exit_status.value.code == 0
    text = ' '.join(capsys.readouterr().out.split())  # argparse wraps the help
    shipped = sorted(path.stem for path in (ROOT / 'config' / 'presets').glob('*.yaml'))
    assert {'default', 'paper_literal', 'realistic'} <= set(shipped)
    assert presets() == shipped
    assert ' | '.join(shipped) in text, text


def test_unknown_executable_is_named(capsys):
    assert dispatch(['simulate']) == 2
    assert "unknown executable 'simulate'" in capsys.readouterr().err
