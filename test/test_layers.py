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
The layers' rule, read from the source with ``ast`` (every import, at any depth).

    core <- physics <- tuning <- experiments
    records (reading recordings, the episode assembler; no ROS) over core
    ros (everything that imports rclpy) over core, physics, tuning and records
    cli (every executable's main) over all; nothing imports cli

A layer may import itself and the layers listed for it; rclpy and the ROS message packages
only in ``ros/`` and ``cli/``.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / 'diffdrive_pid'
ALLOWED = {
    'core': {'core'},
    'physics': {'core', 'physics'},
    'tuning': {'core', 'physics', 'tuning'},
    'experiments': {'core', 'physics', 'tuning', 'experiments'},
    'records': {'core', 'records'},
    'ros': {'core', 'physics', 'tuning', 'records', 'ros'},
    'cli': {'core', 'physics', 'tuning', 'experiments', 'records', 'ros', 'cli'},
    # the package's top: the executables' table and ``python -m``; they import cli by name
    # only (strings in EXECUTABLES), and the core's errors
    'top': {'top', 'core'},
}
ROS_ONLY = ('rclpy', 'rosidl_runtime_py', 'rosgraph_msgs', 'std_msgs', 'std_srvs',
            'nav_msgs', 'geometry_msgs', 'sensor_msgs', 'builtin_interfaces', 'rcl_interfaces',
            'diagnostic_msgs')


def layer_of(path: Path) -> str:
    parts = path.relative_to(PACKAGE).parts
    return parts[0] if len(parts) > 1 else 'top'


def imports(path: Path) -> list[tuple[int, str]]:
    """Return ``(line, module)`` for every import in ``path`` (relative ones resolved)."""
    tree = ast.parse(path.read_text(), str(path))
    package = ['diffdrive_pid', *path.relative_to(PACKAGE).parts[:-1]]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = '.'.join(package[:len(package) - node.level + 1])
                module = f'{base}.{node.module}' if node.module else base
            else:
                module = node.module
            found.append((node.lineno, module))
            if module == 'diffdrive_pid':  # from diffdrive_pid import core
                found += [(node.lineno, f'diffdrive_pid.{alias.name}') for alias in node.names
                          if not alias.name.startswith('_')]  # __version__: the top's own
    return found


def target_layer(module: str) -> str | None:
    parts = module.split('.')
    if parts[0] != 'diffdrive_pid' or len(parts) == 1:
        return None  # another package, or the package's own __init__ (its version)
    return parts[1] if parts[1] in ALLOWED else 'top'


def violations() -> list[str]:
    found = []
    for path in sorted(PACKAGE.rglob('*.py')):
        layer = layer_of(path)
        where = path.relative_to(PACKAGE.parent)
        for line, module in imports(path):
            target = target_layer(module)
            if target is not None and target not in ALLOWED[layer]:
                found.append(f'{where}:{line}: {layer} imports {module} ({target})')
            if module.split('.')[0] in ROS_ONLY and layer not in ('ros', 'cli'):
                found.append(f'{where}:{line}: {layer} imports {module} (ROS)')
    return found


def test_every_import_follows_the_layers():
    assert violations() == []


@pytest.mark.parametrize('source, expected', [
    ('from diffdrive_pid.cli.common import fail\n', 'core imports diffdrive_pid.cli.common (cli)'),
    ('def f():\n    import rclpy\n', 'core imports rclpy (ROS)'),
    ('from ..ros import messages\n', 'core imports diffdrive_pid.ros (ros)'),
])
def test_the_rule_catches_an_import_against_it(tmp_path, monkeypatch, source, expected):
    fake = tmp_path / 'diffdrive_pid'
    (fake / 'core').mkdir(parents=True)
    (fake / 'core' / 'bad.py').write_text(source)
    monkeypatch.setattr(__import__(__name__), 'PACKAGE', fake)
    assert [v.split(': ', 1)[1] for v in violations()] == [expected]


MAX_MODULE_LINES = 700
MAX_FUNCTION_LINES = 80


def oversized() -> list[str]:
    """Return every module over ``MAX_MODULE_LINES`` and function over ``MAX_FUNCTION_LINES``."""
    found = []
    for path in sorted(PACKAGE.rglob('*.py')):
        source = path.read_text()
        where = path.relative_to(PACKAGE.parent)
        lines = source.count('\n')
        if lines > MAX_MODULE_LINES:
            found.append(f'{where}: {lines} lines')
        for node in ast.walk(ast.parse(source, str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    found.append(f'{where}:{node.lineno}: {node.name} is {length} lines')
    return found


def test_no_module_over_700_lines_and_no_function_over_80():
    """Issue 17's size rule (the SIMD kernel's stage functions in fast_stages.py keep it too)."""
    assert oversized() == []


def test_the_size_rule_catches_a_long_function(tmp_path, monkeypatch):
    fake = tmp_path / 'diffdrive_pid'
    (fake / 'core').mkdir(parents=True)
    body = ''.join(f'    x{i} = {i}\n' for i in range(MAX_FUNCTION_LINES))
    (fake / 'core' / 'long.py').write_text(f'def long():\n{body}')
    monkeypatch.setattr(__import__(__name__), 'PACKAGE', fake)
    assert oversized() == ['diffdrive_pid/core/long.py:1: long is 81 lines']
