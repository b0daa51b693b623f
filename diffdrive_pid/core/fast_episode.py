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
The batch episode kernel of ``core.episode``, vectorised across candidates and scenarios.

This is the documented SIMD specialisation of the one closed loop (``control.controller_step``
and ``core.episode._episode``): the same arithmetic over 64 lanes at once, held equal to the
plain kernel by test_fast_episode (to 1e-9 relative, the same divergence everywhere).

``FastRunner(scenarios).run(gains)`` runs every row of ``gains`` (N, 6) or (N, 7) on every
scenario in one threaded call and returns every metric array of ``finalize`` (the outcome too),
shaped (N, S). With 6 columns a lane's lateral gain ``k_lat`` is its scenario's
``controller.lateral_gain``, with 7 its row's seventh. The scenarios may differ in anything but
``sampling.dt``, ``sampling.substeps`` and ``trajectory.t_end`` (``ValueError``).

Layout. A lane is one (scenario, candidate) pair. Scenarios that share the distance-error mode,
the sensing switch and delay, the controller's clamp, anti-windup and filter, the plant's
limit, the delay compensation and the settle indices form a group; a group's pairs,
scenario-major, are cut into blocks of ``BLOCK`` lanes (the last one padded with copies of its
last pair, dropped at the end) and a ``prange`` runs the blocks. A block keeps its lanes'
state, PID memory, gains (``k_lat`` too), robot constants, reference, noise and metric sums as
the rows of one local ``(ROWS, BLOCK)`` array and runs each stage of a control step as a loop
of fixed trip count ``BLOCK`` over the lanes, which LLVM turns into SIMD code; what a group
shares is a scalar of the block, and each of its variants has its own loop. The stages are the
functions of ``core.fast_stages`` (noise fill, errors and the delay line, divergence check,
sample sums, PID and clamp per anti-windup strategy, torque sums, RK4 stages) and
``core.fast_converge`` (the reference fills: of now, and the one the controller compares its
pose with, step ``max(j - delay, 0)`` under ``reference_time`` compensation; the line of sight
of the lanes with ``k_lat > 0``, a loop run when any lane of the block has one), inlined into
``_block`` at numba's IR level and handed views of the block's arrays that hold no reference
(``borrowed``), so that a stage costs no reference counting; the kernel's arrays travel as one
``BlockInputs``. The delay line's rule is ``sensing.delay_line_advance``, the plain kernel's.

Arithmetic. That of ``_episode`` (``tracking_errors``, ``pid_pair_update``, ``limit_torque``,
``state_derivative`` and ``rk4_step``, ``controller_errors``, the ``accumulate_*`` functions),
written again over the lanes operation for operation in the same order, except
(``core.fast_math``): sin and cos, which libm gives one at a time (see ``sincos``), come from
fdlibm's polynomials, or for an angle within ``NEAR`` of one whose sin and cos are known (the
RK4 stages', the sensed one) from turning those (``turn``), those of the reference heading (the
cross-track error, the line of sight) from libm once per scenario; the line of sight's atan is
fdlibm's without branches (``atan``, within an ulp of libm's); a division is a multiplication
corrected by fused multiply-adds (``divide``: the same correctly rounded quotient); ``wrap`` is
``wrap_angle`` without branches. So a lane differs from ``_episode`` by an ulp of a sin or cos
here and there: a well-conditioned episode agrees to ~1e-11 relative (test_fast_episode holds
it to 1e-9), a diverging one diverges at the same sample, and a chaotic one (gains riding a
torque limit) ends anywhere, as it does when its start pose moves by 1e-12 m. test_fast_episode
also holds the outputs bitwise to those saved from the kernel before its split into stages (the
keys saved then, with ``k_lat`` 0 and no compensation).

Divergence. A lane that diverges (``sample_diverged`` at a sample) has its sums (the counts of
control steps, all and settled, from the sample index) and sample index copied out at once,
then coasts from the start with zero gains; a block stops when all of its lanes have. A lane
whose angle ever leaves ``SINCOS_LIMIT`` (only runaway episodes get there), and every lane of a
scenario whose reference angle passes 1e12 rad, is run again by ``EpisodeRunner``, so its
metrics are exactly the plain kernel's. A lane's result never depends on the other lanes of its
block: it is bitwise the same in any batch, serial or threaded.
"""

from __future__ import annotations

from diffdrive_pid.core.control import C_FILTER, C_LIMIT, C_STRATEGY, GAIN_NAMES
from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.fast_converge import (fill_reference, line_of_sight_seen,
                                              line_of_sight_true, NOW, reference_rows, SEEN)
from diffdrive_pid.core.fast_math import (atan, divide, NEAR,  # noqa: F401 (public names)
                                          sincos, SINCOS_LIMIT, turn, wrap)
from diffdrive_pid.core.fast_stages import (add_sample, apply_torques, BLOCK, block_switches,
                                            BlockInputs, borrowed, exact_seen_errors,
                                            fill_noise, keep_alive,
                                            leaving_lanes, mix_and_clamp, pid_outputs,
                                            pid_plain, retire_leaving, rk4_lanes, ROWS,
                                            sensed_errors, start_lanes, start_pid, true_errors,
                                            true_errors_into_delay_line, write_survivors)
from diffdrive_pid.core.gains import gains_matrix
from diffdrive_pid.core.metrics import finalize, SUM_SIZE
from diffdrive_pid.core.model import P_C, P_K
from diffdrive_pid.core.numba_cache import jit_all
from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.core.sensing import compared_step, delay_line_advance
from numba import njit, prange
import numpy as np

jit_all()  # numba now: the kernels below are made at import (intrinsics)


@njit(cache=True, error_model='numpy')
def _block(block, inputs):
    """Run block ``block`` of (scenario, candidate) pairs of ``inputs``; write their results."""
    work = np.zeros((ROWS, BLOCK))
    w = borrowed(work)
    start = inputs.block_start[block]
    real = inputs.block_size[block]  # lanes past it copy the last pair and are dropped
    live = BLOCK
    lanes = np.empty(BLOCK, dtype=np.int64)  # each lane's scenario
    for i in range(BLOCK):
        lanes[i] = inputs.pair_scenario[start + min(i, real - 1)]
    uniform = lanes[0] == lanes[BLOCK - 1]  # one scenario (the pairs are scenario-major)
    scenario = lanes[0]  # the block's scenarios share these (FastRunner groups them so)
    (along_mode, signed, delay, sensed, plant_limit, saturated_at, limit, conditional, back,
     filter_time_constant, filtered, plain_pid, clip_plant, denominator, inverse_denominator,
     ideal, compensate, settle_sample, settle_step) = block_switches(inputs, scenario)
    lateral = start_lanes(w, inputs, lanes, start, real)  # any lane with k_lat > 0
    delay_line = np.empty((delay + 1, 5, BLOCK))  # the delay line: x, y, theta, sin, cos
    history = borrowed(delay_line)
    slot = 0
    h = inputs.h
    half_h = 0.5 * h
    sixth_h = h / 6.0
    ref, noise, lane_scenarios = borrowed(inputs.ref), borrowed(inputs.noise), borrowed(lanes)
    for k in range(inputs.n_steps + 1):
        for sub in range(inputs.substeps):
            j = k * inputs.substeps + sub
            fill_reference(w, ref, lane_scenarios, scenario, uniform, j, NOW)
            if sensed:
                true_errors_into_delay_line(w, history, slot)
                slot, source = delay_line_advance(slot, j, delay)
                fill_noise(w, noise, lane_scenarios, scenario, uniform, j)
                fill_reference(w, ref, lane_scenarios, scenario, uniform,
                               compared_step(j, delay, compensate), SEEN)
                sensed_errors(w, history[source], along_mode, signed)
                if lateral:
                    line_of_sight_seen(w, history[source])
            else:
                true_errors(w)
                exact_seen_errors(w, along_mode, signed)
                if lateral:
                    line_of_sight_true(w)
            if sub == 0:
                leaving = leaving_lanes(w)
                if leaving > 0:
                    retire_leaving(w, history, inputs, lanes, start, real, k, settle_step)
                    live -= leaving
                    if live == 0:
                        return
                add_sample(w, k >= settle_sample)
                if k == inputs.n_steps:
                    break
            if j == 0:
                start_pid(w)
            later = j > 0
            if plain_pid:
                pid_plain(w, h, inverse_denominator, later)
            else:
                pid_outputs(w, h, filter_time_constant, filtered, denominator,
                            inverse_denominator)
                mix_and_clamp(w, limit, conditional, back)
                apply_torques(w, clip_plant, plant_limit, later, saturated_at,
                              j >= settle_step)
            rk4_lanes(w, ideal, h, half_h, sixth_h)
    write_survivors(w, inputs, start, real, settle_step)
    keep_alive(work, delay_line, lanes)


# Two functions, not one jitted twice: numba's cache keys an entry by name, line and
# signature, not by the parallel flag (see core.episode).
@njit(cache=True, error_model='numpy')
def _blocks_serial(inputs):
    for block in range(inputs.block_start.shape[0]):
        _block(block, inputs)


@njit(cache=True, error_model='numpy', parallel=True)
def _blocks_parallel(inputs):
    for block in prange(inputs.block_start.shape[0]):
        _block(block, inputs)


class FastRunner:
    """
    Precomputes the inputs of several scenarios; runs batches of gains on all of them at once.

    ``run(gains)`` returns every key of ``finalize`` (the MSEs, the cross-track and effort
    metrics, ``cost``, ``diverged``, ``t_diverged``, ``outcome``) as an (N, S) array whose
    column ``s`` is
    ``EpisodeRunner(scenarios[s]).run(gains).metrics`` within 1e-9 relative on
    well-conditioned episodes, with the same divergence everywhere (see the module docstring).
    """

    def __init__(self, scenarios: Scenario | list[Scenario]) -> None:
        """Take one scenario or a list sharing ``dt``, ``substeps`` and ``t_end``."""
        if isinstance(scenarios, Scenario):
            scenarios = [scenarios]
        self.scenarios = list(scenarios)
        if not self.scenarios:
            raise ValueError('FastRunner needs at least one scenario')
        first = self.scenarios[0]
        for other in self.scenarios[1:]:
            if (other.sampling.dt != first.sampling.dt
                    or other.sampling.substeps != first.sampling.substeps
                    or other.n_steps != first.n_steps):
                raise ValueError('the scenarios of one FastRunner must share sampling.dt, '
                                 'sampling.substeps and trajectory.t_end')
        # the plain kernel's inputs, and the plain kernel for the rare reruns
        self.runners = [EpisodeRunner(s) for s in self.scenarios]
        self.ref = np.ascontiguousarray(np.stack([reference_rows(r.ref_x, r.ref_y, r.ref_theta)
                                                  for r in self.runners]))
        self.noise = np.ascontiguousarray(np.stack([r.noise for r in self.runners]))
        self.initial = np.ascontiguousarray(np.stack([r.initial for r in self.runners]))
        self.params = np.ascontiguousarray(np.stack([r.params for r in self.runners]))
        self.settings = np.ascontiguousarray(np.stack([r.settings for r in self.runners]))
        self.modes = np.array([r.mode for r in self.runners], dtype=np.int64)
        self.delays = np.array([s.delay_steps for s in self.scenarios], dtype=np.int64)
        self.sensing = np.array([s.sensing.active for s in self.scenarios], dtype=np.bool_)
        self.tau_max = np.array([s.robot.tau_max for s in self.scenarios])
        self.saturation_limit = np.array([s.saturation_limit for s in self.scenarios])
        self.compensate = np.array([s.compensates_delay for s in self.scenarios], dtype=np.bool_)
        self.settle = np.array([s.settle_indices for s in self.scenarios], dtype=np.int64)
        self.lateral_gain = np.array([s.controller.lateral_gain for s in self.scenarios])
        # wrap's exactness needs |theta_d - theta| < 1e15: a reference beyond 1e12 rad is run
        # by the plain kernel alone
        self.plain_only = np.abs(self.ref[:, 2, :]).max(axis=1) >= 1e12
        # the scenarios a block may mix: same distance error, sensing, delay, controller
        # clamp, anti-windup, filter and plant limit, whether k = 1 and c = 0, the delay
        # compensation and the settle indices (the block's loops take these as scalars; the
        # lateral gain is a row)
        groups: dict[tuple, list[int]] = {}
        for s in range(len(self.scenarios)):
            key = (int(self.modes[s]), bool(self.sensing[s]), int(self.delays[s]),
                   float(self.settings[s, C_LIMIT]), float(self.settings[s, C_STRATEGY]),
                   float(self.settings[s, C_FILTER]), float(self.tau_max[s]),
                   float(self.saturation_limit[s]),
                   bool(self.params[s, P_K] == 1.0 and self.params[s, P_C] == 0.0),
                   bool(self.compensate[s]), tuple(int(v) for v in self.settle[s]))
            groups.setdefault(key, []).append(s)
        self.groups = list(groups.values())
        finalize_groups: dict[tuple, list[int]] = {}
        for s, scenario in enumerate(self.scenarios):
            cost = scenario.cost
            finalize_groups.setdefault((scenario.sampling.dt, scenario.trajectory.t_end,
                                        cost.effort_weight, cost.smoothness_weight,
                                        cost.lost_distance, cost.max_saturated_fraction),
                                       []).append(s)
        self.finalize_groups = [(np.array(members), key)
                                for key, members in finalize_groups.items()]

    def _layout(self, n: int) -> tuple[np.ndarray, ...]:
        """Return the (scenario, candidate) pairs, scenario-major by group, and their blocks."""
        pair_scenario, starts, sizes = [], [], []
        for group in self.groups:
            first = len(pair_scenario) * n
            count = len(group) * n
            pair_scenario.extend(group)
            starts.extend(range(first, first + count, BLOCK))
            sizes.extend(min(BLOCK, first + count - start)
                         for start in range(first, first + count, BLOCK))
        return (np.repeat(np.array(pair_scenario, dtype=np.int64), n),
                np.tile(np.arange(n, dtype=np.int64), len(pair_scenario)),
                np.array(starts, dtype=np.int64), np.array(sizes, dtype=np.int64))

    def kernel_sums(self, gains, parallel: bool = True) -> tuple[np.ndarray, ...]:
        """
        Run the SIMD kernel alone: its sums (S, N, ``SUM_SIZE``), diverged indices and reruns.

        ``gains`` (N, 6): each scenario's ``controller.lateral_gain`` is ``k_lat``; (N, 7):
        ``k_lat`` is the row's seventh (``gains.gains_matrix``). The sums of pair ``(s, c)``
        are those ``_episode`` leaves, unless ``rerun[s, c]`` (the plain kernel's to run).
        """
        given = np.atleast_2d(np.asarray(gains, dtype=float))
        gains = gains_matrix(given)  # ValueError unless (N, 6) or (N, 7)
        if gains.shape[0] == 0:
            raise ValueError(f'gains must have shape (N, 6) or (N, 7), N >= 1, got {gains.shape}')
        n = gains.shape[0]
        n_scenarios = len(self.scenarios)
        if given.shape[1] == len(GAIN_NAMES):
            lateral_gains = np.repeat(self.lateral_gain[:, None], n, axis=1)
        else:
            lateral_gains = np.ascontiguousarray(np.broadcast_to(gains[:, 6], (n_scenarios, n)))
        first = self.scenarios[0]
        sums = np.zeros((n_scenarios, n, SUM_SIZE))
        diverged_index = np.full((n_scenarios, n), -1, dtype=np.int64)
        rerun = np.zeros((n_scenarios, n), dtype=np.bool_)
        kernel = _blocks_parallel if parallel else _blocks_serial
        kernel(BlockInputs(gains, *self._layout(n), self.ref, self.noise, self.initial,
                           self.params, self.settings, self.modes, self.delays, self.sensing,
                           self.tau_max, self.saturation_limit, self.compensate, self.settle,
                           lateral_gains, float(first.control_dt),
                           int(first.sampling.substeps), int(first.n_steps), sums,
                           diverged_index, rerun))
        rerun[self.plain_only, :] = True
        return sums, diverged_index, rerun

    def run(self, gains, parallel: bool = True) -> dict[str, np.ndarray]:
        """Run every row of ``gains`` (``kernel_sums``) on every scenario: ``finalize``'s keys."""
        sums, diverged_index, rerun = self.kernel_sums(gains, parallel)
        n, n_steps = sums.shape[1], self.scenarios[0].n_steps
        out: dict[str, np.ndarray] = {}
        for members, arguments in self.finalize_groups:
            # one finalize call per group of scenarios that share its arguments
            metrics = finalize(sums[members].reshape(-1, SUM_SIZE),
                               diverged_index[members].reshape(-1), n_steps + 1, *arguments)
            for key, values in metrics.items():
                if key not in out:
                    out[key] = np.empty((n, len(self.scenarios)), dtype=values.dtype)
                out[key][:, members] = values.reshape(len(members), n).T
        for s in np.flatnonzero(rerun.any(axis=1)):
            again = np.flatnonzero(rerun[s])
            plain = self.runners[s].run(np.atleast_2d(gains)[again]).metrics  # as the kernel
            for key in out:
                out[key][again, s] = plain[key]
        return out


def run_batch(scenarios: Scenario | list[Scenario], gains,
              parallel: bool = True) -> dict[str, np.ndarray]:
    """Run ``FastRunner(scenarios).run(gains, parallel)``."""
    return FastRunner(scenarios).run(gains, parallel=parallel)
