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

"""Every transcript the README quotes is made by a registered command (bench/)."""

from pathlib import Path
import re
import subprocess
import sys

ROOT = Path(__file__).resolve().parent.parent


def test_every_quoted_transcript_has_its_command():
    quoted = re.findall(r'<!-- transcript: ([\w-]+) -->', (ROOT / 'README.md').read_text())
    assert quoted  # the README quotes some
    done = subprocess.run([sys.executable, str(ROOT / 'bench' / 'readme_transcripts.py'),
                           '--list'], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    listed = [line.split()[0] for line in done.stdout.splitlines()]
    assert listed == quoted
    for name in quoted:  # each block is a command's output, not a hand-edited excerpt
        block = re.search(rf'<!-- transcript: {name} -->\n```\n\$ (.*?)\n', (ROOT / 'README.md')
                          .read_text())
        assert block and block[1].startswith('.venv/bin/python -m diffdrive_pid '), name
