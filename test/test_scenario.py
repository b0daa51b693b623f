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

"""Scenarios: presets, user files, and a clear UsageError for every kind of bad input."""

from dataclasses import replace

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.model import RobotParams
from diffdrive_pid.core.references import TrajectoryParams
from diffdrive_pid.core.scenario import (config_dir, CostParams, load_scenario, merge, presets,
                                         read_yaml, SamplingParams, Scenario, scenario_from_dict,
                                         SensingParams)
import numpy as np
import pytest
import yaml


def write(tmp_path, data, name='scenario.yaml'):
    """Write ``data`` (a structure, or raw text) to a YAML file and return its path."""
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def test_presets_and_config_dir():
    assert {'default', 'paper_literal'} <= set(presets())
    assert (config_dir() / 'paper_gains.yaml').is_file()


def test_default_preset_is_model_md():
    scenario = load_scenario()
    assert scenario == Scenario()  # the YAML and the dataclass defaults agree
    assert scenario.robot == RobotParams()
    assert scenario.trajectory == TrajectoryParams(shape='circle', t_end=5.0, v=1.0, scale=1.0)
    assert scenario.sampling == SamplingParams(dt=0.01, substeps=1)
    assert scenario.distance_error == 'along' and scenario.initial_state == 'matched'
    assert scenario.n_steps == 500
    assert scenario.sample_times().shape == (501,) and scenario.sample_times()[-1] == 5.0
    assert scenario.control_dt == 0.01


def test_paper_literal_differs_only_in_the_distance_error():
    literal = load_scenario('paper_literal')
    assert literal.distance_error == 'unsigned'
    assert replace(literal, controller=replace(literal.controller, distance_error='along')) == \
        load_scenario()


def test_realistic_preset_is_model_md():
    realistic = load_scenario('realistic')
    assert realistic.robot.tau_max == 0.25 and realistic.controller.torque_limit == 0.25
    assert realistic.controller.antiwindup_strategy == 'back_calculation'
    assert realistic.controller.tracking_time_constant == 0.0
    assert realistic.controller.derivative_filter_time_constant == 0.02
    assert realistic.sensing == SensingParams(pose_noise_stddev=0.0005, yaw_noise_stddev=0.002,
                                              delay_samples=1, seed=0)
    assert realistic.distance_error == 'along' and realistic.cost == CostParams()
    assert realistic.robot == replace(RobotParams(), tau_max=0.25)


def test_torque_limit_defaults_to_tau_max_unless_given(tmp_path):
    assert load_scenario(config_file=write(tmp_path, {'robot': {'tau_max': 0.4}})) \
        .controller.torque_limit == 0.4
    both = write(tmp_path, {'robot': {'tau_max': 0.4}, 'controller': {'torque_limit': 0.3}})
    assert load_scenario(config_file=both).controller.torque_limit == 0.3
    scenario = load_scenario('realistic')
    assert scenario_from_dict(scenario.to_dict()) == scenario  # round trip


@pytest.mark.parametrize('section, message', [
    ({'robot': {'tau_max': -0.1}}, 'robot.tau_max must be >= 0'),
    ({'controller': {'tracking_time_constant': -1}},
     'controller.tracking_time_constant must be >= 0'),
    ({'controller': {'derivative_filter_time_constant': -0.01}},
     'controller.derivative_filter_time_constant must be >= 0'),
    ({'controller': {'antiwindup_strategy': 'clamp'}},
     'controller.antiwindup_strategy must be one of none, conditional_integration, '
     'back_calculation'),
    ({'sensing': {'delay_samples': 1.5}}, 'sensing.delay_samples must be a whole number'),
    ({'sensing': {'delay_samples': -1}}, 'sensing.delay_samples must be >= 0'),
    ({'sensing': {'delay_samples': 'one'}}, 'sensing.delay_samples must be a number'),
    ({'sensing': {'pose_noise_stddev': float('nan')}},
     'sensing.pose_noise_stddev must be finite'),
    ({'sensing': {'seed': 2 ** 70}}, 'sensing.seed must be < 2^63'),
    ({'sensing': {'delay_samples': 10 ** 400}}, 'sensing.delay_samples must be finite'),
    ({'cost': {'effort_weight': -1}}, 'cost.effort_weight must be >= 0'),
    ({'sensing': {'jitter': 1}}, 'unknown config key sensing.jitter'),
])
def test_deployable_switches_reject_bad_values(tmp_path, section, message):
    with pytest.raises(UsageError) as error:
        load_scenario(config_file=write(tmp_path, section))
    assert str(error.value).startswith(message) and '\n' not in str(error.value)
    assert load_scenario('paper_literal', shape='sine').distance_error == 'unsigned'


def test_shape_and_user_file_are_merged_over_the_preset(tmp_path):
    path = write(tmp_path, {'robot': {'c': 0.001}, 'sampling': {'substeps': 4}})
    scenario = load_scenario('paper_literal', config_file=path, shape='sine')
    assert scenario.robot.c == 0.001 and scenario.robot.R == 0.05
    assert scenario.sampling == SamplingParams(dt=0.01, substeps=4)
    assert scenario.trajectory.shape == 'sine' and scenario.distance_error == 'unsigned'
    assert scenario.control_dt == pytest.approx(0.0025)
    assert scenario.control_times().shape == (2001,)
    assert load_scenario(config_file=write(tmp_path, '', 'empty.yaml')) == load_scenario()


def test_to_dict_round_trips():
    scenario = load_scenario('paper_literal', shape='sine')
    assert scenario_from_dict(scenario.to_dict()) == scenario
    direct = replace(scenario, robot=replace(scenario.robot, I=0.03))
    assert scenario_from_dict(direct.to_dict()) == direct
    assert 'I' not in scenario.to_dict()['robot']


def test_with_shape():
    scenario = load_scenario()
    assert scenario.with_shape(None) is scenario
    assert scenario.with_shape('sine').trajectory.shape == 'sine'
    with pytest.raises(UsageError, match="unknown trajectory 'triangle'"):
        scenario.with_shape('triangle')


def test_initial_state_vectors():
    sine = load_scenario(shape='sine')
    vector = sine.initial_state_vector()
    assert vector[:3] == pytest.approx([0.0, 0.0, np.arctan(2 * np.pi / 5)])
    v, theta_dot = sine.robot.body_speeds(vector[3], vector[4])
    assert v == pytest.approx(np.sqrt(1 + (2 * np.pi / 5) ** 2)) and theta_dot == 0.0
    rest = scenario_from_dict(merge(sine.to_dict(), {'initial_state': 'rest'}))
    assert np.array_equal(rest.initial_state_vector()[3:], [0.0, 0.0])


def test_merge_is_recursive_and_does_not_mutate():
    base = {'robot': {'R': 1, 'L': 2}, 'x': [1]}
    update = {'robot': {'L': 3}, 'y': 4}
    merged = merge(base, update)
    assert merged == {'robot': {'R': 1, 'L': 3}, 'x': [1], 'y': 4}
    assert base == {'robot': {'R': 1, 'L': 2}, 'x': [1]}
    merged['x'].append(2)
    assert base['x'] == [1]


@pytest.mark.parametrize('data, text', [
    ({'robot': {'foo': 1}}, 'unknown config key robot.foo'),
    ({'foo': 1}, 'unknown config key foo'),
    ({'controller': {'bar': 1}}, 'unknown config key controller.bar'),
    ({'trajectory': {'radius': 1}}, 'unknown config key trajectory.radius'),
    ({'sampling': {'rate': 100}}, 'unknown config key sampling.rate'),
])
def test_unknown_keys_name_the_key(tmp_path, data, text):
    with pytest.raises(UsageError, match=text):
        load_scenario(config_file=write(tmp_path, data))
    with pytest.raises(UsageError, match='known: '):
        load_scenario(config_file=write(tmp_path, data))


@pytest.mark.parametrize('data, text', [
    ({'sampling': {'dt': 0}}, r'sampling.dt must be > 0, got 0'),
    ({'sampling': {'dt': -0.01}}, r'sampling.dt must be > 0'),
    ({'sampling': {'dt': 0.03}}, r'must be a whole number of samples'),
    ({'trajectory': {'t_end': 5.005}}, r'trajectory.t_end \(5.005\) must be a whole number of '
                                       r'samples of sampling.dt \(0.01\)'),
    ({'trajectory': {'t_end': 0}}, r'trajectory.t_end must be > 0'),
    ({'sampling': {'substeps': 0}}, r'sampling.substeps must be >= 1'),
    ({'sampling': {'substeps': 1.5}}, r'sampling.substeps must be a whole number'),
    ({'trajectory': {'shape': 'triangle'}},
     'trajectory.shape must be one of circle, lemniscate, path, sine, square, waypoints, '
     "got 'triangle'"),
    ({'controller': {'distance_error': 'abs'}}, r'controller.distance_error must be one of'),
    ({'initial_state': 'moving'}, r'initial_state must be one of matched, v1, rest'),
    ({'robot': {'R': 'big'}}, r"robot.R must be a number, got 'big'"),
    ({'robot': {'m': True}}, r'robot.m must be a number, got True'),
    ({'robot': {'R': None}}, r'robot.R must be a number, got None'),
    ({'robot': {'R': float('nan')}}, r'robot.R must be finite'),
    ({'robot': {'R': 0}}, r'robot.R must be > 0'),
    ({'robot': {'centripetal': 'yes'}}, r'robot.centripetal must be true or false'),
    ({'robot': {'I': 'x'}}, r'robot.I must be a number'),
    ({'robot': {'I': -0.02}}, r'not positive definite'),
    ({'robot': [1, 2]}, r'robot must be a mapping'),
    ({'controller': 'signed'}, r'controller must be a mapping'),
    ({'trajectory': {'scale': 0}}, r'the circle needs v > 0 and scale != 0'),
])
def test_bad_values_are_usage_errors(tmp_path, data, text):
    with pytest.raises(UsageError, match=text):
        load_scenario(config_file=write(tmp_path, data))


def test_a_user_file_that_is_not_a_mapping(tmp_path):
    with pytest.raises(UsageError, match='expected a mapping of config keys, got list'):
        load_scenario(config_file=write(tmp_path, '- 1\n- 2\n'))
    with pytest.raises(UsageError, match='a scenario must be a mapping'):
        scenario_from_dict([1, 2])


def test_malformed_yaml(tmp_path):
    path = write(tmp_path, 'robot:\n  R: [0.05\n  L: 0.1\n')
    with pytest.raises(UsageError, match='malformed YAML at line') as error:
        load_scenario(config_file=path)
    assert str(path) in str(error.value)
    assert '\n' not in str(error.value)
    with pytest.raises(UsageError, match='malformed YAML'):
        read_yaml(path)


def test_missing_file(tmp_path):
    path = tmp_path / 'nope.yaml'
    with pytest.raises(UsageError, match='no such file') as error:
        load_scenario(config_file=path)
    assert str(path) in str(error.value)


def test_a_directory_is_not_readable(tmp_path):
    with pytest.raises(UsageError, match='a folder, not a config file'):
        read_yaml(tmp_path)


def test_a_named_pipe_is_read_when_written_and_refused_when_not(tmp_path, monkeypatch):
    import os
    import threading

    from diffdrive_pid.core import scenario as scenario_module
    pipe = tmp_path / 'config.fifo'
    os.mkfifo(pipe)
    monkeypatch.setattr(scenario_module, 'PIPE_WAIT', 0.5)
    with pytest.raises(UsageError, match='a named pipe that nothing wrote and closed within '
                                         '0.5 s'):
        read_yaml(pipe)  # no writer: open() alone would wait for ever

    def write():
        with open(pipe, 'w') as stream:
            stream.write('trajectory: {t_end: 1.5}\n')
    monkeypatch.setattr(scenario_module, 'PIPE_WAIT', 30.0)  # a loaded machine's thread start
    writer = threading.Thread(target=write)
    writer.start()
    assert read_yaml(pipe) == {'trajectory': {'t_end': 1.5}}  # what `--config <(...)` gives
    writer.join(timeout=5)


def test_unknown_preset_and_shape():
    with pytest.raises(UsageError, match="unknown preset 'fast' \\(known: default, "):
        load_scenario('fast')
    with pytest.raises(UsageError, match="unknown trajectory 'triangle' \\(known: circle, "
                                         'lemniscate, path, sine, square, waypoints\\)'):
        load_scenario(shape='triangle')


def test_numbers_yaml_leaves_as_strings_are_read_as_numbers(tmp_path):
    config = tmp_path / 'fine.yaml'
    config.write_text('sampling: {dt: 1e-3}\ntrajectory: {t_end: 1e0}\n')  # YAML 1.1 strings
    scenario = load_scenario(config_file=config)
    assert scenario.sampling.dt == 0.001 and scenario.trajectory.t_end == 1.0
    assert scenario.n_steps == 1000
    config.write_text('sampling: {dt: fast}\n')
    with pytest.raises(UsageError, match="sampling.dt must be a number, got 'fast'"):
        load_scenario(config_file=config)


def test_hostile_files_are_one_line_usage_errors(tmp_path, monkeypatch):
    from diffdrive_pid.core import scenario as scenario_module
    binary = tmp_path / 'binary.yaml'
    binary.write_bytes(b'robot: {R: 0.05}\n\xa5\xff\x00')
    huge_int = write(tmp_path, 'sensing:\n  seed: ' + '9' * 5000 + '\n', 'int.yaml')
    levels = ['&l0 [1, 1, 1, 1, 1, 1, 1, 1, 1]'] + [
        f'&l{i} [' + ', '.join([f'*l{i - 1}'] * 9) + ']' for i in range(1, 7)]
    bomb = write(tmp_path, 'robot:\n  R: [' + ', '.join(levels) + ']\n', 'bomb.yaml')
    for path, message in ((binary, 'not UTF-8 text'), (huge_int, 'malformed YAML'),
                          (bomb, 'YAML nodes once its aliases are expanded')):
        with pytest.raises(UsageError) as error:
            load_scenario(config_file=path)
        text = str(error.value)
        assert message in text and '\n' not in text and len(text) < 300, text[:300]
    monkeypatch.setattr(scenario_module, 'MAX_YAML_BYTES', 100)
    big = write(tmp_path, 'robot: {R: 0.05}\n' + '#' * 200 + '\n', 'big.yaml')
    with pytest.raises(UsageError, match='larger than'):
        load_scenario(config_file=big)
