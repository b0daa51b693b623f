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

"""
What ``ros2 run diffdrive_pid <exe>`` does, for real, after ``colcon build``.

The package sources are copied into a fresh workspace ``src/diffdrive_pid`` and built by
the ``colcon`` of this venv (no ``--symlink-install``: the install tree holds its own copy).
``ros2 run`` looks up the package prefix in the ament index and executes
``<prefix>/lib/diffdrive_pid/<exe>``; the tests do exactly that, with ``PYTHONPATH`` and
``AMENT_PREFIX_PATH`` set as ``source install/setup.bash`` sets them, and check that the
installed copy of the package (not the editable checkout) is the one imported.

The module-scoped fixture ``colcon_install`` builds once; other tests can reuse it.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import math
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import time

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.metrics import EFFORT_KEYS, METRIC_KEYS
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.executables import EXECUTABLES
import pytest
import yaml

PACKAGE = 'diffdrive_pid'
SOURCE_ROOT = Path(__file__).resolve().parents[1]
SOURCES = ('package.xml', 'setup.py', 'setup.cfg', 'resource', PACKAGE, 'config', 'launch',
           'launch_scripts', 'layouts', 'LICENSE', 'README.md')
COLCON = Path(sys.executable).parent / 'colcon'
BUILD_TIMEOUT = 600.0
RUN_TIMEOUT = 600.0  # the first run of an installed copy compiles (and caches) the numba kernels
STABLE_GAINS = [50.0, 1.0, 0.5, 30.0, 0.0, 0.5]
PAPER_GA_GAINS = [99.4610, 0.1287, 4.5571, 191.7988, 1.3629, 8.9214]  # Table 3


def run_process(command: list[str], env: dict[str, str], cwd: Path | None = None,
                timeout: float = RUN_TIMEOUT) -> subprocess.CompletedProcess:
    """Run ``command`` in its own process group; kill the group if it outlives ``timeout``."""
    process = subprocess.Popen([str(part) for part in command], cwd=cwd, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    try:
        stdout, stderr = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        stdout, stderr = process.communicate()
        pytest.fail(f'{command[0]} did not finish in {timeout:g} s\n{stdout}\n{stderr}')
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


@dataclass
class ColconInstall:
    """A built workspace and the environment ``source install/setup.bash`` would give."""

    workspace: Path
    prefix: Path  # install/diffdrive_pid
    site_packages: Path  # the installed copy of the Python package lives here
    env: dict[str, str]
    build_seconds: float

    @property
    def share(self) -> Path:
        """Return ``<prefix>/share/diffdrive_pid``."""
        return self.prefix / 'share' / PACKAGE

    def executable(self, name: str) -> Path:
        """Return the path ``ros2 run diffdrive_pid <name>`` executes."""
        return self.prefix / 'lib' / PACKAGE / name

    def run(self, name: str, *args: str, env: dict[str, str] | None = None,
            timeout: float = RUN_TIMEOUT) -> subprocess.CompletedProcess:
        """Run an installed executable as ``ros2 run`` would, and wait for it."""
        return run_process([self.executable(name), *args], env or self.env,
                           cwd=self.workspace, timeout=timeout)

    def python(self, code: str) -> subprocess.CompletedProcess:
        """Run ``python -c code`` in the installed environment."""
        return run_process([sys.executable, '-c', code], self.env, cwd=self.workspace)


def copy_sources(destination: Path) -> None:
    """Copy what a source checkout of the package holds into ``destination``."""
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '*.nbi', '*.nbc', '*.egg-info')
    destination.mkdir(parents=True)
    for name in SOURCES:
        source = SOURCE_ROOT / name
        if source.is_dir():
            shutil.copytree(source, destination / name, ignore=ignore)
        elif source.is_file():
            shutil.copy2(source, destination / name)


def installed_env(prefix: Path, site_packages: Path) -> dict[str, str]:
    """Return ``os.environ`` with the install prefix first, as ``install/setup.bash`` does."""
    env = os.environ.copy()
    for name, value in (('PYTHONPATH', site_packages), ('AMENT_PREFIX_PATH', prefix)):
        env[name] = os.pathsep.join([str(value)] + [p for p in env.get(name, '').split(os.pathsep)
                                                    if p])
    env.pop('PYTHONVERBOSE', None)
    return env


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory) -> ColconInstall:
    """Build the package with colcon in a temporary workspace, once per test module."""
    assert COLCON.is_file(), f'{COLCON} not found: pip install colcon-core colcon-ros ' \
                             'colcon-python-setup-py into the venv of this interpreter'
    workspace = tmp_path_factory.mktemp('colcon_ws')
    copy_sources(workspace / 'src' / PACKAGE)
    env = os.environ.copy()
    env['COLCON_HOME'] = str(workspace / 'colcon_home')  # no user defaults leak in
    started = time.monotonic()
    result = run_process([COLCON, 'build', '--packages-select', PACKAGE,  # the README's
                          '--base-paths', workspace / 'src', '--build-base', workspace / 'build',
                          '--install-base', workspace / 'install'],
                         env, cwd=workspace, timeout=BUILD_TIMEOUT)
    build_seconds = time.monotonic() - started
    assert result.returncode == 0, f'colcon build failed:\n{result.stdout}\n{result.stderr}'
    prefix = workspace / 'install' / PACKAGE
    python_dir = f'python{sys.version_info.major}.{sys.version_info.minor}'
    site_packages = prefix / 'lib' / python_dir / 'site-packages'
    assert (site_packages / PACKAGE / '__init__.py').is_file(), \
        f'no installed copy of the package under {site_packages}'
    print(f'colcon build took {build_seconds:.1f} s')
    return ColconInstall(workspace, prefix, site_packages,
                         installed_env(prefix, site_packages), build_seconds)


def json_output(result: subprocess.CompletedProcess) -> dict:
    """Return the one JSON object an executable printed (and check it exited with 0)."""
    assert result.returncode == 0, f'exit status {result.returncode}\n{result.stderr}'
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1, f'expected one JSON line, got:\n{result.stdout}'
    return json.loads(lines[0])


def expected_record(gains: list[float], shape: str = 'circle') -> dict:
    """Return the core's metrics for ``gains`` on the default scenario."""
    return EpisodeRunner(load_scenario(shape=shape)).run([gains]).record(0)


def test_every_executable_is_installed_where_ros2_run_looks(colcon_install):
    for name in EXECUTABLES:
        path = colcon_install.executable(name)
        assert path.is_file(), f'{path} missing: check setup.cfg [install] install_scripts'
        assert os.access(path, os.X_OK), f'{path} is not executable'
        shebang = path.read_text().splitlines()[0]
        assert shebang.startswith('#!')
        assert Path(shebang[2:].split()[0]).parent == Path(sys.executable).parent, \
            f'{path} does not run the interpreter of this venv: {shebang}'


def test_data_files_are_installed(colcon_install):
    share = colcon_install.share
    for relative in ('package.xml', 'config/presets/default.yaml',
                     'config/presets/paper_literal.yaml', 'config/paper_gains.yaml',
                     'layouts/foxglove.json', 'layouts/plotjuggler.xml', 'launch/graph.launch.py',
                     'config/graph.yaml', 'config/certified/robust_default/gains.yaml',
                     'config/certified/robust_default/certificate.json'):
        assert (share / relative).is_file(), f'{share / relative} not installed'
    marker = colcon_install.prefix / 'share/ament_index/resource_index/packages' / PACKAGE
    assert marker.is_file(), 'the ament index does not list the package'


def test_the_installed_copy_and_its_config_are_used(colcon_install):
    result = colcon_install.python(
        'import json\n'
        'from ament_index_python.packages import get_package_prefix\n'
        'import diffdrive_pid\n'
        'from diffdrive_pid.core.scenario import config_dir, presets\n'
        'from diffdrive_pid.executables import EXECUTABLES\n'
        'print(json.dumps({"module": diffdrive_pid.__file__, "config": str(config_dir()),\n'
        '    "prefix": get_package_prefix("diffdrive_pid"), "presets": presets(),\n'
        '    "executables": EXECUTABLES}))\n')
    assert result.returncode == 0, result.stderr
    found = json.loads(result.stdout.strip().splitlines()[-1])
    assert Path(found['module']) == colcon_install.site_packages / PACKAGE / '__init__.py'
    assert Path(found['config']) == colcon_install.share / 'config'
    assert Path(found['prefix']) == colcon_install.prefix
    assert found['presets'] == ['default', 'paper_literal', 'realistic']
    assert found['executables'] == EXECUTABLES


def test_the_installed_layouts_are_found_through_the_ament_index(colcon_install):
    result = colcon_install.python(
        'from diffdrive_pid.records.layouts import layout_file\n'
        'print(layout_file("foxglove")); print(layout_file("plotjuggler"))\n')
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == [str(colcon_install.share / 'layouts' / name)
                                     for name in ('foxglove.json', 'plotjuggler.xml')]


def test_evaluate_reports_the_published_gains_as_diverged(colcon_install):
    record = json_output(colcon_install.run('evaluate', '--paper-gains', 'ga', '--json'))
    assert set(record) == set(METRIC_KEYS) | set(EFFORT_KEYS) | {'diverged', 't_diverged',
                                                                 'effort_cost', 'margins',
                                                                 'outcome'}
    assert record['outcome'] == 'diverged'
    assert record['margins']['azimuth']['stable'] is False  # kp2 = 191.8: far past ~64
    del record['margins']
    assert record['diverged'] is True
    assert 0.0 < record['t_diverged'] <= 5.0
    assert all(record[key] is None for key in METRIC_KEYS)
    assert record == expected_record(PAPER_GA_GAINS)


def test_evaluate_runs_the_installed_code_on_stable_gains(colcon_install):
    env = dict(colcon_install.env, PYTHONVERBOSE='1')  # the interpreter logs every file it loads
    result = colcon_install.run('evaluate', '--gains', *map(str, STABLE_GAINS),
                                '--trajectory', 'sine', '--json', env=env)
    record = json_output(result)
    assert record['diverged'] is False and record['t_diverged'] is None
    assert record['mse'] == pytest.approx(
        record['mse_x'] + record['mse_y'] + record['mse_theta'], rel=1e-12)
    expected = expected_record(STABLE_GAINS, 'sine')
    for key in METRIC_KEYS:
        assert math.isfinite(record[key])
        assert record[key] == pytest.approx(expected[key], rel=1e-9), key
    loaded = [Path(path) for path in
              re.findall(r"^# code object from '?([^'\n]+?)'?$", result.stderr, re.MULTILINE)]
    ours = [path for path in loaded if PACKAGE in path.parts[:-1]]
    assert any(path.name.split('.')[0] == 'evaluate' for path in ours), \
        'evaluate.py was not loaded'  # evaluate.py or __pycache__/evaluate.cpython-*.pyc
    outside = [path for path in ours
               if not str(path).startswith(str(colcon_install.site_packages / PACKAGE))]
    assert not outside, f'modules loaded from outside the install tree: {outside}'


def test_bad_arguments_exit_with_status_2(colcon_install):
    result = colcon_install.run('evaluate', '--gains', '1', '2', '--json')
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert 'Traceback' not in result.stderr


def test_ros2_run_tuner_abc_writes_its_outputs(colcon_install):
    """``ros2 run diffdrive_pid tuner --algo abc`` with a reduced budget, as ros2 run does it."""
    output = colcon_install.workspace / 'tuner-run'
    result = colcon_install.run('tuner', '--algo', 'abc', '--iterations', '8', '--seed', '2',
                                '--output', str(output))
    assert result.returncode == 0, result.stderr
    summary = json.loads((output / 'summary.json').read_text())
    assert summary['algorithm'] == 'abc' and summary['status'] == 'completed'
    assert summary['evaluations'] == summary['history'][-1]['evaluations']
    assert len(summary['history']) == 9
    gains = yaml.safe_load((output / 'gains.yaml').read_text())
    parameters = gains['/**']['ros__parameters']
    best = [parameters[loop][k] for loop in ('velocity', 'azimuth') for k in ('kp', 'ki', 'kd')]
    assert best + [parameters['lateral_gain']] == summary['best_gains']  # k_lat: 7th
    assert summary['metrics'] == expected_record(best)
    assert f'results: {output}' in result.stdout


ROS2 = os.environ.get('DIFFDRIVE_PID_ROS2') or shutil.which('ros2')


def sourced(colcon_install: ColconInstall, command: str,
            ros2_prefix: str = '') -> subprocess.CompletedProcess:
    """
    Run ``command`` in ``sh`` after the README's steps.

    ``. install/setup.sh`` (colcon makes ``setup.sh`` always, ``setup.bash`` only with
    colcon-bash), then the venv that holds the ROS wheels (and ros2cli) put on
    ``AMENT_PREFIX_PATH``.
    """
    script = 'set +u; . install/setup.sh; set -u\n'
    if ros2_prefix:
        script += f'export AMENT_PREFIX_PATH="$AMENT_PREFIX_PATH:{ros2_prefix}"\n'
    env = {key: value for key, value in os.environ.items()
           if key not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    return run_process(['sh', '-c', script + command], env, cwd=colcon_install.workspace)


def test_the_readme_colcon_test_and_test_result_commands_run(colcon_install):
    """
    Run ``colcon test --packages-select`` and ``colcon test-result`` as the README has them.

    One small test file only (``--pytest-args``): the whole suite is the other command.
    """
    workspace = colcon_install.workspace
    tests = workspace / 'src' / PACKAGE / 'test'
    tests.mkdir(exist_ok=True)
    for name in ('conftest.py', 'test_copyright.py'):  # a checkout's test folder, in part
        shutil.copy2(Path(__file__).with_name(name), tests / name)
    env = dict(os.environ, COLCON_HOME=str(workspace / 'colcon_home'))
    result = run_process([COLCON, 'test', '--packages-select', PACKAGE,
                          '--base-paths', workspace / 'src', '--build-base', workspace / 'build',
                          '--install-base', workspace / 'install', '--pytest-args',
                          tests / 'test_copyright.py'], env, cwd=workspace)
    assert result.returncode == 0, f'{result.stdout}\n{result.stderr}'
    result = run_process([COLCON, 'test-result', '--test-result-base', workspace / 'build',
                          '--verbose'], env, cwd=workspace)
    assert result.returncode == 0, f'{result.stdout}\n{result.stderr}'
    assert re.search(r'Summary: [1-9]\d* tests, 0 errors, 0 failures', result.stdout), \
        result.stdout


def test_the_readme_workflow_sources_setup_sh(colcon_install):
    assert (colcon_install.workspace / 'install' / 'setup.sh').is_file()
    result = sourced(colcon_install, f'{sys.executable} -c "from ament_index_python.packages '
                     'import get_package_prefix; print(get_package_prefix(\'diffdrive_pid\'))"')
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == str(colcon_install.prefix)


@pytest.mark.skipif(ROS2 is None, reason='the ros2 command line is not installed '
                    '(DIFFDRIVE_PID_ROS2 or ros2 on PATH)')
def test_ros2_finds_the_package_and_the_message_packages(colcon_install):
    prefix = str(Path(ROS2).resolve().parent.parent)
    result = sourced(colcon_install, f'{ROS2} pkg executables diffdrive_pid && '
                     f'{ROS2} interface show nav_msgs/msg/Odometry && '
                     f'{ROS2} run diffdrive_pid evaluate --gains 50 1 0.5 30 0 0.5 --json',
                     ros2_prefix=prefix)
    assert result.returncode == 0, result.stderr
    assert 'diffdrive_pid tuner' in result.stdout
    assert 'geometry_msgs/PoseWithCovariance pose' in result.stdout
    record, expected = json.loads(result.stdout.strip().splitlines()[-1]), \
        expected_record(STABLE_GAINS)
    assert {key: record[key] for key in expected} == expected
