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
A no-search starting point: the seven gains from the linearised loops, by a rule.

Each loop is the plant ``b / (s (s + a))`` of ``core.margins.loop_plants`` (linearised about
the reference's operating point, cross-coupling neglected). A PID closes it into the
characteristic polynomial ``s^3 + (a + b kd) s^2 + b kp s + b ki``; the rule places its three
poles at ``-w`` (a critically damped triple pole, bandwidth ``w``)::

    kp = 3 w^2 / b,   ki = w^3 / b,   kd = (3 w - a) / b   (kd = 0 if 3 w < a)

and picks, per loop, the largest ``w`` on a geometric grid for which the loop *as deployed*
(the core's discrete PID at the control period, the derivative filter and the sensing delay,
``tuning.margins.single_loop_margins``) is stable with at least
``min_phase_margin`` degrees of phase margin and ``min_delay_margin`` seconds of delay margin
on every given scenario, and every gain lies within ``[lower, upper]``. The continuous
placement is only the family of gains; the margins of the sampled loop decide how fast.

The lateral gain ``k_lat`` (line of sight, MODEL.md "Converging to the path") comes from the
same analysis: at path speed ``v`` the lateral offset obeys ``dy/dt = v psi``, and the azimuth
loop becomes ``C2 G2 (1 + k_lat v / s)`` (``tuning.margins``): the lateral loop is an outer
loop whose crossover is ``k_lat v`` (a look-ahead of ``1 / k_lat`` metres). The rule puts it
the fixed fraction ``LATERAL_BANDWIDTH_FRACTION`` below the azimuth bandwidth::

    k_lat = clip(LATERAL_BANDWIDTH_FRACTION w2 / v, LATERAL_GAIN_BOUNDS)

with ``v`` the largest ``path_speed`` of the scenarios (so ``k_lat v`` is at most that fraction
of ``w2`` on every path). With the placement gains the closed azimuth loop's characteristic
polynomial is ``s (s + w2)^3 + k_lat v ((3 w2 - a) s^2 + 3 w2^2 s + w2^3)``: the triple pole
near ``-w2`` and a fourth, the lateral mode, near ``-k_lat v`` when ``k_lat v << w2`` (the
lateral offset decays with the time constant ``1 / (k_lat v)``). The azimuth bandwidth is
searched with this ``k_lat`` in the loop, so the margins required hold for the loop with it
(the lateral zero costs ``atan(k_lat v / w_c)`` of phase at the crossover ``w_c``: the
azimuth bandwidth comes out slightly below the one without the lateral loop).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import GAIN_BOUNDS, LATERAL_GAIN_BOUNDS
from diffdrive_pid.tuning.margins import (GAIN_COUNT, loop_arguments, loop_plants, LOOPS,
                                          path_speed, single_loop_margins)
import numpy as np

RULE_PHASE_MARGIN = 45.0  # degrees: the classic target for a well-damped loop
# k_lat v as a fraction of the azimuth bandwidth w2: a factor 5 between the outer (lateral)
# and the inner (azimuth) loop, the usual separation of a cascade.
LATERAL_BANDWIDTH_FRACTION = 0.2
BANDWIDTH_POINTS = 400  # geometric grid of w from BANDWIDTH_LOW to the Nyquist frequency
BANDWIDTH_LOW = 0.1  # rad/s


@dataclass(frozen=True)
class RuleGains:
    """
    The rule's gains and, per loop, the bandwidth chosen and its worst margins.

    ``gains`` is ``(kp1, ki1, kd1, kp2, ki2, kd2, k_lat)``; ``bandwidth_rad_s`` has the two
    loops' ``w`` and ``lateral``: ``k_lat v`` at the fastest path's speed ``v``.
    """

    gains: tuple[float, ...]
    bandwidth_rad_s: dict[str, float]
    phase_margin_deg: dict[str, float]
    delay_margin_s: dict[str, float]

    @property
    def pid_gains(self) -> tuple[float, ...]:
        """Return the six PID gains (for a search over six, ``k_lat`` the scenario's)."""
        return self.gains[:GAIN_COUNT]

    @property
    def lateral_gain(self) -> float:
        """Return ``k_lat`` [1/m]."""
        return self.gains[GAIN_COUNT]


def placement_gains(b: float, a: float, bandwidth: float) -> tuple[float, float, float]:
    """Return ``(kp, ki, kd)`` placing the PID loop's three poles at ``-bandwidth``."""
    w = float(bandwidth)
    return 3.0 * w * w / b, w ** 3 / b, max(0.0, (3.0 * w - a) / b)


def lateral_rule_gain(bandwidth: float, speed: float,
                      fraction: float = LATERAL_BANDWIDTH_FRACTION,
                      bounds: tuple[float, float] = LATERAL_GAIN_BOUNDS) -> float:
    """
    Return ``k_lat = clip(fraction w2 / v, bounds)``: ``k_lat v`` at ``fraction`` of ``w2``.

    ``bandwidth`` is the azimuth loop's ``w2`` (rad/s), ``speed`` the path speed ``v`` (m/s);
    a path at rest (``v = 0``) has no lateral loop to close: the lower bound.
    """
    if not speed > 0.0:
        return float(bounds[0])
    return float(np.clip(fraction * bandwidth / speed, *bounds))


def _loop_margins(scenarios, index: int, pid: tuple[float, float, float],
                  lateral_gain: float = 0.0) -> tuple[float, float]:
    """Return the worst ``(phase margin, delay margin)`` of loop ``index`` over ``scenarios``."""
    gains = [0.0] * GAIN_COUNT + [float(lateral_gain)]
    gains[3 * index:3 * index + 3] = pid
    phase, delay = math.inf, math.inf
    for scenario in scenarios:
        arguments = loop_arguments(scenario, gains)[index][1]
        margins = single_loop_margins(*arguments)
        if not margins['stable']:
            return -math.inf, 0.0
        phase = min(phase, margins['phase_margin_deg'])
        delay = min(delay, margins['delay_margin_s'])
    return phase, delay


def rule_gains(scenarios: Sequence, lower: float = GAIN_BOUNDS[0],
               upper: float = GAIN_BOUNDS[1],
               min_phase_margin: float = RULE_PHASE_MARGIN,
               min_delay_margin: float = 0.0,
               lateral_fraction: float | None = LATERAL_BANDWIDTH_FRACTION,
               lateral_bounds: tuple[float, float] = LATERAL_GAIN_BOUNDS) -> RuleGains:
    """
    Return the rule's seven gains for ``scenarios`` (one scenario, or a set's nominal ones).

    The plants are the first scenario's; the margins must hold on all of them, for the
    azimuth loop with the lateral loop of ``k_lat`` (``lateral_rule_gain`` of each candidate
    bandwidth with ``lateral_fraction``; ``None``: ``k_lat`` is not the rule's but the first
    scenario's ``controller.lateral_gain``, the loop a search over six gains deploys; 0: no
    lateral loop, the rule of the paper's loop). Raises ``UsageError`` when no bandwidth on
    the grid meets the margins within the bounds.
    """
    scenarios = list(scenarios)
    if not scenarios:
        raise ValueError('rule_gains needs at least one scenario')
    plants = loop_plants(scenarios[0])
    nyquist = math.pi / float(scenarios[0].control_dt)
    grid = np.geomspace(BANDWIDTH_LOW, nyquist, BANDWIDTH_POINTS)
    speed = max(path_speed(scenario) for scenario in scenarios)
    fixed_lateral = (float(scenarios[0].controller.lateral_gain) if lateral_fraction is None
                     else None)
    gains: list[float] = []
    bandwidths, phases, delays = {}, {}, {}
    lateral_gain = 0.0
    for index, name in enumerate(LOOPS):
        b, a = plants[name]
        chosen = None
        for bandwidth in grid[::-1]:  # the fastest first
            pid = placement_gains(b, a, bandwidth)
            if min(pid) < lower or max(pid) > upper:
                continue
            if name == 'azimuth':  # the lateral loop closes through the azimuth loop
                lateral_gain = fixed_lateral if fixed_lateral is not None else (
                    lateral_rule_gain(bandwidth, speed, lateral_fraction, lateral_bounds))
            phase, delay = _loop_margins(scenarios, index, pid,
                                         lateral_gain if name == 'azimuth' else 0.0)
            if phase >= min_phase_margin and delay >= min_delay_margin:
                chosen = (float(bandwidth), pid, phase, delay)
                break
        if chosen is None:
            raise UsageError(f'the rule finds no bandwidth for the {name} loop with a phase '
                             f'margin of {min_phase_margin:g} deg and a delay margin of '
                             f'{min_delay_margin:g} s within the bounds [{lower:g}, {upper:g}]')
        bandwidths[name], pid, phases[name], delays[name] = chosen
        gains.extend(float(g) for g in pid)
    bandwidths['lateral'] = lateral_gain * speed
    return RuleGains((*gains, float(lateral_gain)), bandwidths, phases, delays)


def set_rule_gains(scenario_set, lower: float | None = None, upper: float | None = None,
                   lateral_fraction: float | None = LATERAL_BANDWIDTH_FRACTION) -> RuleGains:
    """
    Return the rule's gains for a ``ScenarioSet``: its nominal paths, bounds and margins.

    The bounds are ``lower``/``upper`` if given, else the set's (else the paper's
    ``GAIN_BOUNDS``); the phase margin is the larger of ``RULE_PHASE_MARGIN`` and the set's
    ``min_phase_margin``, the delay margin the set's ``min_delay_margin``;
    ``lateral_fraction`` as in ``rule_gains``.
    """
    set_lower, set_upper = scenario_set.bounds or GAIN_BOUNDS
    constraints = scenario_set.constraints
    return rule_gains(scenario_set.nominal, set_lower if lower is None else lower,
                      set_upper if upper is None else upper,
                      max(RULE_PHASE_MARGIN, float(constraints.get('min_phase_margin', 0.0))),
                      float(constraints.get('min_delay_margin', 0.0)), lateral_fraction)


def rule_line(rule: RuleGains) -> str:
    """Return one line naming each loop's bandwidth and margins, and ``k_lat``."""
    loops = '; '.join(f'{name}: w {rule.bandwidth_rad_s[name]:.3g} rad/s, phase '
                      f'{rule.phase_margin_deg[name]:.1f} deg, delay '
                      f'{rule.delay_margin_s[name] * 1e3:.1f} ms' for name in LOOPS)
    lateral = rule.lateral_gain
    if lateral <= 0.0:
        return f'{loops}; lateral: k_lat 0'
    return (f'{loops}; lateral: k_lat {lateral:.3g} 1/m (look-ahead {1.0 / lateral:.3g} m, '
            f'k_lat v {rule.bandwidth_rad_s["lateral"]:.3g} rad/s)')


__all__ = ['LATERAL_BANDWIDTH_FRACTION', 'lateral_rule_gain', 'placement_gains',
           'RULE_PHASE_MARGIN', 'rule_gains', 'rule_line', 'RuleGains', 'set_rule_gains']
