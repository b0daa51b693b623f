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

"""Each loop's state (error, P, I, D, unclamped and applied output, saturated): core and node."""

from diffdrive_pid.core.control import ControllerParams, LOOP_STATE_LABELS, PidPair
from diffdrive_pid.core.parameters import ANTIWINDUP_STRATEGIES
import numpy as np
import pytest

H = 0.01
LABEL = {name: index for index, name in enumerate(LOOP_STATE_LABELS)}


def drive(strategy: str, limit: float, gains, errors, tf: float = 0.0):
    """Step a pair through ``errors`` (pairs of e_d, e_theta) with its state and plain twin."""
    controller = ControllerParams(torque_limit=limit, antiwindup_strategy=strategy,
                                  tracking_time_constant=0.05,
                                  derivative_filter_time_constant=tf)
    detailed = PidPair(gains, h=H, controller=controller)
    plain = PidPair(gains, h=H, controller=controller)
    steps = []
    for distance_error, azimuth_error in errors:
        tau_right, tau_left, velocity, azimuth = detailed.step_detail(distance_error,
                                                                      azimuth_error)
        assert (velocity[0], azimuth[0]) == (distance_error, azimuth_error)
        assert (tau_right, tau_left) == plain.step(distance_error, azimuth_error)
        assert np.array_equal(detailed.memory, plain.memory)
        steps.append((tau_right, tau_left, velocity, azimuth))
    return steps


def error_sequence(n: int = 120, seed: int = 3) -> list[tuple[float, float]]:
    rng = np.random.default_rng(seed)
    return [(float(a), float(b)) for a, b in zip(
        np.cumsum(rng.normal(0, 0.05, n)), np.cumsum(rng.normal(0, 0.08, n)))]


@pytest.mark.parametrize('strategy', ANTIWINDUP_STRATEGIES)
@pytest.mark.parametrize('limit', [0.0, 0.3])
def test_the_terms_add_up_and_the_applied_outputs_are_the_torques(strategy, limit):
    gains = [4.0, 6.0, 0.05, 3.0, 2.0, 0.04]
    steps = drive(strategy, limit, gains, error_sequence(), tf=0.02)
    saturated_samples = 0
    for tau_right, tau_left, velocity, azimuth in steps:
        for state in (velocity, azimuth):
            assert len(state) == len(LOOP_STATE_LABELS)
            p, i, d, u = (state[LABEL[k]] for k in ('p', 'i', 'd', 'unclamped'))
            assert p + i + d == u  # the sum the core computes, in its order: exactly
            assert state[LABEL['saturated']] in (0.0, 1.0)
            if state[LABEL['saturated']] == 0.0:
                assert state[LABEL['applied']] == u
        applied_v, applied_theta = velocity[LABEL['applied']], azimuth[LABEL['applied']]
        assert tau_right == pytest.approx(applied_v + applied_theta, abs=1e-12)
        assert tau_left == pytest.approx(applied_v - applied_theta, abs=1e-12)
        if limit:
            assert max(abs(tau_right), abs(tau_left)) <= limit
        saturated = velocity[LABEL['saturated']] or azimuth[LABEL['saturated']]
        clamped = abs(velocity[LABEL['unclamped']] + azimuth[LABEL['unclamped']]) > limit or \
            abs(velocity[LABEL['unclamped']] - azimuth[LABEL['unclamped']]) > limit
        assert bool(saturated) == (bool(limit) and clamped)
        saturated_samples += bool(saturated)
    assert (saturated_samples > 10) == bool(limit)  # the case is exercised


@pytest.mark.parametrize('strategy', ANTIWINDUP_STRATEGIES)
def test_one_loop_alone_applies_its_clamped_output(strategy):
    """With loop 2 silent both wheels get u_v: the applied output is clamp(u_v)."""
    limit = 0.5
    steps = drive(strategy, limit, [0.6, 5.0, 0.0, 0.0, 0.0, 0.0],
                  [(1.0, 0.3)] * 20 + [(-0.5, 0.3)] * 60)
    seen = set()
    for tau_right, tau_left, velocity, azimuth in steps:
        u = velocity[LABEL['unclamped']]
        assert velocity[LABEL['applied']] == min(max(u, -limit), limit) == tau_right == tau_left
        assert velocity[LABEL['saturated']] == float(abs(u) > limit)
        assert azimuth[LABEL['p']] == azimuth[LABEL['unclamped']] == 0.0
        assert azimuth[LABEL['saturated']] == 0.0
        seen.add(velocity[LABEL['saturated']])
    assert seen == {0.0, 1.0}


def test_conditional_integration_reports_the_held_integral():
    steps = drive('conditional_integration', 1.0, [2.0, 5.0, 0.0, 0.0, 0.0, 0.0],
                  [(1.0, 0.0)] * 5)
    for _, _, velocity, _ in steps:  # u = 2 + 5 h > 1 with e u > 0: I keeps I_-1 = 0
        assert velocity[LABEL['i']] == 0.0
        assert velocity[LABEL['unclamped']] == velocity[LABEL['p']] == 2.0
        assert velocity[LABEL['applied']] == 1.0 and velocity[LABEL['saturated']] == 1.0
