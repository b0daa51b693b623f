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
A hostile run: bad inputs against every executable, and the tally the issue asks for.

    python bench/hostile_run.py        (ROS_DOMAIN_ID 63 unless set; about 4 minutes)

Each case must end in one line on stderr and exit 2; the tally counts clean exits, other
one-line exits, tracebacks, hangs (90 s), lines that repeat their prefix (``tuner: error:
tuner: ...``) and data lost (a previous run or recording changed). Each probe is a fault during
a run instead (a closed stdout, a signal, a second run on the same folder, a failure after the
search): it must keep the results, ``kept`` or ``LOST`` in the tally, with the exit status it
expects.
"""

import importlib.util
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from diffdrive_pid.ros.mcap_ros2 import McapReader, McapWriter  # noqa: E402 (after the path)

WORK = Path(tempfile.mkdtemp(prefix='diffdrive_pid_hostile_'))
ENV = dict(os.environ, PYTHONPATH=str(ROOT), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
ENV.setdefault('ROS_DOMAIN_ID', '63')
ENV.setdefault('ROS_LOG_DIR', str(WORK / 'roslog'))


def write(name: str, content) -> str:
    """Write a file of the hostile inputs; returns its path."""
    path = WORK / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return str(path)


def executable(*args: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
    """Run ``python -m diffdrive_pid ARGS``."""
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def inputs() -> dict:
    """Write the hostile files; returns their paths by name."""
    laughs = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    laughs += [f'a{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * 9) + ']' for i in range(1, 10)]
    files = {
        'bomb': write('bomb.yaml', '\n'.join(laughs) + '\n'),
        'latin1': write('latin1.yaml', b'robot: {R: 0.05}\n# caf\xe9\n'),
        'huge_number': write('huge.yaml', 'robot: {R: 1e999}\n'),
        'big_int': write('bigint.yaml', 'sensing: {seed: ' + '9' * 5000 + '}\n'),
        'seed70': write('seed70.yaml', f'sensing: {{seed: {2 ** 70}}}\n'),
        't_end': write('tend.yaml', 'trajectory: {t_end: 10000000.0}\n'),
        'dt': write('dt.yaml', 'sampling: {dt: 1.0e-300}\n'),
        'substeps': write('sub.yaml', 'sampling: {substeps: 100000000}\n'),
        'long_list': write('list.yaml', '- 1\n' * 3_000_000),
        'deep': write('deep.yaml', '[' * 50_000 + ']' * 50_000),
        'wrong_keys': write('keyed.yaml', 'nobody:\n  ros__parameters: {x: 1}\n'),
        'a_file': write('afile.txt', 'x'),
        'garbage': write('garbage.mcap', os.urandom(4096)),
        'recording': write('rec.mcap', b'precious'),
    }
    os.mkfifo(WORK / 'nobody_writes.fifo')  # a named pipe with no writer: open() would block
    files['fifo'] = str(WORK / 'nobody_writes.fifo')
    (WORK / 'dirout' / 'summary.json').mkdir(parents=True)
    (WORK / 'adir.mcap').mkdir()
    with McapWriter(WORK / 'deep.mcap') as writer:
        writer.add_metadata('diffdrive_pid.run', {'scenario': '[' * 100_000 + ']' * 100_000})
    executable('tuner', '--algo', 'ga', '--iterations', '1', '--output', str(WORK / 'run'),
               '--quiet')
    return files


def cases(f: dict) -> list:
    """Return ``(name, arguments)`` of each hostile case."""
    ga = ['evaluate', '--paper-gains', 'ga']
    run, seed70, gains = str(WORK / 'run'), str(2 ** 70), ['nan', '1', '1', '1', '1', '1']
    return [
        ('evaluate non-UTF-8 config', ga + ['--config', f['latin1']]),
        ('evaluate alias bomb', ga + ['--config', f['bomb']]),
        ('evaluate 1e999', ga + ['--config', f['huge_number']]),
        ('evaluate 5000-digit seed', ga + ['--config', f['big_int']]),
        ('evaluate seed 2^70', ga + ['--config', f['seed70']]),
        ('evaluate t_end 1e7', ga + ['--config', f['t_end']]),
        ('evaluate dt 1e-300', ga + ['--config', f['dt']]),
        ('evaluate substeps 1e8', ga + ['--config', f['substeps']]),
        ('evaluate 3M-item YAML list', ga + ['--config', f['long_list']]),
        ('evaluate 50k-deep YAML', ga + ['--config', f['deep']]),
        ('evaluate --config /dev/zero', ga + ['--config', '/dev/zero']),
        ('evaluate --config a folder', ga + ['--config', str(WORK)]),
        ('evaluate --config a FIFO nobody writes', ga + ['--config', f['fifo']]),
        ('certify --thresholds a FIFO', ['certify', f['fifo'], '--thresholds', f['fifo']]),
        ('controller --gains-file a FIFO', ['controller', '--gains-file', f['fifo']]),
        ('evaluate --gains-file bomb', ['evaluate', '--gains-file', f['bomb']]),
        ('evaluate --gains-file wrong keys', ['evaluate', '--gains-file', f['wrong_keys']]),
        ('evaluate --gains nan', ['evaluate', '--gains'] + gains),
        ('evaluate --scenarios bomb', ga + ['--scenarios', f['bomb']]),
        ('tuner --seed 2^70', ['tuner', '--algo', 'abc', '--seed', seed70]),
        ('tuner --population 1e9', ['tuner', '--algo', 'ga', '--population', '1000000000']),
        ('tuner --algo-config bomb', ['tuner', '--algo', 'abc', '--algo-config', f['bomb']]),
        ('tuner --scenarios bomb', ['tuner', '--algo', 'abc', '--scenarios', f['bomb']]),
        ('tuner --warm-start nan', ['tuner', '--algo', 'abc', '--warm-start'] + gains),
        ('tuner --output existing run', ['tuner', '--algo', 'ga', '--output', run]),
        ('tuner --output is a file', ['tuner', '--algo', 'ga', '--output', f['a_file']]),
        ('tuner --output summary.json is a folder',
         ['tuner', '--algo', 'ga', '--output', str(WORK / 'dirout')]),
        ('tuner -p seed:=abc', ['tuner', '--algo', 'abc', '--ros-args', '-p', 'seed:=abc']),
        ('tuner -p population:=1.5',
         ['tuner', '--algo', 'abc', '--ros-args', '-p', 'population:=1.5']),
        ('recorder -o existing', ['recorder', '-o', f['recording'], '--all']),
        ('recorder -o a folder', ['recorder', '-o', str(WORK / 'adir.mcap'), '--all']),
        ('recorder -o missing folder', ['recorder', '-o', str(WORK / 'no' / 'x.mcap'), '--all',
                                        '--duration', '0.2']),
        ('replay deep JSON metadata', ['replay', str(WORK / 'deep.mcap')]),
        ('replay random bytes', ['replay', f['garbage']]),
        ('replay a folder', ['replay', str(WORK)]),
        ('replay --plot into a file', ['replay', f['garbage'], '--plot', f['a_file']]),
        ('controller -p velocity.kp:=120',
         ['controller', '--ros-args', '-p', 'velocity.kp:=120']),
        ('controller -p velocity.kp:=-1.0',
         ['controller', '--ros-args', '-p', 'velocity.kp:=-1.0']),
        ('controller -p velocity.kp:=nan',
         ['controller', '--ros-args', '-p', 'velocity.kp:=.nan']),
        ('simulator -p sampling.dt:=1e-300',
         ['simulator', '--ros-args', '-p', 'sampling.dt:=1.0e-300']),
        ('simulator -p sensing.seed:=2^70',
         ['simulator', '--ros-args', '-p', f'sensing.seed:={seed70}']),
        ('simulator -p mode:=fast', ['simulator', '--ros-args', '-p', 'mode:=fast']),
        ('simulator -p retry_timeout:=0.0',
         ['simulator', '--ros-args', '-p', 'retry_timeout:=0.0']),
        ('trajectory --config bomb', ['trajectory', '--config', f['bomb']]),
        ('episode without a graph', ['episode', '--paper-gains', 'ga', '--wait', '2']),
        ('episode --timeout -1', ['episode', '--paper-gains', 'ga', '--timeout', '-1']),
        ('tuner graph, no graph, namespaced',
         ['tuner', '--algo', 'abc', '--backend', 'graph', '--ros-args', '-r', '__ns:=/nobody']),
        ('episode --simulator-node not a name',
         ['episode', '--paper-gains', 'ga', '--simulator-node', 'bad-name']),
        ('episode --controller-node nobody runs', ['episode', '--paper-gains', 'ga',
                                                   '--controller-node', 'nobody', '--wait', '2']),
        ('tuner --controller-node on the model', ['tuner', '--algo', 'abc', '--controller-node',
                                                  'left']),
    ]


def repeats_prefix(name: str, line: str) -> bool:
    """Tell whether an error line says its program or ``error:`` twice (``tuner: tuner:``)."""
    head = f'diffdrive_pid {name}: error: '
    rest = line[len(head):] if line.startswith(head) else ''
    return rest.startswith((f'{name}: ', 'error: '))


def start(*args: str) -> subprocess.Popen:
    """Start ``python -m diffdrive_pid ARGS`` in a process group of its own."""
    return subprocess.Popen([sys.executable, '-m', 'diffdrive_pid', *args], env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def ended(process: subprocess.Popen, timeout: float = 90.0) -> tuple[int, str]:
    """Wait for ``process``; returns its status and stderr (its group killed at the timeout)."""
    try:
        _, stderr = process.communicate(timeout=timeout)
        return process.returncode, stderr
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def progress(process: subprocess.Popen) -> bool:
    """Read the tuner's stdout up to its first progress line (False: it ended before one)."""
    return any(line.startswith('iteration') for line in process.stdout)


def status_of(folder: Path) -> str | None:
    """Return the ``status`` of ``folder/summary.json`` (None without one)."""
    try:
        return json.loads((folder / 'summary.json').read_text())['status']
    except (OSError, ValueError, KeyError):
        return None


def probe_closed_stdout() -> tuple[int, str, bool]:
    """``tuner ... | true``: exit 1, one line, the results written."""
    out = WORK / 'probe-stdout'
    reader, writer = os.pipe()
    os.close(reader)
    try:
        result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'tuner', '--algo', 'ga',
                                 '--iterations', '2', '--output', str(out)], env=ENV,
                                stdout=writer, stderr=subprocess.PIPE, text=True, timeout=90)
    finally:
        os.close(writer)
    return result.returncode, result.stderr, (result.returncode, status_of(out)) == (
        1, 'completed')


def probe_signal(number: int, *extra: str, group: bool = False):
    """Return a probe: ``number`` to the tuner mid-search keeps the best (exit 128 + n)."""
    def probe() -> tuple[int, str, bool]:
        out = WORK / f'probe-{signal.Signals(number).name}{"-".join(("",) + extra)}'
        process = start('tuner', '--algo', 'abc', '--output', str(out), *extra)
        if progress(process):
            (os.killpg if group else os.kill)(process.pid, number)
        code, stderr = ended(process)
        kept = (code, status_of(out)) == (128 + number, 'interrupted')
        if '--record' in extra:
            kept = kept and McapReader(out / 'run.mcap').complete
        return code, stderr, kept
    return probe


def probe_recorder(number: int):
    """Return a probe: ``number`` to a recorder finishes its MCAP (footer and all)."""
    def probe() -> tuple[int, str, bool]:
        out = WORK / f'probe-{signal.Signals(number).name}.mcap'
        process = start('recorder', '-o', str(out), '--all')
        deadline = time.monotonic() + 60
        while not out.exists() and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)  # the file is opened after the signals are taken
        process.send_signal(number)
        code, stderr = ended(process)
        return code, stderr, code == 0 and McapReader(out).complete
    return probe


def probe_two_tuners() -> tuple[int, str, bool]:
    """Start a second tuner on a running one's folder: exit 2 naming the first's pid."""
    out = WORK / 'probe-busy'
    first = start('tuner', '--algo', 'random', '--evaluations', '10000000', '--output', str(out))
    try:
        progress(first)
        second = executable('tuner', '--algo', 'ga', '--iterations', '1', '--output', str(out),
                            '--overwrite')
    finally:
        os.killpg(first.pid, signal.SIGKILL)
        first.wait()
    return second.returncode, second.stderr, second.returncode == 2 and \
        f'pid {first.pid}' in second.stderr and status_of(out) is None


def probe_study_folder() -> tuple[int, str, bool]:
    """``reproduce --algorithms`` into a folder with a study: exit 2, the study untouched."""
    out = WORK / 'probe-study'
    out.mkdir()
    (out / 'study.json').write_text('precious')
    result = executable('reproduce', '--algorithms', 'random', '--seeds', '1', '--evaluations',
                        '20', '--workers', '1', '--output', str(out))
    return result.returncode, result.stderr, result.returncode == 2 and \
        (out / 'study.json').read_text() == 'precious'


def probe_after_the_search() -> tuple[int, str, bool]:
    """Margins of absurd gains raise after the search: the search written, exit 1 (or 2)."""
    out = WORK / 'probe-absurd'
    config = write('absurd.yaml', 'batch_size: 4\nevaluations: 4\nlower: 1.0e300\n'
                                  'upper: 1.0e308\n')
    result = executable('tuner', '--algo', 'random', '--algo-config', config, '--output', str(out))
    refused = result.returncode == 2 and status_of(out) is None  # bounds checked at the start
    return result.returncode, result.stderr, refused or (result.returncode, status_of(out)) == (
        1, 'failed')


def probes() -> list:
    """Return ``(name, probe)`` of each fault probe; a probe returns (status, stderr, kept)."""
    found = [('tuner | a closed stdout', probe_closed_stdout)]
    found += [(f'tuner --record, {signal.Signals(n).name}', probe_signal(n, '--record'))
              for n in (signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1)]
    found += [(f'recorder, {signal.Signals(n).name}', probe_recorder(n))
              for n in (signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1)]
    if importlib.util.find_spec('ray') is not None:
        found += [('tuner --cluster ray, SIGTERM to its group',
                   probe_signal(signal.SIGTERM, '--cluster', 'ray', group=True))]
    found += [('two tuners on one --output', probe_two_tuners),
              ('reproduce --algorithms over a study', probe_study_folder),
              ('tuner, margins of absurd gains after the search', probe_after_the_search)]
    return found


def run_probes(tally: dict) -> None:
    """Run every probe; print one line each and add to ``tally``."""
    for name, probe in probes():
        start_time = time.monotonic()
        try:
            code, stderr, kept = probe()
        except subprocess.TimeoutExpired:
            tally['hang'] += 1
            print(f'hang         {name}')
            continue
        tally['traceback'] += 'Traceback' in stderr
        tally['results kept' if kept else 'results lost'] += 1
        lines = [line for line in stderr.strip().splitlines() if line.strip()]
        print(f'{"kept" if kept else "LOST":12s} rc={code:3d} '
              f'{time.monotonic() - start_time:5.1f} s  {name}: {(lines or [""])[-1][:140]}',
              flush=True)


def main() -> int:
    """Run every case and probe; print one line each and the tally."""
    files = inputs()
    before = {p.name: p.read_bytes() for p in (WORK / 'run').iterdir()}
    tally = dict.fromkeys(('clean exit 2', 'other one-line exit', 'traceback', 'hang',
                           'multi-line', 'repeated prefix'), 0)
    for name, args in cases(files):
        if args[0] == 'tuner' and '--output' not in args:
            args = args[:1] + ['--output', str(WORK / f'tuner-{len(name)}')] + args[1:]
        start = time.monotonic()
        try:
            result = executable(*args)
        except subprocess.TimeoutExpired:
            tally['hang'] += 1
            print(f'hang         {name}')
            continue
        lines = [line for line in result.stderr.strip().splitlines()
                 if line.strip() and not line.startswith(('[ERROR]', '[WARN]'))]
        kind = ('traceback' if 'Traceback' in result.stderr else
                'multi-line' if len(lines) != 1 else
                'repeated prefix' if repeats_prefix(args[0], lines[0]) else
                'clean exit 2' if result.returncode == 2 else 'other one-line exit')
        tally[kind] += 1
        print(f'{kind:12s} rc={result.returncode:3d} {time.monotonic() - start:5.1f} s  '
              f'{name}: {(lines or [""])[-1][:140]}', flush=True)
    after = {p.name: p.read_bytes() for p in (WORK / 'run').iterdir()}
    tally['data lost'] = int(after != before) + int(
        Path(files['recording']).read_bytes() != b'precious')
    tally.update({'results kept': 0, 'results lost': 0})
    run_probes(tally)
    print(json.dumps(tally))
    shutil.rmtree(WORK, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
