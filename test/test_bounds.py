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

"""Small input, bounded work: YAML alias bombs, huge episodes and populations, deep JSON."""

import os
import subprocess
import sys
import time

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.scenario import (load_scenario, load_yaml_text, MAX_YAML_NODES, merge,
                                         read_yaml, scenario_from_dict)
from diffdrive_pid.records.recorded_samples import run_scenario
from diffdrive_pid.ros.mcap_ros2 import McapReader, McapWriter, parse_qos_profiles
from diffdrive_pid.ros.recorder import RUN_METADATA
from in_process import run_cli
import pytest


def billion_laughs(levels: int = 9) -> str:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for level in range(1, levels + 1):
        lines.append(f'a{level}: &a{level} [' + ', '.join([f'*a{level - 1}'] * 9) + ']')
    return '\n'.join(lines) + '\n'


def test_an_alias_bomb_is_refused_at_once(tmp_path):
    path = tmp_path / 'bomb.yaml'
    path.write_text(billion_laughs())
    start = time.monotonic()
    with pytest.raises(UsageError) as caught:
        read_yaml(path)
    assert time.monotonic() - start < 1.0
    assert f'more than {MAX_YAML_NODES} YAML nodes once its aliases are expanded' in \
        str(caught.value)
    assert len(str(caught.value)) < 200 + len(str(path))


def test_a_bomb_in_a_config_file_is_one_line_and_exit_2(tmp_path):
    path = tmp_path / 'bomb.yaml'
    path.write_text(billion_laughs())
    result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'evaluate', '--paper-gains',
                             'ga', '--config', str(path)], capture_output=True, text=True,
                            timeout=60, env=os.environ.copy())
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and 'YAML nodes' in result.stderr


def test_aliases_that_stay_small_still_load():
    data = load_yaml_text('base: &b {dt: 0.01}\nsampling: *b\nother: *b\n')
    assert data['sampling'] == {'dt': 0.01} and data['other'] is data['sampling']


def test_a_long_list_is_refused_within_the_node_budget():
    with pytest.raises(UsageError, match='YAML nodes'):
        load_yaml_text('- 1\n' * (MAX_YAML_NODES + 10))


def test_qos_metadata_of_a_file_cannot_bomb_the_reader():
    assert parse_qos_profiles(billion_laughs()) == []


@pytest.mark.parametrize('section, values', [
    ('trajectory', {'t_end': 1e7}),
    ('sampling', {'dt': 1e-300}),
    ('sampling', {'dt': 5e-324}),
    ('sampling', {'substeps': 100_000_000}),
    ('trajectory', {'t_end': 1e308}),
])
def test_an_episode_too_long_for_memory_is_refused_before_allocating(section, values):
    data = merge(load_scenario().to_dict(), {section: values})
    with pytest.raises(UsageError, match='control steps .* is more than 2,000,000'):
        scenario_from_dict(data)


@pytest.mark.parametrize('args, message', [
    (['--algo', 'ga', '--population', '1000000000'], 'population must be at most 100,000'),
    (['--algo', 'abc', '--population', '1000000000'], 'colony_size must be at most 100,000'),
    (['--algo', 'random', '--population', '1000000000'], 'batch_size must be at most 100,000'),
])
def test_a_population_too_large_for_memory_is_refused(tmp_path, args, message):
    result = run_cli('tuner', *args, '--output', str(tmp_path / 'run'))
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and 'Traceback' not in result.stderr


def test_deeply_nested_json_in_the_run_metadata_is_one_line(tmp_path):
    path = tmp_path / 'deep.mcap'
    with McapWriter(path) as writer:
        writer.add_metadata(RUN_METADATA, {'scenario': '[' * 100_000 + ']' * 100_000})
    with pytest.raises(UsageError, match='JSON nested too deeply'):
        run_scenario(McapReader(path))


@pytest.mark.parametrize('path, words', [('/dev/zero', 'larger than 16 MiB'),
                                         ('/', 'a folder, not a config file')])
def test_a_config_that_is_not_a_file_is_refused_without_reading_it_all(path, words):
    with pytest.raises(UsageError, match=words):
        read_yaml(path)
