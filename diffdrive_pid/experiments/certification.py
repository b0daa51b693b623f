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
``certify``'s work: one verdict on a gains file from every check we have.

The checks, each a number against a threshold (``DEFAULT_THRESHOLDS``, a ``--thresholds``
YAML overriding any of them):

- ``phase_margin``, ``delay_margin``, ``gain_margin``, ``disk_margin``: the worse of the two
  linearised loops (``tuning.margins``; the azimuth loop with its line of sight) about each
  nominal path of the set; the delay margin in samples of ``sampling.dt`` on top of the
  modelled sensing delay, the disk margin the balanced ``alpha`` of python-control's
  ``disk_margins`` (a simultaneous gain and phase change the loop tolerates);
- ``holdout_tracked``: the share of the set's held-out sample that is ``tracked`` (MODEL.md,
  "Converging to the path") on the core's model;
- ``mujoco_tracked``: the same sample re-run on MuJoCo (``plant='mujoco'``; not run, and
  said so, otherwise);
- ``saturated_fraction`` and ``peak_torque``: the effort of the worst held-out episode
  against ``max_saturated_fraction`` and ``robot.tau_max``.

The certificate holds every number, the gains and their hash, the code version, the set's
file hash and held-out seed, and the verdict: ``pass`` only when every check that ran passed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
import datetime
import hashlib
import json
import math
import os
from pathlib import Path
import subprocess
from typing import Any, Sequence

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.files import write_files_atomic
from diffdrive_pid.core.scenario import read_yaml
from diffdrive_pid.experiments.html_page import markdown_page
import numpy as np

DEFAULT_SET = 'robust_default'
DEFAULT_THRESHOLDS = {
    'min_phase_margin_deg': 30.0,
    'min_delay_margin_samples': 1.0,   # of sampling.dt, beyond the modelled sensing delay
    'min_gain_margin_db': 0.0,         # 0: reported, not required
    'min_disk_margin': 0.0,            # balanced disk margin alpha; 0: reported, not required
    'min_tracked_fraction': 1.0,       # of the held-out sample (and of its MuJoCo re-run)
    'max_saturated_fraction': 0.25,    # of the control steps of any held-out episode
}
# What each threshold may be (a value outside cannot be met, or means nothing).
THRESHOLD_RANGES = {
    'min_phase_margin_deg': (0.0, 180.0, 'a phase margin is below 180 deg'),
    'min_delay_margin_samples': (0.0, math.inf, 'a delay margin is a finite number of samples'),
    'min_gain_margin_db': (0.0, math.inf, 'a gain margin is finite'),
    'min_disk_margin': (0.0, 2.0, 'a balanced disk margin is below 2'),
    'min_tracked_fraction': (0.0, 1.0, 'a fraction is at most 1'),
    'max_saturated_fraction': (0.0, 1.0, 'a fraction is between 0 and 1'),
}
DISK_GRID = 2000  # frequencies from 1e-2 rad/s to Nyquist for the disk margin


@dataclass(frozen=True)
class Check:
    """One check: its value against its threshold."""

    name: str
    value: float | None     # None: not run
    threshold: float | None  # None: no threshold
    passed: bool | None     # None: not run
    text: str               # one line: what was measured against what
    required: bool = True   # False: reported only (a threshold of 0)


def load_thresholds(path: str | os.PathLike | None) -> dict[str, float]:
    """Return the thresholds: the defaults, with those of the YAML file at ``path`` over them."""
    thresholds = dict(DEFAULT_THRESHOLDS)
    if path is None:
        return thresholds
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise UsageError(f'{path}: expected a mapping of thresholds, '
                         f'e.g. min_phase_margin_deg: 45')
    for key, value in data.items():
        if key not in THRESHOLD_RANGES:
            raise UsageError(f'{path}: unknown threshold {key!r} (known: '
                             f'{", ".join(THRESHOLD_RANGES)})')
        low, high, why = THRESHOLD_RANGES[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise UsageError(f'{path}: {key} must be a finite number, got {value!r}')
        upper_ok = value <= high if key.endswith('fraction') or key == 'min_disk_margin' \
            else value < high
        if value < low or not upper_ok:
            raise UsageError(f'{path}: {key} {value:g} cannot be met ({why})')
        thresholds[key] = float(value)
    return thresholds


def disk_margin(loop) -> float:
    """Return the balanced disk margin ``alpha`` of a ``DiscreteLoop`` (0: unstable)."""
    import control  # python-control's disk margins; imported by certification only
    h = float(loop.dt)
    frequencies = np.logspace(-2, math.log10(0.999 * math.pi / h), DISK_GRID)
    alpha, _, _ = control.disk_margins(control.tf(loop.num, loop.den, h), frequencies)
    return float(alpha)


def loop_checks(scenario_set, gains: Sequence[float], thresholds: dict) -> tuple[list, dict]:
    """Return the margin checks (worst over nominal paths and loops) and every loop's numbers."""
    from diffdrive_pid.tuning.margins import loop_arguments, loop_margins, pid_loop
    numbers: dict[str, dict[str, dict[str, float | None]]] = {}
    worst = {'phase': math.inf, 'delay': math.inf, 'gain_db': math.inf, 'disk': math.inf}
    sample = math.inf
    for name, scenario in zip(scenario_set.nominal_paths or
                              [s.trajectory.shape for s in scenario_set.nominal],
                              scenario_set.nominal):
        margins = loop_margins(scenario, gains)
        sample = min(sample, scenario.sampling.dt)
        numbers[name] = {}
        for loop, arguments in loop_arguments(scenario, gains):
            values = margins[loop]
            stable = bool(values['stable'])
            gain_db = (20 * math.log10(values['gain_margin'])
                       if stable and values['gain_margin'] > 0 else -math.inf)
            disk = disk_margin(pid_loop(*arguments)) if stable else 0.0
            phase = values['phase_margin_deg'] if stable else -math.inf
            delay = values['delay_margin_s'] if stable else 0.0
            numbers[name][loop] = {'stable': stable, 'phase_margin_deg': _plain(phase),
                                   'delay_margin_s': _plain(delay), 'gain_margin_db':
                                   _plain(gain_db), 'disk_margin': _plain(disk)}
            worst['phase'] = min(worst['phase'], phase)
            worst['delay'] = min(worst['delay'], delay)
            worst['gain_db'] = min(worst['gain_db'], gain_db)
            worst['disk'] = min(worst['disk'], disk)
    delay_samples = worst['delay'] / sample
    checks = [
        _at_least('phase_margin', worst['phase'], thresholds['min_phase_margin_deg'], 'deg',
                  'phase margin of the worse loop'),
        _at_least('delay_margin', delay_samples, thresholds['min_delay_margin_samples'],
                  'samples', 'delay margin of the worse loop'),
        _at_least('gain_margin', worst['gain_db'], thresholds['min_gain_margin_db'], 'dB',
                  'gain margin of the worse loop', thresholds['min_gain_margin_db'] > 0),
        _at_least('disk_margin', worst['disk'], thresholds['min_disk_margin'], '',
                  'disk margin of the worse loop', thresholds['min_disk_margin'] > 0),
    ]
    return checks, numbers


def outcome_check(name: str, summary: dict | None, threshold: float, where: str) -> Check:
    """Return the tracked-share check of a held-out summary (``None``: not run)."""
    if summary is None:
        return Check(name, None, threshold, None, f'{where}: not run')
    share = summary['outcome_fractions']['tracked']
    counts = ', '.join(f'{count} {outcome}' for outcome, count in summary['outcomes'].items()
                       if count)
    return Check(name, share, threshold, share >= threshold,
                 f'{where}: {100 * share:.1f} % tracked ({counts}; required '
                 f'{100 * threshold:g} %)')


def effort_checks(records: list[dict], tau_max: float, threshold: float) -> list[Check]:
    """Return the saturated-fraction and peak-torque checks of the held-out records."""
    saturated = max((r.get('saturated_fraction') or 0.0 for r in records), default=0.0)
    peak = max((r.get('peak_torque') or 0.0 for r in records if not r.get('diverged')),
               default=0.0)
    checks = [Check('saturated_fraction', saturated, threshold, saturated <= threshold,
                    f'saturated fraction of the worst held-out episode {saturated:.3f} '
                    f'(at most {threshold:g})')]
    if tau_max > 0:
        checks.append(Check('peak_torque', peak, tau_max, peak <= tau_max * (1 + 1e-9),
                            f'peak torque {peak:.4g} N m (robot.tau_max {tau_max:g})'))
    else:
        checks.append(Check('peak_torque', peak, None, True,
                            f'peak torque {peak:.4g} N m (no torque limit)', required=False))
    return checks


def certify(gains: Sequence[float], scenario_set, set_file: str | os.PathLike,
            thresholds: dict, plant: str = 'model', source: str = '') -> dict:
    """Run every check on ``gains``; return the certificate (``verdict`` pass or fail)."""
    from diffdrive_pid.core.holdout import set_summary
    from diffdrive_pid.physics import runner_factory
    from diffdrive_pid.tuning.robust import evaluate_scenarios
    if not scenario_set.holdout:
        raise UsageError(f'{scenario_set.source}: the set has no held-out sample to certify on')
    gains = [float(g) for g in gains]
    checks, numbers = loop_checks(scenario_set, gains, thresholds)
    records = evaluate_scenarios(scenario_set.holdout, gains, runner_factory('model'))
    summary = set_summary(records, scenario_set.holdout_paths)
    checks.append(outcome_check('holdout_tracked', summary, thresholds['min_tracked_fraction'],
                                f'held-out sample ({len(records)} on the model)'))
    mujoco = None
    if plant == 'mujoco':
        mujoco_records = evaluate_scenarios(scenario_set.holdout, gains,
                                            runner_factory('mujoco'))
        mujoco = set_summary(mujoco_records, scenario_set.holdout_paths)
    checks.append(outcome_check('mujoco_tracked', mujoco, thresholds['min_tracked_fraction'],
                                'the held-out sample on MuJoCo'))
    tau_max = max(s.robot.tau_max for s in scenario_set.holdout)
    checks += effort_checks(records, tau_max, thresholds['max_saturated_fraction'])
    ran = [check for check in checks if check.passed is not None]
    return {
        'verdict': 'pass' if all(check.passed for check in ran) else 'fail',
        'gains': gains,
        'gains_sha256': gains_hash(gains),
        'gains_file': source,
        'checks': [asdict(check) for check in checks],
        'failed': [check.text for check in ran if not check.passed],
        'thresholds': thresholds,
        'margins': numbers,
        'holdout': summary,
        'mujoco_holdout': mujoco,
        'scenario_set': {'name': scenario_set.name, 'source': scenario_set.source,
                         'file_sha256': file_hash(set_file),
                         'holdout_seed': holdout_seed(set_file),
                         'content_sha256': hashlib.sha256(json.dumps(
                             scenario_set.to_dict(), sort_keys=True).encode()).hexdigest()},
        'code_version': code_version(),
        'created': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
    }


def certification_problem(gains: Sequence[float], gains_file: str | os.PathLike) -> str:
    """
    Return why ``gains`` (read from ``gains_file``) are not certified, or ``''``.

    The certificate is the ``certificate.json`` beside the gains file (``certify`` and
    ``tuner --certify`` write it there); it must say ``pass`` for these very gains.
    """
    path = Path(gains_file).resolve().parent / 'certificate.json'
    if not path.is_file():
        return f'no certificate.json beside {gains_file}'
    try:
        certificate = json.loads(path.read_text(encoding='utf-8'))
        verdict, digest = certificate['verdict'], certificate['gains_sha256']
    except (OSError, ValueError, KeyError, TypeError):
        return f'{path} is not a certificate'
    if digest != gains_hash(gains):
        other = ', '.join(map(str, certificate.get('gains', [])))
        return f'{path} certifies other gains ({other})'
    if verdict != 'pass':
        return f'{path} says {verdict}: ' + '; '.join(certificate.get('failed') or [])
    return ''


def gains_hash(gains: Sequence[float]) -> str:
    """Return the hash a certificate names its gains by (their repr, in order)."""
    return hashlib.sha256(json.dumps([float(g) for g in gains]).encode()).hexdigest()


def file_hash(path: str | os.PathLike) -> str:
    """Return the SHA-256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def holdout_seed(path: str | os.PathLike) -> int | None:
    """Return the held-out sample's seed as the set file gives it."""
    data = read_yaml(path)
    holdout = data.get('holdout') if isinstance(data, dict) else None
    seed = holdout.get('seed') if isinstance(holdout, dict) else None
    return seed if isinstance(seed, int) else None


def code_version() -> dict[str, Any]:
    """Return the package version and, in a git checkout, its commit and whether it is dirty."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        package = version('diffdrive_pid')
    except PackageNotFoundError:
        package = 'unknown'
    here = Path(__file__).resolve().parent
    commit, dirty = None, None
    try:
        commit = subprocess.run(['git', '-C', str(here), 'rev-parse', 'HEAD'],
                                capture_output=True, text=True, timeout=10,
                                check=True).stdout.strip() or None
        status = subprocess.run(['git', '-C', str(here), 'status', '--porcelain',
                                 '--untracked-files=no'], capture_output=True, text=True,
                                timeout=10, check=True).stdout
        dirty = bool(status.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    return {'package': package, 'commit': commit, 'dirty': dirty}


def certificate_markdown(certificate: dict) -> str:
    """Return the certificate as a short Markdown report."""
    version = certificate['code_version']
    lines = [f'# Certificate: {certificate["verdict"].upper()}', '',
             f'Gains `{certificate["gains_file"]}`: {certificate["gains"]} '
             f'(sha256 `{certificate["gains_sha256"][:16]}`).',
             f'Scenario set `{certificate["scenario_set"]["name"]}` '
             f'(`{certificate["scenario_set"]["source"]}`, sha256 '
             f'`{certificate["scenario_set"]["file_sha256"][:16]}`, held-out seed '
             f'{certificate["scenario_set"]["holdout_seed"]}). Code {version["package"]}, '
             f'commit {version["commit"] or "unknown"}'
             f'{" (with local changes)" if version["dirty"] else ""}; '
             f'{certificate["created"]}.', '',
             '| check | value | threshold | result |', '|---|---:|---:|---|']
    for check in certificate['checks']:
        value = '-' if check['value'] is None else f'{check["value"]:.4g}'
        result = ({True: 'pass', False: '**fail**', None: 'not run'}[check['passed']]
                  if check['required'] else 'reported')
        threshold = '-' if check['threshold'] is None else f'{check["threshold"]:g}'
        lines.append(f'| {check["name"]} | {value} | {threshold} | {result} |')
    lines += ['', 'Each check:', ''] + [f'- {check["text"]}' for check in certificate['checks']]
    lines += ['', 'Margins per nominal path and loop:', '',
              '| path | loop | stable | phase [deg] | delay [s] | gain [dB] | disk |',
              '|---|---|---|---:|---:|---:|---:|']
    for path, loops in certificate['margins'].items():
        for loop, values in loops.items():
            cells = ([_cell(values[key]) for key in ('phase_margin_deg', 'delay_margin_s',
                                                     'gain_margin_db', 'disk_margin')]
                     if values['stable'] else ['-'] * 4)
            lines.append(f'| {path} | {loop} | {values["stable"]} | ' + ' | '.join(cells)
                         + ' |')
    return '\n'.join(lines) + '\n'


def certificate_files(certificate: dict) -> dict[str, str]:
    """Return ``{'certificate.json': ..., 'certificate.md': ..., 'certificate.html': ...}``."""
    markdown = certificate_markdown(certificate)
    return {'certificate.json': json.dumps(certificate, indent=2, allow_nan=False) + '\n',
            'certificate.md': markdown,
            'certificate.html': markdown_page(markdown, Path(), 'certificate')}  # no figures


def write_certificate(folder: str | os.PathLike, certificate: dict) -> list[Path]:
    """Write ``certificate.json``, ``.md`` and ``.html`` into ``folder`` (all or none)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files = {folder / name: text for name, text in certificate_files(certificate).items()}
    write_files_atomic(files)
    return list(files)


def _at_least(name: str, value: float, threshold: float, unit: str, what: str,
              required: bool = True) -> Check:
    """Check a lower bound; one that is not ``required`` is reported and passes."""
    shown = 'unstable' if value == -math.inf else f'{value:.4g}{" " + unit if unit else ""}'
    if not required:
        return Check(name, _plain(value), threshold, True, f'{what} {shown} (reported)',
                     required=False)
    return Check(name, _plain(value), threshold, bool(value >= threshold),
                 f'{what} {shown} (at least {threshold:g}{" " + unit if unit else ""})')


def _plain(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _cell(value: Any) -> str:
    return 'inf' if value is None else f'{value:.4g}'
