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
Run the commands whose transcripts the README and docs quote, and write their output back.

A quoted transcript sits between ``<!-- transcript: NAME -->`` and ``<!-- /transcript -->``
in a Markdown file; ``TRANSCRIPTS`` says which command makes it. Each command runs from the
repository root with its own output folder, and its block is rewritten as::

    $ <the command as a user types it>
    <its stdout, the progress lines folded into one "...">

with the output folder shown as ``runs/<date-time>-...``, as a user sees it. So a transcript
cannot go stale: run this after a change and commit what it wrote (files are replaced
atomically). ``--list`` prints the names and commands without running them; ``--only NAME``
runs some. It prints each command's wall time.

    .venv/bin/python bench/readme_transcripts.py [--list] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import re
import shlex
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parent.parent
FILES = ('README.md', 'docs/model.md', 'docs/mujoco.md')
BLOCK = re.compile(r'(<!-- transcript: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /transcript -->)',
                   re.S)
# name: (the command after `.venv/bin/python -m diffdrive_pid`, the run folder it names)
TRANSCRIPTS = {
    'tuner-realistic': ('tuner --algo abc --preset realistic',
                        'runs/<date-time>-abc-circle-seed0'),
    'tuner-robust': ('tuner --algo abc --scenarios config/scenario_sets/robust_default.yaml '
                     '--warm-start rule', 'runs/<date-time>-abc-robust_default-seed0'),
}
PROGRESS = re.compile(r'^iteration ')


def blocks(text: str) -> list[str]:
    """Return the transcript names quoted in ``text``, in order."""
    return [match['name'] for match in BLOCK.finditer(text)]


def transcript(name: str) -> tuple[str, float]:
    """Run transcript ``name``'s command; return its block and its wall time in seconds."""
    command, shown_folder = TRANSCRIPTS[name]
    with tempfile.TemporaryDirectory(prefix='transcript-') as folder:
        output = Path(folder) / 'run'
        started = time.monotonic()
        done = subprocess.run([sys.executable, '-m', 'diffdrive_pid', *shlex.split(command),
                               '--output', str(output)], cwd=ROOT, capture_output=True,
                              text=True, env=dict(os.environ, PYTHONUNBUFFERED='1'))
        seconds = time.monotonic() - started
    if done.returncode != 0:
        raise SystemExit(f'readme_transcripts: {name}: exit {done.returncode}: '
                         f'{done.stderr.strip().splitlines()[-1:] or ""}')
    lines, folded = [], False
    for line in done.stdout.replace(str(output), shown_folder).splitlines():
        if PROGRESS.match(line):
            if not folded:
                lines.append('...')
            folded = True
            continue
        lines.append(line.rstrip())
    body = '\n'.join(['```', f'$ .venv/bin/python -m diffdrive_pid {command}', *lines, '```'])
    return body + '\n', seconds


def rewrite(path: Path, made: dict[str, str]) -> None:
    """Replace the blocks of ``path`` named in ``made``; atomically."""
    text = path.read_text()

    def replace(match: re.Match) -> str:
        name = match['name']
        if name not in made:
            return match[0]
        return match[1] + made[name] + match[4]
    new = BLOCK.sub(replace, text)
    if new != text:
        temporary = path.with_suffix(path.suffix + '.tmp')
        temporary.write_text(new)
        os.replace(temporary, path)


def main() -> int:
    """Entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--list', action='store_true', help='print the transcripts, run none')
    parser.add_argument('--only', nargs='+', metavar='NAME', help='run only these')
    args = parser.parse_args()
    quoted = {name: path for path in FILES if (ROOT / path).exists()
              for name in blocks((ROOT / path).read_text())}
    unknown = sorted(set(quoted) - set(TRANSCRIPTS))
    if unknown:
        raise SystemExit(f'readme_transcripts: quoted but not registered: {", ".join(unknown)}')
    names = args.only or list(quoted)
    for name in names:
        if name not in TRANSCRIPTS:
            raise SystemExit(f'readme_transcripts: unknown transcript {name!r} '
                             f'(known: {", ".join(TRANSCRIPTS)})')
    if args.list:
        for name in names:
            print(f'{name:28s} {quoted.get(name, "(not quoted)"):16s} {TRANSCRIPTS[name][0]}')
        return 0
    made = {}
    for name in names:
        made[name], seconds = transcript(name)
        print(f'{name}: {seconds:.1f} s wall', flush=True)
    for path in FILES:
        if (ROOT / path).exists():
            rewrite(ROOT / path, made)
    return 0


if __name__ == '__main__':
    sys.exit(main())
