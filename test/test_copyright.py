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
Every Python file starts with the copyright line and the Apache-2.0 notice.

ament_copyright is not on PyPI for Jazzy, so this test does its job for the one licence the
package uses: an optional ``#!`` line, then ``# Copyright <year> The diffdrive_pid Authors``
and the twelve lines of the Apache-2.0 notice, exactly.
"""

from pathlib import Path
import re

import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
CHECKED = ('diffdrive_pid', 'test', 'launch', 'launch_scripts', 'bench', 'setup.py')
COPYRIGHT = re.compile(r'# Copyright \d{4}(-\d{4})? The diffdrive_pid Authors')
APACHE_NOTICE = """\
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
# limitations under the License.""".splitlines()


def python_files() -> list[Path]:
    """Return every ``.py`` file the linters check, relative to the package root."""
    files = []
    for name in CHECKED:
        path = PACKAGE_ROOT / name
        if path.is_file():
            files.append(path)
        elif path.is_dir():
            files += [p for p in path.rglob('*.py') if '__pycache__' not in p.parts]
    return sorted(p.relative_to(PACKAGE_ROOT) for p in files)


def header_problem(path: Path) -> str | None:
    """Return why ``path`` lacks the header, or None when it has it."""
    lines = path.read_text(encoding='utf-8').splitlines()
    if lines and lines[0].startswith('#!'):
        lines = lines[1:]
    if not lines or not COPYRIGHT.fullmatch(lines[0]):
        return 'no "# Copyright <year> The diffdrive_pid Authors" first line'
    notice = lines[1:1 + len(APACHE_NOTICE)]
    for number, (found, expected) in enumerate(zip(notice, APACHE_NOTICE), start=2):
        if found != expected:
            return f'Apache-2.0 notice differs at header line {number}: {found!r}'
    if len(notice) < len(APACHE_NOTICE):
        return 'Apache-2.0 notice is incomplete'
    return None


def test_the_checked_files_are_found():
    files = python_files()
    assert Path('setup.py') in files
    assert Path('diffdrive_pid/core/model.py') in files
    assert Path('test/test_copyright.py') in files


def test_a_file_without_the_notice_is_reported(tmp_path):
    bare = tmp_path / 'bare.py'
    bare.write_text('# Copyright 2026 The diffdrive_pid Authors\n"""No licence."""\n')
    assert 'notice' in header_problem(bare)
    other = tmp_path / 'other.py'
    other.write_text('# Copyright 2026 Somebody Else\n' + '\n'.join(APACHE_NOTICE) + '\n')
    assert 'Copyright' in header_problem(other)
    good = tmp_path / 'good.py'
    good.write_text('#!/usr/bin/env python3\n# Copyright 2026 The diffdrive_pid Authors\n'
                    + '\n'.join(APACHE_NOTICE) + '\n')
    assert header_problem(good) is None


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright():
    problems = [f'{path}: {problem}' for path in python_files()
                if (problem := header_problem(PACKAGE_ROOT / path)) is not None]
    assert not problems, \
        'Files without the copyright and Apache-2.0 header:\n' + '\n'.join(problems)
