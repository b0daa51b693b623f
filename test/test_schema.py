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

"""The scenario schema written once: the docs' table, the descriptors and the checks from it."""

import json
import math
import os
from pathlib import Path
import subprocess
import sys

from diffdrive_pid.cli import parameter_table as table_tool
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.parameters import ControllerParams
from diffdrive_pid.core.scenario import load_scenario, Scenario, scenario_from_dict
from diffdrive_pid.core.schema import (bound_text, entries, parameter_table, Setting, table_in,
                                       with_table)
from diffdrive_pid.ros import node_support
import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS_PAGE = ROOT / 'docs' / 'node_graph.md'


def test_the_docs_parameter_table_is_the_schema():
    """The table in docs/node_graph.md is what the schema renders (regenerate it if not)."""
    written = table_in(DOCS_PAGE.read_text(encoding='utf-8'))
    assert written == parameter_table(load_scenario()), \
        'docs/node_graph.md is stale: run python -m diffdrive_pid.cli.parameter_table'


def test_the_table_has_one_row_per_key_with_its_unit_and_range():
    rows = parameter_table(load_scenario()).splitlines()[2:]
    assert len(rows) == len(list(entries(Scenario)))
    by_key = {row.split(' | ')[0].strip('| `').split('`')[0]: row for row in rows}
    assert by_key['robot.R'] == ('| `robot.R` | simulator, mujoco_simulator | double | `0.05` | '
                                 'm | > 0 | wheel radius (> 0) |')
    assert '(parameter `torque_limit`)' in by_key['controller.torque_limit']
    assert 'or null: robot.tau_max' in by_key['controller.torque_limit']
    assert '>= 0, < 2^63' in by_key['sensing.seed']
    assert by_key['cost.effort_weight'].startswith('| `cost.effort_weight` | - |')


def test_the_table_tool_rewrites_and_checks_a_page(tmp_path, capsys):
    page = tmp_path / 'page.md'
    stale = DOCS_PAGE.read_text(encoding='utf-8').replace('wheel radius (> 0)', 'wheel size')
    page.write_text(stale, encoding='utf-8')
    assert table_tool.main(['--check', '--page', str(page)]) == 1
    assert 'differs from the schema' in capsys.readouterr().err
    assert page.read_text(encoding='utf-8') == stale  # --check changes nothing
    assert table_tool.main(['--page', str(page)]) == 0
    assert page.read_text(encoding='utf-8') == DOCS_PAGE.read_text(encoding='utf-8')
    assert table_tool.main(['--check', '--page', str(page)]) == 0
    with pytest.raises(ValueError, match='no generated parameter table'):
        with_table('no markers here', 'x')


def descriptor_fields(name, value):
    descriptor = node_support.parameter_descriptor(name, value)
    return (descriptor.description, descriptor.additional_constraints,
            [(r.from_value, r.to_value) for r in descriptor.floating_point_range],
            [(r.from_value, r.to_value) for r in descriptor.integer_range])


def test_descriptors_come_from_the_schema():
    """Exactly the descriptors the hand-written PARAMETER_DOCS table gave."""
    assert descriptor_fields('robot.R', 0.05) == ('wheel radius [m] (> 0)', '', [], [])
    assert descriptor_fields('robot.tau_max', 0.0) == (
        "the motors' torque limit per wheel, applied to whatever arrives [N m]; 0 = none",
        '>= 0', [(0.0, math.inf)], [])
    assert descriptor_fields('robot.I', 0.0)[0] == \
        'total yaw inertia [kg m^2]; 0 = Ic + mc d^2 + 2 mw L^2 + 2 Im'
    assert descriptor_fields('trajectory.shape', 'circle') == (  # a registry: its names
        'reference path', 'one of circle, lemniscate, path, sine, square, waypoints', [], [])
    assert descriptor_fields('trajectory.t_end', 5.0)[0] == \
        'episode length [s] (> 0), a whole number of samples; 0 for a lemniscate, square, ' \
        'waypoints or path: the time its profile needs (one lap)'
    assert descriptor_fields('sampling.substeps', 1) == (
        'control steps per sample: the PID and RK4 period is dt/substeps',
        'an integer from 1 to 2147483648', [], [(1, 2 ** 31)])
    assert descriptor_fields('sensing.seed', 0) == (
        'seed of the fixed /odom noise sequence',
        'an integer from 0 to 9223372036854775807', [], [(0, 2 ** 63 - 1)])
    assert descriptor_fields('sensing.delay_samples', 0)[3] == [(0, 2 ** 31)]
    assert descriptor_fields('initial_state', 'matched') == (
        'initial state of the robot', 'one of matched, v1, rest', [], [])
    assert descriptor_fields('antiwindup_strategy', 'none')[1] == \
        'one of none, conditional_integration, back_calculation'
    assert descriptor_fields('tracking_time_constant', 0.0) == (
        'back-calculation tracking time constant Tt [s]; 0 = sqrt(kd/ki), or kp/ki without kd',
        '>= 0', [(0.0, math.inf)], [])
    assert descriptor_fields('plant.timestep', 0.001) == (
        "mujoco_simulator: MuJoCo's timestep [s]; must divide dt / substeps", '', [], [])
    assert descriptor_fields('no.such', 1.0)[0] == \
        'scenario value (see config/presets/default.yaml)'
    assert 'cost.effort_weight' not in node_support.SCENARIO_SCHEMA  # no node's parameter


def test_every_node_parameter_has_its_schema_entry():
    scenario = load_scenario()
    sections = set(node_support.SIMULATOR_SECTIONS) | set(node_support.CONTROLLER_SECTIONS)
    for name, value in node_support.scenario_parameters(scenario, sections).items():
        entry = node_support.SCENARIO_SCHEMA[name]
        assert node_support.parameter_descriptor(name, value).description == entry.setting.text


def test_the_nodes_sections_are_the_schemas():
    """Each node declares the sections whose schema names it."""
    declared = {'simulator': node_support.SIMULATOR_SECTIONS,
                'controller': node_support.CONTROLLER_SECTIONS,
                'trajectory': node_support.TRAJECTORY_SECTIONS,
                'mujoco_simulator': node_support.SIMULATOR_SECTIONS + ('plant',)}
    for node, sections in declared.items():
        named = {entry.key.split('.')[0] for entry in entries(Scenario) if node in entry.nodes}
        assert set(sections) == named, node


def test_a_setting_checks_its_range_and_says_so():
    assert Setting('x', low=0, low_open=True).problem(0.0) == 'must be > 0'
    assert Setting('x', low=0, low_open=True).problem(1e-9) is None
    assert Setting('x', low=1).problem(0) == 'must be >= 1'
    assert Setting('x', low=0).problem(float('nan')) == 'must be >= 0'
    assert Setting('x', low=0, below=2 ** 63).problem(2 ** 63) == 'must be < 2^63'
    assert Setting('x').problem(-1e300) is None
    assert bound_text(2 ** 63) == '2^63' and bound_text(10) == '10'
    assert Setting('t', unit='s', note='; 0 = none').text == 't [s]; 0 = none'


def test_validation_reads_the_schema():
    """The messages of the schema's checks, on a file and on a directly built scenario."""
    with pytest.raises(UsageError, match=r'^controller.derivative_filter_time_constant must be '
                       r'>= 0, got -1.0$'):
        scenario_from_dict({'controller': {'derivative_filter_time_constant': -1}})
    with pytest.raises(UsageError, match=r'^controller.antiwindup_strategy must be one of none, '
                       r"conditional_integration, back_calculation, got 'x'$"):
        scenario_from_dict({'controller': {'antiwindup_strategy': 'x'}})
    with pytest.raises(UsageError, match=r'^initial_state must be one of matched, v1, rest'):
        scenario_from_dict({'initial_state': 'moving'})
    with pytest.raises(UsageError, match=r'^robot.centripetal must be true or false'):
        scenario_from_dict({'robot': {'centripetal': 1}})
    with pytest.raises(UsageError, match=r'^sensing.seed must be a whole number'):
        scenario_from_dict({'sensing': {'seed': 1.5}})
    with pytest.raises(UsageError, match=r'^plant.mjcf must be a string'):
        scenario_from_dict({'plant': {'mjcf': 3}})
    assert scenario_from_dict({'controller': {'torque_limit': None},
                               'robot': {'tau_max': 2.5}}).controller.torque_limit == 2.5
    with pytest.raises(UsageError, match=r'^controller.tracking_time_constant must be >= 0'):
        Scenario(controller=ControllerParams(tracking_time_constant=-1.0)).with_shape('sine')


def run_python(code, **env):
    """Run ``code`` in a fresh interpreter with ``env`` over a copy of the environment."""
    full = {k: v for k, v in os.environ.items() if k != 'NUMBA_CACHE_DIR'}
    full.update(env, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get('PYTHONPATH', '')]))
    done = subprocess.run([sys.executable, '-c', code], env=full, capture_output=True,
                          text=True, timeout=300, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_reading_a_scenario_imports_no_numba():
    code = ('import json, sys\n'
            'import diffdrive_pid.core.scenario as s\n'
            's.load_scenario("realistic")\n'
            'print(json.dumps("numba" in sys.modules))')
    assert run_python(code) is False


def test_the_kernels_choose_a_numba_cache_keyed_by_the_core_sources(tmp_path):
    """The package import changes nothing; a kernel module sets the folder before its kernels."""
    code = ('import json, sys\n'
            'import diffdrive_pid.core\n'
            'before = "numba" in sys.modules\n'
            'from diffdrive_pid.core.model import limit_torque\n'
            'from diffdrive_pid.core.numba_cache import use_source_keyed_numba_cache\n'
            'import numba\n'
            'limit_torque(2.0, 1.0)\n'
            'print(json.dumps([before, numba.config.CACHE_DIR, use_source_keyed_numba_cache()]))')
    before, folder, chosen = run_python(code, XDG_CACHE_HOME=str(tmp_path))
    assert before is False
    folder = Path(folder)
    assert folder.parent == tmp_path / 'diffdrive_pid' / 'numba' and str(folder) == chosen
    assert len(folder.name) == 16 and int(folder.name, 16) >= 0
    assert list(folder.rglob('*limit_torque*.nbi'))  # the kernel was cached there
    # the same sources give the same folder
    assert run_python(code, XDG_CACHE_HOME=str(tmp_path))[1] == str(folder)


KERNEL_FOLDERS = """
import importlib, json, pkgutil
import diffdrive_pid.core as core
from diffdrive_pid.core.numba_cache import jit_all
folders = {}
modules = [importlib.import_module(f'diffdrive_pid.core.{module.name}')
           for module in pkgutil.iter_modules(core.__path__)]
jit_all()  # the kernels of modules imported before fast_episode's are made at first use
from numba.core.dispatcher import Dispatcher
for loaded in modules:
    for name, value in vars(loaded).items():
        cache = getattr(value, '_cache', None) if isinstance(value, Dispatcher) else None
        if getattr(cache, '_cache_path', None):
            folders[f'{loaded.__name__.split(".")[-1]}.{name}'] = cache._cache_path
print(json.dumps(folders))
"""


def test_every_cached_kernel_of_the_core_is_cached_in_the_keyed_folder(tmp_path):
    """Whichever module is imported first, no kernel was made before the folder was chosen."""
    folders = run_python(KERNEL_FOLDERS, XDG_CACHE_HOME=str(tmp_path))
    assert {'model.rk4_step', 'control.pid_pair_step', 'metrics.accumulate_sample',
            'episode._episode'} <= set(folders)
    assert any(name.startswith('fast_episode.') for name in folders)
    keyed = tmp_path / 'diffdrive_pid' / 'numba'
    assert all(Path(folder).is_relative_to(keyed) for folder in folders.values()), folders


def test_an_explicit_numba_cache_dir_wins(tmp_path):
    code = ('import json\n'
            'from diffdrive_pid.core.model import limit_torque\n'
            'from diffdrive_pid.core.numba_cache import use_source_keyed_numba_cache\n'
            'import numba\n'
            'print(json.dumps([numba.config.CACHE_DIR, use_source_keyed_numba_cache()]))')
    explicit = tmp_path / 'explicit'
    folder, chosen = run_python(code, NUMBA_CACHE_DIR=str(explicit),
                                XDG_CACHE_HOME=str(tmp_path / 'xdg'))
    assert folder == str(explicit) and chosen is None
    assert not (tmp_path / 'xdg').exists()
