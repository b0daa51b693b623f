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

"""The MuJoCo plant: its MJCF against the model's parameters, the closed loop, bad input."""

import json
import math
import re
import subprocess
import sys

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.plant import ModelPlant, PlantEpisodeRunner
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.physics import episode_runner
from diffdrive_pid.physics.mjcf import robot_mjcf
from diffdrive_pid.physics.mujoco_plant import MujocoModel, MujocoPlant
import mujoco
import numpy as np
import pytest

# Gains for the tests: stable on the model and on MuJoCo under both presets.
ROBUST = [5.506, 2.259, 0.698, 1.852, 5.854, 0.154]
MODEST = [50.0, 1.0, 0.5, 30.0, 0.0, 0.5]


def scenario_with(preset='default', shape='circle', **sections):
    return scenario_from_dict(merge(load_scenario(preset, None, shape).to_dict(), sections))


def test_generated_mjcf_has_the_model_mass_inertia_and_wheel_loads():
    robot = load_scenario().robot
    model = mujoco.MjModel.from_xml_string(robot_mjcf(robot, 0.001))
    chassis = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, 'chassis')
    assert model.body_subtreemass[chassis] == pytest.approx(robot.m, rel=1e-12)
    # yaw inertia of the whole robot about the axle's middle: eq 8's I
    yaw = 0.0
    for body in range(1, model.nbody):
        offset = model.body_pos[body] if body != chassis else np.zeros(3)
        centre = offset + model.body_ipos[body]
        arm = centre[0] ** 2 + centre[1] ** 2
        yaw += model.body_inertia[body][2] + model.body_mass[body] * arm
    assert yaw == pytest.approx(robot.inertia, rel=1e-6)
    # at rest each wheel carries g (mw + mc / 4) (the caster at 2 d carries the rest)
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=500)
    loads = {}
    for i in range(data.ncon):
        contact = data.contact[i]
        force = np.zeros(6)
        mujoco.mj_contactForce(model, data, i, force)
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, contact.geom[1])
        loads[name] = loads.get(name, 0.0) + force[0]
    g = -model.opt.gravity[2]
    expected = g * (robot.mw + robot.mc / 4)
    assert loads['right_wheel_contact'] == pytest.approx(expected, rel=0.01)
    assert loads['left_wheel_contact'] == pytest.approx(expected, rel=0.01)
    assert 'anti_tip_caster' not in loads
    assert sum(loads.values()) == pytest.approx(g * robot.m, rel=0.01)


def test_reset_puts_the_robot_on_the_start_pose_rolling_without_slip():
    scenario = load_scenario('default', None, 'sine')
    plant = MujocoPlant(MujocoModel(scenario))
    start = tuple(scenario.initial_state_vector())
    assert plant.reset(start) == pytest.approx(start)
    state = plant.step(0.0, 0.0)  # 10 ms coasting at the start speed and heading
    v = scenario.robot.R * (start[3] + start[4]) / 2
    assert state[0] == pytest.approx(start[0] + v * 0.01 * math.cos(start[2]), abs=1e-4)
    assert state[1] == pytest.approx(start[1] + v * 0.01 * math.sin(start[2]), abs=1e-4)
    assert state[3] == pytest.approx(start[3], rel=1e-3)


def test_yaw_is_unwrapped_like_the_model_theta():
    scenario = load_scenario('default', None, 'circle')
    runner = episode_runner(scenario, 'mujoco', threads=1)
    batch = runner.run([ROBUST], traces=True)
    theta = batch.traces['theta'][0]
    model = EpisodeRunner(scenario).run([ROBUST], traces=True).traces['theta'][0]
    assert np.max(np.abs(np.diff(theta))) < 0.1
    assert theta[-1] - theta[0] == pytest.approx(model[-1] - model[0], abs=0.05)
    assert theta[-1] - theta[0] > 6.0  # one turn: not folded into (-pi, pi]


@pytest.mark.parametrize('preset, converging', [
    ('default', {}), ('realistic', {}),
    ('realistic', {'lateral_gain': 3.0, 'delay_compensation': 'reference_time'})])
def test_the_plant_loop_is_the_kernel_on_the_model_plant(preset, converging):
    scenario = scenario_with(preset, 'sine', sampling={'substeps': 2},
                             controller={'antiwindup_strategy': 'back_calculation',
                                         **converging}, initial_offset={'y': 0.03})
    gains = np.array([ROBUST, MODEST])
    kernel = EpisodeRunner(scenario).run(gains, traces=True)
    loop = PlantEpisodeRunner(scenario, ModelPlant, threads=2).run(gains, traces=True)
    for key, value in kernel.metrics.items():
        np.testing.assert_allclose(np.asarray(loop.metrics[key], float),
                                   np.asarray(value, float), rtol=1e-12, atol=0, err_msg=key)
    for key in ('x', 'e_d', 'tau_right'):
        np.testing.assert_allclose(loop.traces[key], kernel.traces[key], rtol=0, atol=1e-12)


def test_mujoco_episodes_are_deterministic_and_threads_change_nothing():
    scenario = load_scenario('realistic', None, 'circle')
    gains = np.array([ROBUST, MODEST, ROBUST])
    one = episode_runner(scenario, 'mujoco', threads=1).run(gains)
    two = episode_runner(scenario, 'mujoco', threads=2).run(gains)
    np.testing.assert_array_equal(one.cost, two.cost)
    assert one.cost[0] == one.cost[2]
    assert one.record(0)['peak_torque'] <= 0.25  # robot.tau_max


def test_runaway_gains_diverge_on_mujoco_without_a_reset(capfd):
    scenario = load_scenario()
    record = episode_runner(scenario, 'mujoco', threads=1).run(
        [[200.0, 0.0, 50.0, 3.0, 150.0, 50.0]]).record(0)
    assert record['diverged'] and record['t_diverged'] < 5.0
    assert 'Nan, Inf' not in capfd.readouterr().err  # the episode says it, not MuJoCo


def test_mujoco_writes_no_log_into_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scenario = load_scenario()
    plant = MujocoPlant(MujocoModel(scenario))
    plant.reset(tuple(float(v) for v in scenario.initial_state_vector()))
    for _ in range(3):
        plant.step(math.nan, 1e30)  # MuJoCo warns: NaN or huge values in CTRL
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize('sections, message', [
    ({'plant': {'timestep': 0.003}}, 'must divide the control step'),
    ({'plant': {'mjcf': '/nonexistent/robot.xml'}}, 'no such file'),
    ({'robot': {'m': 3.0}}, 'robot.m = mc + 2 mw'),
    ({'robot': {'centripetal': False}}, 'no MuJoCo counterpart'),
    ({'plant': {'mjcf': '/nonexistent/robot.xml', 'contact': 'default'}},
     'is for the generated MJCF'),
])
def test_bad_plants_are_usage_errors(sections, message):
    with pytest.raises(UsageError, match=re.escape(message)):
        MujocoModel(scenario_with(**sections))


def test_a_user_mjcf_is_checked_for_its_names(tmp_path):
    text = robot_mjcf(load_scenario().robot, 0.001)
    good = tmp_path / 'robot.xml'
    good.write_text(text.replace('right_motor', 'r_motor').replace('"chassis"', '"base"'))
    scenario = scenario_with(plant={'mjcf': str(good), 'right_actuator': 'r_motor',
                                    'chassis_body': 'base'})
    generated = episode_runner(load_scenario(), 'mujoco', threads=1).run([ROBUST]).cost
    assert episode_runner(scenario, 'mujoco', threads=1).run([ROBUST]).cost == generated
    with pytest.raises(UsageError, match="plant.right_actuator 'right_motor' is not an "
                                         "actuator of plant.mjcf .*'r_motor, left_motor'"):
        MujocoModel(scenario_with(plant={'mjcf': str(good)}))
    with pytest.raises(UsageError, match="plant.chassis_body 'chassis' is not a body"):
        MujocoModel(scenario_with(plant={'mjcf': str(good), 'right_actuator': 'r_motor'}))
    loose = tmp_path / 'no_free_joint.xml'
    loose.write_text(text.replace('<freejoint name="base_link"/>', ''))
    with pytest.raises(UsageError, match="plant.chassis_body 'chassis' .* needs a free joint"):
        MujocoModel(scenario_with(plant={'mjcf': str(loose)}))
    broken = tmp_path / 'broken.xml'
    broken.write_text('<mujoco><worldbody>')
    with pytest.raises(UsageError, match='plant.mjcf: .*XML'):
        MujocoModel(scenario_with(plant={'mjcf': str(broken)}))


@pytest.mark.parametrize('config, message', [
    ('plant: {timestep: 0.003}\n', 'plant.timestep (0.003 s) must divide'),
    ('plant: {mjcf: missing.xml}\n', "plant.mjcf: 'missing.xml': no such file"),
    ('plant: {left_actuator: nope}\n', "plant.left_actuator 'nope' is not an actuator"),
    ('plant: {contact: soft}\n', 'plant.contact'),
])
def test_evaluate_on_a_bad_plant_says_one_line_and_exits_2(tmp_path, config, message):
    path = tmp_path / 'config.yaml'
    path.write_text(config)
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'evaluate', '--paper-gains',
                             'abc', '--plant', 'mujoco', '--config', str(path)],
                            capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert result.returncode == 2
    assert result.stdout == ''
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr


def test_an_unknown_plant_is_one_line_and_exit_2():
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'evaluate', '--paper-gains',
                             'abc', '--plant', 'bullet'], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip() == ("diffdrive_pid evaluate: error: unknown plant 'bullet' "
                                     '(known: model, mujoco)')


def test_evaluate_on_mujoco_prints_the_mujoco_record():
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'evaluate', '--gains',
                             *map(str, ROBUST), '--plant', 'mujoco', '--json'],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    expected = episode_runner(load_scenario(), 'mujoco', threads=1).run([ROBUST]).record(0)
    assert record['mse'] == pytest.approx(expected['mse'], rel=1e-12)
    model = EpisodeRunner(load_scenario()).run([ROBUST]).record(0)
    assert record['mse'] != model['mse']


def test_the_default_contact_variant_is_mujocos_own_contact_on_the_same_robot():
    robot = load_scenario().robot
    assert robot_mjcf(robot, 0.001) == robot_mjcf(robot, 0.001, 'stiff')
    stiff = mujoco.MjModel.from_xml_string(robot_mjcf(robot, 0.001, 'stiff'))
    soft = mujoco.MjModel.from_xml_string(robot_mjcf(robot, 0.001, 'default'))
    plain = mujoco.MjModel.from_xml_string('<mujoco><worldbody/></mujoco>')  # MuJoCo's own
    for name in ('impratio', 'cone', 'noslip_iterations'):
        assert getattr(soft.opt, name) == getattr(plain.opt, name), name
        assert getattr(stiff.opt, name) != getattr(plain.opt, name), name
    wheel = mujoco.mj_name2id(soft, mujoco.mjtObj.mjOBJ_GEOM, 'right_wheel_contact')
    np.testing.assert_allclose(soft.geom_solref[wheel], [0.02, 1.0])
    np.testing.assert_allclose(soft.geom_solimp[wheel][:3], [0.9, 0.95, 0.001])
    np.testing.assert_allclose(stiff.geom_solref[wheel], [0.002, 1.0])
    for name in ('body_mass', 'body_inertia', 'body_pos', 'geom_size', 'geom_friction',
                 'dof_damping', 'actuator_gear'):
        np.testing.assert_array_equal(getattr(soft, name), getattr(stiff, name), err_msg=name)
    assert soft.opt.integrator == stiff.opt.integrator and soft.opt.timestep == 0.001
    scenario = scenario_with(plant={'contact': 'default'})
    assert MujocoModel(scenario).model.opt.impratio == plain.opt.impratio
    with pytest.raises(UsageError, match='unknown plant.contact'):
        robot_mjcf(robot, 0.001, 'soft')


def test_with_default_contact_the_wheels_creep_away_from_the_model():
    from diffdrive_pid.experiments.validation import open_loop, with_contact
    scenario = load_scenario('default', None, 'circle')
    stiff = open_loop(scenario, ROBUST).summary()['final_position_difference_m']
    soft = open_loop(with_contact(scenario, 'default'), ROBUST).summary()[
        'final_position_difference_m']
    assert stiff < 0.01 and soft > 0.05  # issue 10: 90-125 mm in 5 s
