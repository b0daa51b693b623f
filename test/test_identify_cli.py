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

"""``excite`` and ``identify`` as a user runs them: a recording, a fit, its files, bad input."""

import json
import os
import subprocess
import sys

from chromium_page import assert_renders, CHROMIUM, self_contained_figures, SKIP_REASON
from diffdrive_pid.core.excitation import ExcitationRun, ExcitationSettings
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.core.scenario_set import load_scenario_set
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.excitation_recording import write_excitation
from diffdrive_pid.ros.mcap_ros2 import McapWriter
import numpy as np
import pytest
import yaml

# A MuJoCo robot unlike the base (docs: masses +30 %, yaw inertia -25 %, damping x3), with
# MuJoCo's soft contact: the wheels creep, which the model does not have.
BASE = {'plant': {'contact': 'default'}, 'robot': {'c': 0.001, 'Ic': 0.02}}
TRUTH = {'plant': {'contact': 'default'},
         'robot': {'c': 0.003, 'Ic': 0.02, 'mc': 2.34, 'mw': 0.13, 'm': 2.6, 'I': 0.03375}}


def run(*args, timeout=300):
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], capture_output=True,
                          text=True, timeout=timeout, env=os.environ.copy())


def one_line_error(result, text):
    assert result.returncode == 2, result.stderr
    assert 'Traceback' not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and text in lines[0], result.stderr


@pytest.fixture(scope='module')
def model_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp('excite')
    recording = folder / 'run.mcap'
    result = run('excite', '-o', str(recording), '--duration', '10')
    assert result.returncode == 0, result.stderr
    assert 'excite: 1001 samples of 0.01 s on model' in result.stdout
    return recording


def test_identify_writes_a_config_a_set_and_a_report(model_run, tmp_path):
    out = tmp_path / 'id'
    result = run('identify', str(model_run), '-o', str(out))
    assert result.returncode == 0, result.stderr
    assert '| robot.m | 2 | 2 |' in result.stdout
    scenario = load_scenario(config_file=out / 'identified.yaml')
    assert scenario.robot.m == pytest.approx(2.0, rel=1e-4)
    assert scenario.robot.I == pytest.approx(0.025, rel=1e-4)
    found = json.loads((out / 'identification.json').read_text())
    assert set(found['parameters']) == {'m', 'I', 'c', 'd'}
    assert found['held_out_wheel_speed_rms']['fitted'] < 1e-3
    assert load_scenario_set(out / 'identified_set.yaml').training
    assert (out / 'fit.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert 'Held out' in (out / 'report.md').read_text()
    assert self_contained_figures(out / 'report.html') == [(out / 'fit.png').read_bytes()]


@pytest.mark.skipif(CHROMIUM is None, reason=SKIP_REASON)
def test_the_report_page_renders_in_chromium(model_run, tmp_path):
    out = tmp_path / 'id'
    assert run('identify', str(model_run), '-o', str(out)).returncode == 0
    assert_renders(out / 'report.html', tmp_path / 'screenshot.png', 1)


def test_mujoco_robot_unlike_the_base_is_identified_within_ten_percent(tmp_path):
    truth, base = tmp_path / 'truth.yaml', tmp_path / 'base.yaml'
    truth.write_text(yaml.safe_dump(TRUTH))
    base.write_text(yaml.safe_dump(BASE))
    recording = tmp_path / 'mujoco.mcap'
    result = run('excite', '--plant', 'mujoco', '--config', str(truth), '-o', str(recording))
    assert result.returncode == 0, result.stderr
    result = run('identify', str(recording), '--config', str(base), '-o', str(tmp_path / 'id'),
                 '--json')
    assert result.returncode == 0, result.stderr
    estimates = {k: v['estimate'] for k, v in json.loads(result.stdout)['parameters'].items()}
    robot = TRUTH['robot']
    assert estimates['m'] == pytest.approx(robot['m'], rel=0.1)
    assert estimates['I'] == pytest.approx(robot['I'], rel=0.1)
    assert estimates['c'] == pytest.approx(robot['c'], rel=0.1)
    # d is fitted with the base's chassis mass: the product mc d is what the data hold
    assert estimates['d'] * 1.8 == pytest.approx(robot['mc'] * 0.1, rel=0.1)


def synthetic(path, tau, omega=None, n=400):
    scenario = load_scenario()
    t = np.arange(n) * 0.01
    state = np.zeros((n, 5))
    if omega is not None:
        state[:, 3:5] = omega
    write_excitation(path, ExcitationRun(t, state, np.broadcast_to(tau, (n, 2)).copy(), 0.1,
                                         None), scenario, ExcitationSettings(), 'model')
    return path


@pytest.mark.parametrize('make, text', [
    (lambda p: synthetic(p, np.zeros(2)), 'is not determined by this recording'),
    (lambda p: synthetic(p, np.full(2, 0.05), omega=np.full(2, 3.0)),
     'is not determined by this recording'),
    (lambda p: synthetic(p, np.zeros(2), n=3), '3 samples: identification needs at least 50'),
    (lambda p: synthetic(p, np.array([np.nan, 0.0])), 'samples with non-finite efforts'),
])
def test_recordings_that_determine_nothing_are_refused(tmp_path, make, text):
    one_line_error(run('identify', str(make(tmp_path / 'bad.mcap')), '-o', str(tmp_path / 'o')),
                   text)
    assert not (tmp_path / 'o' / 'identified.yaml').exists()


def test_a_recording_without_the_wheels_is_refused(tmp_path):
    path = tmp_path / 'odom_only.mcap'
    with McapWriter(path) as writer:
        writer.write('/odom', messages.OdometryWriter().message(0, 0.0, 0.0, 0.0, 0.0, 0.0), 1)
    one_line_error(run('identify', str(path)), 'no messages on /joint_states (identification '
                   "needs the wheels' speeds and efforts)")


def test_a_truncated_recording_is_read_up_to_its_cut(model_run, tmp_path):
    from mcap.reader import make_reader
    data = model_run.read_bytes()
    with model_run.open('rb') as stream:  # cut in the middle of the last chunk
        chunks = sorted((index.chunk_start_offset, index.chunk_length)
                        for index in make_reader(stream).get_summary().chunk_indexes)
    assert len(chunks) >= 3  # the excitation writes small chunks by size
    start, length = chunks[-1]
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:start + length // 2])
    result = run('identify', str(cut), '-o', str(tmp_path / 'id'), '--json')
    assert result.returncode == 0, result.stderr
    assert 'warning' in result.stderr and 'Traceback' not in result.stderr
    samples = json.loads(result.stdout)['samples']
    assert 100 < samples['fit'] + samples['held_out'] < 1001


@pytest.mark.parametrize('args, text', [
    (['--duration', '-1'], 'duration must be a finite number > 0'),
    (['--plant', 'gazebo'], "unknown plant 'gazebo'"),
    (['--box', 'nan'], 'box must be a finite number > 0'),
])
def test_excite_refuses_bad_settings(tmp_path, args, text):
    one_line_error(run('excite', '-o', str(tmp_path / 'r.mcap'), *args), text)
    assert not (tmp_path / 'r.mcap').exists()


def test_excite_keeps_an_existing_recording(model_run):
    before = model_run.read_bytes()
    one_line_error(run('excite', '-o', str(model_run)), 'exists: give another name, or '
                   '--overwrite')
    assert model_run.read_bytes() == before


@pytest.mark.parametrize('args, text', [
    (['--params', 'm,mass'], 'choose distinct ones of m, I, c, d, k, Iw'),
    (['--holdout', '1.5'], 'holdout must be in (0, 1)'),
    (['--window', '1'], '--window must be at least 2 samples'),
])
def test_identify_refuses_bad_options(model_run, tmp_path, args, text):
    one_line_error(run('identify', str(model_run), '-o', str(tmp_path / 'o'), *args), text)
