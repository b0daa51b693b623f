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

"""Result files: never replaced silently, both or neither, written atomically."""

import errno
import json
import os
from pathlib import Path
import signal
import subprocess
import sys

from diffdrive_pid.core import files
from diffdrive_pid.core.errors import RunFailure, UsageError
from diffdrive_pid.ros.mcap_ros2 import McapReader, McapWriter, RecordError
from diffdrive_pid.tuning.runs import LOCK_FILE, prepare_run_dir, write_results
import pytest

FAULTS = Path(__file__).resolve().parent / 'fault_injection'  # its sitecustomize.py


def run(*args, timeout=120):
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *args], capture_output=True,
                          text=True, timeout=timeout, env=os.environ.copy())


def one_error_line(result, status=2) -> str:
    assert result.returncode == status, (result.stdout, result.stderr)
    assert 'Traceback' not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


# --- item 7: no silent overwrite ------------------------------------------------------------

def test_recorder_refuses_an_existing_file_unless_overwrite(tmp_path):
    out = tmp_path / 'run.mcap'
    out.write_bytes(b'precious')
    line = one_error_line(run('recorder', '-o', str(out), '--all', '--duration', '0.2'))
    assert f'{out} exists' in line and '--overwrite' in line
    assert out.read_bytes() == b'precious'
    result = run('recorder', '-o', str(out), '--all', '--duration', '0.2', '--overwrite')
    assert result.returncode == 0, result.stderr
    assert out.read_bytes().startswith(b'\x89MCAP')  # a new, finalised recording
    McapReader(out)


def test_mcap_writer_without_overwrite_refuses_atomically(tmp_path):
    out = tmp_path / 'x.mcap'
    out.write_bytes(b'keep')
    with pytest.raises(RecordError, match='exists'):
        McapWriter(out, overwrite=False)
    assert out.read_bytes() == b'keep'


def test_tuner_refuses_a_folder_with_a_run_and_overwrite_leaves_one_run(tmp_path):
    out = tmp_path / 'run'
    assert run('tuner', '--algo', 'ga', '--iterations', '2', '--output', str(out),
               '--quiet').returncode == 0
    first = (out / 'summary.json').read_text()
    (out / 'run.mcap').write_bytes(b'an older recording')  # as a --record run leaves it
    line = one_error_line(run('tuner', '--algo', 'ga', '--iterations', '2', '--seed', '1',
                              '--output', str(out)))
    assert 'already holds a run (gains.yaml, summary.json, run.mcap)' in line
    assert '--overwrite' in line
    assert (out / 'summary.json').read_text() == first
    result = run('tuner', '--algo', 'ga', '--iterations', '2', '--seed', '1', '--output',
                 str(out), '--overwrite', '--quiet')
    assert result.returncode == 0, result.stderr
    assert json.loads((out / 'summary.json').read_text())['seed'] == 1
    assert sorted(p.name for p in out.iterdir()) == ['gains.yaml', 'summary.json']


def test_a_directory_where_a_run_file_goes_is_refused(tmp_path):
    (tmp_path / 'summary.json').mkdir()
    for overwrite in (False, True):
        with pytest.raises(UsageError, match='directory named summary.json'):
            prepare_run_dir(tmp_path, overwrite)


def test_a_second_tuner_on_a_busy_output_is_refused_and_the_lock_dies_with_its_holder(
        tmp_path):
    out = tmp_path / 'run'
    first = subprocess.Popen([sys.executable, '-m', 'diffdrive_pid', 'tuner', '--algo', 'random',
                              '--evaluations', '10000000', '--output', str(out)],
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                             env=os.environ.copy(), start_new_session=True)
    try:
        for line in first.stdout:  # the first progress line: the run is under way
            if line.startswith('iteration'):
                break
        assert first.poll() is None
        for extra in ([], ['--overwrite']):  # --overwrite replaces a run, not a running one
            line = one_error_line(run('tuner', '--algo', 'ga', '--iterations', '1', '--output',
                                      str(out), *extra))
            assert f'output folder {out} is in use by another run (pid {first.pid})' in line
    finally:
        os.killpg(first.pid, signal.SIGKILL)  # no cleanup: the kernel drops the lock
        first.wait()
    assert not (out / 'summary.json').exists()
    result = run('tuner', '--algo', 'ga', '--iterations', '1', '--output', str(out), '--quiet')
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in out.iterdir()) == ['gains.yaml', 'summary.json']  # no lock


def test_a_lock_held_in_this_process_is_reentrant_and_released(tmp_path):
    from diffdrive_pid.tuning.runs import lock_output_dir, release_output_dir
    prepare_run_dir(tmp_path)
    lock_output_dir(tmp_path)
    assert (tmp_path / LOCK_FILE).read_text() == f'{os.getpid()}\n'
    holder = subprocess.run([sys.executable, '-c', 'import sys; from diffdrive_pid.tuning.runs '
                             'import lock_output_dir; lock_output_dir(sys.argv[1])',
                             str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert f'in use by another run (pid {os.getpid()})' in holder.stderr
    release_output_dir(tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_a_closed_stdout_still_writes_the_results_and_exits_1_with_one_line(tmp_path):
    out = tmp_path / 'run'
    reader, writer = os.pipe()
    os.close(reader)  # `tuner ... | true`: the reader has gone before the first line
    try:
        result = subprocess.run([sys.executable, '-m', 'diffdrive_pid', 'tuner', '--algo', 'ga',
                                 '--iterations', '2', '--output', str(out)], stdout=writer,
                                stderr=subprocess.PIPE, text=True, timeout=120,
                                env=os.environ.copy())
    finally:
        os.close(writer)
    line = one_error_line(result, status=1)
    assert 'standard output was closed by its reader (broken pipe)' in line
    assert json.loads((out / 'summary.json').read_text())['status'] == 'completed'
    assert (out / 'gains.yaml').exists()


def test_a_failure_after_the_search_writes_the_search_and_exits_1(tmp_path):
    out = tmp_path / 'run'
    path = os.pathsep.join(filter(None, [str(FAULTS), os.environ.get('PYTHONPATH')]))
    result = subprocess.run(
        [sys.executable, '-m', 'diffdrive_pid', 'tuner', '--algo', 'ga', '--iterations', '2',
         '--output', str(out)], capture_output=True, text=True, timeout=120,
        env=dict(os.environ, DIFFDRIVE_PID_TEST_MARGINS_FAULT='1', PYTHONPATH=path))
    line = one_error_line(result, status=1)
    message = ("after the search, the best gains' margins and held-out check failed: "
               'LinAlgError: Array must not contain infs or NaNs (injected)')
    assert line.endswith(f'error: {message}')
    summary = json.loads((out / 'summary.json').read_text())
    assert (summary['status'], summary['message']) == ('failed', message)
    history = summary['history']  # the whole search: iterations 0 to 2, every evaluation
    assert [h['iteration'] for h in history] == [0, 1, 2]
    assert summary['evaluations'] == history[-1]['evaluations'] > 0
    assert summary['best_cost'] == history[-1]['best_cost']
    assert summary['best_gains'] is not None and (out / 'gains.yaml').exists()
    assert f'results: {out}/gains.yaml, {out}/summary.json' in result.stdout


# --- item 4: both or neither, atomic figures ------------------------------------------------

SUMMARY = {'best_gains': [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 'metrics': None}


def test_results_are_both_or_neither_on_a_full_disk(tmp_path, monkeypatch):
    real_fsync = os.fsync
    calls = []

    def full_after_the_first_file(descriptor):  # where a full disk shows at the latest
        calls.append(descriptor)
        if len(calls) > 1:
            raise OSError(errno.ENOSPC, 'No space left on device')
        return real_fsync(descriptor)

    monkeypatch.setattr(os, 'fsync', full_after_the_first_file)
    with pytest.raises(RunFailure, match='No space left on device; none of gains.yaml, '
                                         'summary.json was written'):
        write_results(tmp_path, SUMMARY['best_gains'], SUMMARY, {})
    assert list(tmp_path.iterdir()) == []  # no file and no temporary left behind


def test_a_failed_rename_takes_back_the_files_already_renamed(tmp_path, monkeypatch):
    real_replace = os.replace

    def second_fails(source, target):
        if Path(target).name == 'b.txt':
            raise OSError(errno.EIO, 'Input/output error')
        return real_replace(source, target)

    monkeypatch.setattr(os, 'replace', second_fails)
    with pytest.raises(OSError):
        files.write_files_atomic({tmp_path / 'a.txt': 'a', tmp_path / 'b.txt': 'b'})
    assert list(tmp_path.iterdir()) == []


def test_results_are_written_together(tmp_path):
    write_results(tmp_path, SUMMARY['best_gains'], SUMMARY, {})
    assert sorted(p.name for p in tmp_path.iterdir()) == ['gains.yaml', 'summary.json']


def test_a_figure_is_whole_or_absent(tmp_path, monkeypatch):
    from diffdrive_pid.experiments import plots

    def full(descriptor):
        raise OSError(errno.ENOSPC, 'No space left on device')

    reference = ([0.0, 1.0], [0.0, 1.0])
    assert plots.path_figure(tmp_path / 'ok.png', reference, {}).read_bytes()[:4] == b'\x89PNG'
    monkeypatch.setattr(os, 'fsync', full)
    with pytest.raises(OSError):
        plots.path_figure(tmp_path / 'path.png', reference, {})
    assert sorted(p.name for p in tmp_path.iterdir()) == ['ok.png']


# --- item 9: gains.yaml applies to a namespaced controller ----------------------------------

def test_gains_file_applies_to_a_namespaced_and_renamed_controller(tmp_path):
    import rclpy
    from diffdrive_pid.core.gains import gains_from_parameter_file
    from diffdrive_pid.ros.controller import ControllerNode, GAIN_PARAMETERS
    gains = [11.0, 1.5, 0.25, 7.0, 0.5, 0.125]
    summary = {'best_gains': gains, 'metrics': None}
    write_results(tmp_path, gains, summary, {'distance_error': 'unsigned'})
    path = tmp_path / 'gains.yaml'
    assert gains_from_parameter_file(path) == gains
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        for options in ({'namespace': '/robot1'}, {'namespace': '/a/b'}, {}):
            node = ControllerNode(name='controller', context=context,
                                  cli_args=['--ros-args', '--params-file', str(path)], **options)
            try:
                assert [node.get_parameter(p).value for p in GAIN_PARAMETERS] == gains
                assert list(node.pair.gains) == gains
                assert node.get_parameter('distance_error').value == 'unsigned'
            finally:
                node.destroy_node()
        node = ControllerNode(name='ctrl', namespace='/robot2', context=context,
                              cli_args=['--ros-args', '--params-file', str(path)])
        assert node.get_fully_qualified_name() == '/robot2/ctrl'
        assert [node.get_parameter(p).value for p in GAIN_PARAMETERS] == gains
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.parametrize('text', [
    'controller:\n  ros__parameters:\n    velocity: {kp: 1.0, ki: 2.0, kd: 3.0}\n'
    '    azimuth: {kp: 4.0, ki: 5.0, kd: 6.0}\n',
    '/robot1/controller:\n  ros__parameters:\n    velocity.kp: 1.0\n    velocity.ki: 2.0\n'
    '    velocity.kd: 3.0\n    azimuth.kp: 4.0\n    azimuth.ki: 5.0\n    azimuth.kd: 6.0\n',
])
def test_gains_files_keyed_by_the_node_name_are_read(tmp_path, text):
    from diffdrive_pid.core.gains import gains_from_parameter_file
    path = tmp_path / 'g.yaml'
    path.write_text(text)
    assert gains_from_parameter_file(path) == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
