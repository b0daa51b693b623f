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
``package.xml`` is well-formed format 3 and declares every dependency the code imports.

Imports are read with ``ast`` from the package (run dependencies) and from the tests
(test dependencies); each third-party module maps to its rosdep key below.
"""

import ast
from pathlib import Path
import sys
import xml.etree.ElementTree as ElementTree

import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
PACKAGE = 'diffdrive_pid'
# Top-level module -> rosdep key. ROS packages (rclpy, *_msgs, ...) are their own key.
ROSDEP_KEYS = {
    'numpy': 'python3-numpy',
    'yaml': 'python3-yaml',
    'numba': 'python3-numba',
    'mcap': 'python3-mcap-pip',
    'matplotlib': 'python3-matplotlib',
    'scipy': 'python3-scipy',
    'pytest': 'python3-pytest',
    'rosbags': 'python3-rosbags-pip',
    'control': 'python3-control',
    'llvmlite': 'python3-llvmlite',
    'cma': 'python3-cma-pip',
    'pymoo': 'python3-pymoo-pip',
    'mujoco': 'python3-mujoco-pip',
    'ray': 'python3-ray-pip',
    'markdown_it': 'python3-markdown-it',
    'foxglove': 'python3-foxglove-sdk-pip',  # the live view (the foxglove-sdk distribution)
    'websockets': 'python3-websockets',  # the live view's test client
    'google': 'python3-protobuf',  # google.protobuf: the test decodes SceneUpdate with it
}
ROS_MODULES = ('rclpy', 'ament_index_python', 'ament_flake8', 'ament_pep257', 'builtin_interfaces',
               'rcl_interfaces', 'rosgraph_msgs', 'std_srvs', 'launch', 'launch_ros')
BUILD_ONLY = ('setuptools',)  # setup.py's own import, provided by the build tool
RUN_TAGS = ('depend', 'exec_depend')
TEST_TAGS = ('depend', 'exec_depend', 'test_depend')


def manifest() -> ElementTree.Element:
    """Return the parsed ``package.xml`` root."""
    return ElementTree.parse(PACKAGE_ROOT / 'package.xml').getroot()


def declared(root: ElementTree.Element, tags: tuple[str, ...]) -> set[str]:
    """Return the dependency names under the given tags."""
    return {element.text.strip() for tag in tags for element in root.findall(tag)}


def imported_modules(folder: str) -> set[str]:
    """Return the top-level third-party modules imported anywhere under ``folder``."""
    modules = set()
    for path in (PACKAGE_ROOT / folder).rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'), str(path))):
            if isinstance(node, ast.Import):
                modules.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                modules.add(node.module.split('.')[0])
    local = {path.stem for path in (PACKAGE_ROOT / folder).glob('*.py')}  # e.g. test helpers
    first_party = {PACKAGE, '__future__'} | local
    return {m for m in modules if m not in sys.stdlib_module_names and m not in first_party}


def rosdep_key(module: str) -> str:
    """Return the rosdep key of a top-level module (``KeyError`` if unknown)."""
    if module in ROS_MODULES or module.endswith('_msgs'):
        return module
    return ROSDEP_KEYS[module]


def missing(modules: set[str], keys: set[str]) -> list[str]:
    """Return ``module -> key`` lines for modules whose key is not declared."""
    lines = []
    for module in sorted(modules - set(BUILD_ONLY)):
        try:
            key = rosdep_key(module)
        except KeyError:
            lines.append(f'{module}: no rosdep key known (add it to ROSDEP_KEYS and package.xml)')
            continue
        if key not in keys:
            lines.append(f'{module} -> <{key}> is not declared')
    return lines


@pytest.mark.linter
@pytest.mark.xmllint
def test_package_xml_is_format_3():
    root = manifest()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    children = [child.tag for child in root]
    for required in ('name', 'version', 'description', 'maintainer', 'license'):
        assert required in children, f'package.xml has no <{required}>'
    assert children[:2] == ['name', 'version'], 'format 3 wants <name> then <version> first'
    assert root.findtext('name') == PACKAGE
    assert root.findtext('license') == 'Apache-2.0'
    assert root.find('maintainer').get('email'), '<maintainer> needs an email attribute'
    assert root.findtext('export/build_type') == 'ament_python'


@pytest.mark.linter
@pytest.mark.xmllint
def test_package_xml_version_matches_the_code():
    from diffdrive_pid import __version__
    assert manifest().findtext('version') == __version__
    assert f"version='{__version__}'" in (PACKAGE_ROOT / 'setup.py').read_text()


@pytest.mark.linter
@pytest.mark.xmllint
def test_package_xml_declares_what_the_package_imports():
    modules = imported_modules(PACKAGE) | imported_modules('launch')  # launch files run too
    problems = missing(modules, declared(manifest(), RUN_TAGS))
    assert not problems, 'run dependencies missing from package.xml:\n' + '\n'.join(problems)


@pytest.mark.linter
@pytest.mark.xmllint
def test_package_xml_declares_what_the_tests_import():
    modules = imported_modules('test')
    for folder in ('launch_scripts', 'bench'):
        if (PACKAGE_ROOT / folder).is_dir():
            modules |= imported_modules(folder)
    problems = missing(modules, declared(manifest(), TEST_TAGS))
    assert not problems, 'test dependencies missing from package.xml:\n' + '\n'.join(problems)


def test_the_import_scan_sees_the_core_dependencies():
    modules = imported_modules(PACKAGE)
    assert {'numpy', 'numba', 'yaml'} <= modules
    assert missing({'numpy', 'left_pad'}, {'python3-numpy'}) == [
        'left_pad: no rosdep key known (add it to ROSDEP_KEYS and package.xml)']
