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

"""setup.py's requirements and extras against what the package imports; a missing extra."""

import ast
import os
from pathlib import Path
import subprocess
import sys

from diffdrive_pid.core.extras import DISTRIBUTIONS, EXTRAS, MODULES
import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
# distributions that come from ROS 2 (package.xml) or the PyPI wheels, not from pip's names
ROS = {'rclpy', 'builtin_interfaces', 'diagnostic_msgs', 'geometry_msgs', 'nav_msgs',
       'rosgraph_msgs', 'sensor_msgs', 'std_msgs', 'std_srvs', 'rcl_interfaces',
       'ament_index_python'}
DISTRIBUTION = {'yaml': 'pyyaml', 'markdown_it': 'markdown-it-py',
                **{MODULES[name]: DISTRIBUTIONS[name] for name in MODULES}}
EXTRA_DISTRIBUTIONS = {name: DISTRIBUTIONS.get(name, name) for name in EXTRAS}


def setup_arguments() -> dict:
    """Return setup()'s literal keyword arguments from setup.py."""
    tree = ast.parse((PACKAGE_ROOT / 'setup.py').read_text())
    call = next(node for node in ast.walk(tree)
                if isinstance(node, ast.Call) and getattr(node.func, 'id', '') == 'setup')
    found = {}
    for keyword in call.keywords:
        try:
            found[keyword.arg] = ast.literal_eval(keyword.value)
        except ValueError:
            pass
    return found


def third_party_imports() -> set[str]:
    modules = set()
    for path in (PACKAGE_ROOT / 'diffdrive_pid').rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                modules |= {alias.name.split('.')[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                modules.add(node.module.split('.')[0])
    return {m for m in modules
            if m not in sys.stdlib_module_names and m != 'diffdrive_pid' and m not in ROS}


def test_install_requires_lists_what_the_package_imports():
    arguments = setup_arguments()
    required = set(arguments['install_requires'])
    missing = {DISTRIBUTION.get(m, m) for m in third_party_imports()} - required
    assert missing - set(EXTRA_DISTRIBUTIONS.values()) == set()  # an extra: where it is used


def test_the_heavy_parts_are_extras_and_bootstrap_installs_them():
    extras = setup_arguments()['extras_require']
    assert {name: extras[name] for name in EXTRAS} == {
        name: [distribution] for name, distribution in EXTRA_DISTRIBUTIONS.items()}
    assert set(extras['all']) == set(EXTRA_DISTRIBUTIONS.values())
    required = set(setup_arguments()['install_requires'])
    assert not required & set(EXTRA_DISTRIBUTIONS.values())
    pinned = {line.split('==')[0] for line in
              (PACKAGE_ROOT / 'requirements.txt').read_text().splitlines()}
    assert set(EXTRA_DISTRIBUTIONS.values()) <= pinned  # ./bootstrap.sh installs them


@pytest.mark.parametrize('missing, args', [
    ('mujoco', ['evaluate', '--plant', 'mujoco', '--paper-gains', 'abc']),
    ('mujoco', ['tuner', '--algo', 'abc', '--plant', 'mujoco', '--iterations', '1']),
    ('mujoco', ['mujoco_simulator']),
    ('ray', ['tuner', '--algo', 'abc', '--cluster', 'ray', '--iterations', '1']),
    ('live', ['tuner', '--algo', 'abc', '--live', '0', '--iterations', '1']),
    ('live', ['episode', '--paper-gains', 'abc', '--live', '0']),
])
def test_a_missing_extra_is_one_line_naming_it_and_exit_2(tmp_path, missing, args):
    out = tmp_path / 'run'
    if args[0] == 'tuner':
        args = args + ['--output', str(out)]
    module = MODULES.get(missing, missing)
    stub = (f'import sys; sys.modules[{module!r}] = None\n'  # as if not installed
            'from diffdrive_pid.__main__ import main\n'
            'sys.exit(main(sys.argv[1:]))\n')
    result = subprocess.run([sys.executable, '-c', stub, *args], env=os.environ.copy(),
                            capture_output=True, text=True, timeout=120)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and f"'diffdrive_pid[{missing}]'" in lines[0], result.stderr
    assert not out.exists()
