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

"""core.identify and core.excitation: the fit recovers a robot, refuses what the data hide."""

from dataclasses import replace

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.excitation import ExcitationSettings, excite, open_loop
from diffdrive_pid.core.identify import (fit, IdentificationError, regressors, WheelRecording,
                                         with_parameters)
from diffdrive_pid.core.plant import ModelPlant
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.experiments.identification import identified_set, identify
import numpy as np
import pytest

TRUTH = {'m': 2.6, 'I': 0.034, 'c': 0.003, 'd': 0.12}


def robot_scenario(**robot):
    base = load_scenario('default').to_dict()
    return scenario_from_dict(merge(base, {'robot': robot}))


def excitation_recording(scenario, settings=ExcitationSettings(duration=12.0)):
    run = excite(ModelPlant(scenario), (0.0, 0.0, 0.0, 0.0, 0.0), settings,
                 scenario.control_dt, scenario.robot.R, scenario.robot.L,
                 scenario.robot.tau_max)
    return run, WheelRecording(run.t, run.state[:, 3:5], run.tau, run.state[:, :3])


@pytest.fixture(scope='module')
def truth_run():
    return excitation_recording(robot_scenario(**TRUTH))


def test_the_excitation_stays_within_its_amplitude_and_box(truth_run):
    run, _ = truth_run
    assert run.stopped is None and len(run.t) == 1201
    assert np.abs(run.tau).max() <= run.amplitude + 1e-12 and run.amplitude == 0.1
    assert np.abs(run.state[:, :2]).max() < ExcitationSettings().box
    u = open_loop(ExcitationSettings(duration=12.0), 0.01, 0.1)
    assert (np.abs(u[:, 0]) > 0).mean() > 0.5 and (np.abs(u[:, 1]) > 0).mean() > 0.5


def test_a_fit_on_the_model_recovers_the_robot_it_was_recorded_on(truth_run):
    _, recording = truth_run
    base = load_scenario('default').robot
    result = fit(recording, base, ('m', 'I', 'c', 'd'))
    for name, value in zip(result.names, result.estimate):
        assert value == pytest.approx(TRUTH[name], rel=1e-3), name
        i = result.names.index(name)
        assert result.low[i] <= value <= result.high[i]
    assert result.condition < 100
    assert np.allclose(np.diag(result.correlation), 1.0)
    fitted = with_parameters(base, result.values())
    assert fitted.I == pytest.approx(TRUTH['I'], rel=1e-3) and fitted.mc == base.mc


def test_the_held_out_part_is_explained_by_the_fit_not_by_the_base(truth_run):
    _, recording = truth_run
    found = identify(recording, load_scenario('default').robot, ('m', 'I', 'c', 'd'))
    assert found.speed_rms['fitted'] < 0.01 * found.speed_rms['base']
    assert found.pose_rms['fitted'] < found.pose_rms['base']
    assert found.split == round(len(recording.t) * 0.7)


def test_the_set_spans_the_intervals_and_loads(tmp_path):
    from diffdrive_pid.core.scenario_set import load_scenario_set
    import yaml
    _, recording = excitation_recording(robot_scenario(**TRUTH))
    found = identify(recording, load_scenario('default').robot, ('m', 'I', 'c'))
    data = identified_set('default', {'robot': {'Ic': 0.0}}, found)
    assert data['base']['overrides']['robot.m'] == pytest.approx(2.6, rel=1e-3)
    assert data['sample']['ranges']['robot.c']['range'][0] >= 0.0
    path = tmp_path / 'set.yaml'
    path.write_text(yaml.safe_dump(data))
    loaded = load_scenario_set(path)
    masses = [s.robot.m for s in loaded.training]
    low, high = data['sample']['ranges']['robot.m']['range']
    assert len(masses) == 8 and all(low <= m <= high for m in masses)


def test_k_and_the_inertias_together_are_refused(truth_run):
    _, recording = truth_run
    with pytest.raises(IdentificationError, match='does not separate|not determined'):
        fit(recording, load_scenario('default').robot, ('m', 'I', 'c', 'k', 'Iw'))


def test_a_straight_run_does_not_determine_the_yaw_inertia():
    scenario = robot_scenario(**TRUTH)
    plant = ModelPlant(scenario)
    state = plant.reset((0.0, 0.0, 0.0, 0.0, 0.0))
    rows, t = [], 0.0
    for k in range(600):
        tau = 0.05 * np.sign(np.sin(k / 40.0))  # the same torque on both wheels
        rows.append((t, *state, tau, tau))
        state = plant.step(tau, tau)
        t += scenario.control_dt
    data = np.array(rows)
    recording = WheelRecording(data[:, 0], data[:, 4:6], data[:, 6:8], data[:, 1:4])
    assert fit(recording, scenario.robot, ('m', 'c')).estimate[0] == pytest.approx(2.6, 1e-3)
    with pytest.raises(IdentificationError, match=r'robot\.I .*the yaw was not excited'):
        fit(recording, scenario.robot, ('m', 'I'))


def test_a_run_that_shows_the_robot_only_at_its_start_is_refused():
    """A tracking run on a circle accelerates only at its start: a block bootstrap sees it."""
    scenario = robot_scenario(**TRUTH)
    n = 1000
    tau = np.zeros((n, 2))
    tau[:40] = np.random.default_rng(1).choice([-0.1, 0.1], size=(40, 2))
    recording = WheelRecording(np.arange(n) * scenario.control_dt, *truth_like(scenario, tau))
    with pytest.raises(IdentificationError, match=r'robot\.m is not determined by this '
                       r'recording \(95 % interval \[.*\], \+-\d+ % of .*only a few parts'):
        fit(recording, scenario.robot)
    # the same torques all along determine it
    recording = WheelRecording(recording.t, *truth_like(scenario, np.tile(tau[:40], (25, 1))))
    assert fit(recording, scenario.robot).estimate[0] == pytest.approx(2.6, 1e-3)


def truth_like(scenario, tau):
    """Return (omega, tau, pose) of the model driven by ``tau``."""
    plant = ModelPlant(scenario)
    states = [plant.reset((0.0, 0.0, 0.0, 0.0, 0.0))]
    states += [plant.step(*tau[k]) for k in range(len(tau) - 1)]
    states = np.array(states)
    return states[:, 3:5], tau, states[:, :3]


def test_the_regressors_hold_for_the_true_parameters(truth_run):
    _, recording = truth_run
    truth = replace(load_scenario('default').robot, **TRUTH)
    columns = regressors(recording, truth, 5).columns
    values = np.array([truth.m, truth.inertia, truth.c, truth.d, truth.k, truth.Iw])
    terms = np.abs(columns * values).max()
    assert np.abs(columns @ values).max() < 1e-3 * terms  # to the trapezoid rule's accuracy


@pytest.mark.parametrize('change, message', [
    (lambda r: r.part(0, 3), '3 samples: identification needs at least 50'),
    (lambda r: WheelRecording(r.t, r.omega,
                              np.where(np.arange(len(r.t))[:, None] == 7, np.nan, r.tau)),
     '1 samples with non-finite efforts'),
    (lambda r: WheelRecording(r.t[::-1].copy(), r.omega, r.tau), 'the stamps do not increase'),
])
def test_bad_recordings_are_one_line_errors(truth_run, change, message):
    _, recording = truth_run
    with pytest.raises(IdentificationError, match=message):
        fit(change(recording), load_scenario('default').robot)


def test_bad_settings_and_parameter_names_are_refused(truth_run):
    _, recording = truth_run
    with pytest.raises(UsageError, match='duration must be a finite number > 0'):
        ExcitationSettings(duration=0.0).checked()
    with pytest.raises(IdentificationError, match='choose distinct ones of m, I, c, d, k, Iw'):
        fit(recording, load_scenario('default').robot, ('m', 'mass'))
    flat = replace(load_scenario('default').robot, centripetal=False)
    with pytest.raises(IdentificationError, match='centripetal'):
        fit(recording, flat, ('m', 'd'))


def test_the_box_stops_the_run():
    scenario = robot_scenario(**TRUTH)
    run, _ = excitation_recording(scenario, ExcitationSettings(duration=12.0, box=0.01))
    assert run.stopped == 'left the 0.01 m box around its start'
    assert len(run.t) < 1201 and (run.tau[-1] == 0).all()
