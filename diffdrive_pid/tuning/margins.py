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
Stability margins of the two linearised, sampled PID loops (numpy; python-control's method).

Each loop is analysed on its own (loop-at-a-time): the cross-coupling between the loops is
neglected (linearised, ``mc d theta_dot^2`` in the ``v`` equation gives
``2 mc d theta_dot0 d(theta_dot)`` and ``-mc d theta_dot v`` in the ``theta`` equation gives
``-mc d theta_dot0 dv``; both are dropped), and so is everything nonlinear in the real loop:
the torque limits and anti-windup (the margins are those of the unsaturated loop), the
heading error's wrap, the rotation of the along-track error with ``theta`` and the noise.

Plants, from the ``(v, theta_dot)`` form of MODEL.md linearised about the reference's
operating point at ``t = 0`` (``v0 = v_d(0)``)::

    loop 1 (u_v -> travelled distance):  G1(s) = b_v  / (s (s + a_v))
        b_v  = 2 k / (R (m + 2 Iw/R^2)),          a_v  = 2 c / (R^2 (m + 2 Iw/R^2))
    loop 2 (u_theta -> theta):           G2(s) = b_th / (s (s + a_th))
        b_th = 2 k L / (R J),   a_th = (mc d v0 [centripetal only] + 2 c L^2/R^2) / J,
        J = I + 2 Iw L^2/R^2                      (b_th equals RobotParams.azimuth_gain)

Each is discretised with a zero-order hold at the control period ``h = scenario.control_dt``
(the matrix exponential of the plant's state space, ``scipy.linalg.expm``, as
``control.sample_system(..., 'zoh')`` computes it through scipy). The controller is the core's
discrete PID exactly::

    C(z) = kp + ki h z/(z - 1) + kd (z - 1)/((Tf + h) z - Tf)

(integral including the current sample; with ``Tf = 0`` the derivative is
``(kd/h)(1 - z^-1)``), and a sensing delay of ``d`` samples is ``z^-(d substeps)`` in steps of
``h``. The open loop is ``L(z) = C(z) z^-(d substeps) G(z)`` and the loop is closed with unit
negative feedback.

The lateral loop (MODEL.md "Converging to the path"): with ``k_lat > 0`` the azimuth loop's
error is ``e_theta = wrap(theta_d + atan(k_lat n) - theta)``, ``n = -e_x sin theta_d + e_y cos
theta_d`` (``core.control``). In the path frame of the reference point let ``y`` be the
robot's offset to the left of the path and ``psi = theta - theta_d`` its heading error; ``n``
is the left component of ``(e_x, e_y)``, the reference minus the robot, so ``n = -y``, and
for small errors::

    e_theta = theta_d - atan(k_lat y) - theta  ~  -(psi + k_lat y)
    dy/dt   = v sin psi                        ~  v psi

(``v`` the path speed; the curvature terms ``omega_d a`` and ``omega_d y`` that couple ``y``
with the along-track error ``a`` are dropped with the rest of the cross-coupling, ``a`` being
the distance loop's). In Laplace terms ``y = (v / s) psi``, so ``-e_theta = (1 + k_lat v / s)
psi``: the plant from the azimuth torque input ``u_theta`` to what the PID sees becomes::

    G2_lat(s) = G2(s) (1 + k_lat v / s) = b_th (s + k_lat v) / (s^2 (s + a_th))

and the azimuth loop broken at its torque input is ``L(s) = C2(s) G2(s) (1 + k_lat v / s)``
(times the sensing delay), closed with unit negative feedback as before: the lateral loop
adds an integrator and a zero at ``-k_lat v`` (its crossover, the look-ahead ``1 / k_lat`` at
speed ``v``), ``atan(k_lat v / w)`` of phase lag at ``w``. ``theta`` and ``y`` are both
continuous states behind the torques' zero-order hold, so the whole ``G2_lat`` is ZOH-sampled
(not ``G2``'s ZOH times a discrete integrator; computed as ``ZOH[G2] + k_lat v ZOH[G2 / s]``,
the hold being linear). ``k_lat = 0`` is the loop above, computed by
the same code: today's margins exactly. The speed is ``path_speed``: the largest ``|v_d|``
over the episode's samples (the circle's ``trajectory.v``; the sine's ``sqrt(1 + (2 pi /
t_end)^2)``, its speed at ``t = 0``, where ``loop_plants`` linearises too). The largest speed
gives the largest ``k_lat v``, the most phase lag at the crossover: the worst case of the path
for the phase and delay margins. A gains vector has 6 entries (``k_lat`` is then the
scenario's ``controller.lateral_gain``) or 7 (``k_lat`` last).

Margins (``control.stability_margins(L, method='poly')``'s method, in numpy: the crossings are
the roots of two polynomials in ``z`` on the unit circle): the gain margin as a ratio, chosen
as python-control chooses it (the phase crossover whose margin is nearest 1 in log: above 1 the
gain may grow by that factor, below 1 it is a lower margin); the phase margin in degrees at the
gain crossover python-control picks (smallest ``|PM|``); the delay margin in seconds, ``PM
(rad) / w_c`` with ``PM`` taken in [0, 360), the smallest over all gain crossovers (with
several it need not be the one of the reported PM; a loop that is not stable has 0); crossover
frequencies in rad/s. The -180 deg crossing that the integrators put at ``w = 0`` is not a
phase crossover here (``PHASE_CROSSOVER_FLOOR``). No crossover gives an infinite margin (and a
nan frequency). ``stable`` means every pole of ``feedback(L, 1)`` has modulus below ``1 -
STABILITY_TOLERANCE``: a pole on the unit circle (pure D on an integrating plant leaves one at
``z = 1``) is not stable.

Why not python-control itself: importing it costs about 1.8 s of CPU (scipy.signal,
matplotlib), paid by every tuner and ``evaluate`` for margins that take milliseconds; the
few numpy lines of its polynomial method are here instead, and tests hold them to
python-control (``control.sample_system`` and ``control.stability_margins``, pinned in
requirements.txt), which certification's disk margin still uses.
"""

from __future__ import annotations

from functools import lru_cache
import math
from typing import Any, Mapping, NamedTuple
import warnings

from diffdrive_pid.core.references import reference
import numpy as np

LOOPS = ('velocity', 'azimuth')
# A closed-loop pole counts as stable when its modulus is below 1 - STABILITY_TOLERANCE.
STABILITY_TOLERANCE = 1e-9
# Phase crossovers below this fraction of the Nyquist frequency are dropped: the loop's
# integrators put a -180 deg crossing at w = 0 (|L| infinite, gain margin 0), and the rounding
# of that multiple root at z = 1 scatters spurious crossings just above it. A real crossing
# that low only gives a lower gain margin of about 0 anyway. Gain crossovers are all kept.
PHASE_CROSSOVER_FLOOR = 1e-3
GAIN_COUNT = 6  # the PID pair's gains; a seventh entry is k_lat
GAIN_COUNTS = (GAIN_COUNT, GAIN_COUNT + 1)


class DiscreteLoop(NamedTuple):
    """A discrete SISO transfer function ``num(z) / den(z)`` with sample time ``dt`` (s)."""

    num: np.ndarray
    den: np.ndarray
    dt: float

    def __call__(self, z) -> np.ndarray:
        """Return the response at the complex points ``z`` (as python-control evaluates it)."""
        z = np.atleast_1d(z).astype(complex, copy=False)
        return np.polyval(self.num, z) / np.polyval(self.den, z)


def _leading_zeros_removed(coefficients) -> np.ndarray:
    """Return the coefficients without leading zeros (``[0.]`` for all zeros), as control.tf."""
    coefficients = np.atleast_1d(np.asarray(coefficients, dtype=float))
    nonzero = np.flatnonzero(coefficients)
    return coefficients[nonzero[0]:] if nonzero.size else np.zeros(1)


def discrete_loop(loop) -> DiscreteLoop:
    """
    Return ``loop`` as a ``DiscreteLoop``: one already, or a SISO python-control system.

    As ``control.tf`` makes it: the coefficients lose their leading zeros, and a zero
    numerator has the denominator ``1``.
    """
    num, den = loop.num, loop.den
    if not isinstance(loop, DiscreteLoop):  # python-control: num[output][input]
        num, den = num[0][0], den[0][0]
    num = _leading_zeros_removed(num)
    den = np.ones(1) if not num.any() else _leading_zeros_removed(den)
    return DiscreteLoop(num, den, float(loop.dt))


@lru_cache(maxsize=256)
def loop_plants(scenario) -> dict[str, tuple[float, float]]:
    """
    Continuous plants ``b / (s (s + a))`` of both loops: ``{'velocity': (b_v, a_v), ...}``.

    Linearised about ``v0 = v_d(0)`` of the scenario's reference; cross-coupling neglected.
    Memoised per scenario (a frozen dataclass): do not change the returned dict.
    """
    robot = scenario.robot
    v0 = float(reference(scenario.trajectory, 0.0).v[0])
    mass = robot.m + 2.0 * robot.Iw / robot.R ** 2
    yaw_inertia = robot.inertia + 2.0 * robot.Iw * robot.L ** 2 / robot.R ** 2
    b_v = 2.0 * robot.k / (robot.R * mass)
    a_v = 2.0 * robot.c / (robot.R ** 2 * mass)
    b_th = 2.0 * robot.k * robot.L / (robot.R * yaw_inertia)
    centripetal = robot.mc * robot.d * v0 if robot.centripetal else 0.0
    a_th = (centripetal + 2.0 * robot.c * robot.L ** 2 / robot.R ** 2) / yaw_inertia
    return {'velocity': (b_v, a_v), 'azimuth': (b_th, a_th)}


@lru_cache(maxsize=256)
def path_speed(scenario) -> float:
    """
    Return the lateral loop's speed ``v``: the largest ``|v_d|`` over the episode's samples.

    The circle's ``trajectory.v``; the sine's ``v_d(0)`` (see the module doc). Memoised per
    scenario.
    """
    return float(np.max(np.abs(reference(scenario.trajectory, scenario.sample_times()).v)))


def lateral_gain_of(scenario, gains) -> float:
    """Return ``k_lat``: the seventh of ``gains``, else the scenario's ``lateral_gain``."""
    gains = np.asarray(gains, dtype=float).reshape(-1)
    if gains.size not in GAIN_COUNTS:
        raise ValueError(f'gains must have {GAIN_COUNT} or {GAIN_COUNT + 1} entries, '
                         f'got {gains.size}')
    return float(gains[GAIN_COUNT]) if gains.size > GAIN_COUNT else float(
        scenario.controller.lateral_gain)


@lru_cache(maxsize=256)
def _zoh_polynomials(b: float, a: float, h: float,
                     integrators: int) -> tuple[np.ndarray, np.ndarray]:
    """
    ZOH discretisation of ``b / (s^integrators (s + a))`` at ``h``: ``(num, den)`` in ``z``.

    The exact hold: ``expm`` of the controllable canonical form with its input, ``h`` long,
    then ``den = det(zI - Ad)`` and ``num = det(zI - Ad + Bd C) - den`` (``D = 0``); what
    ``control.sample_system(tf, h, 'zoh')`` gives through scipy.signal (a test holds them
    equal), without importing it.
    """
    from scipy.linalg import expm  # here: scipy.linalg costs 0.2 s to import
    continuous_den = np.array([1.0, a] + [0.0] * integrators)
    states = continuous_den.size - 1
    augmented = np.zeros((states + 1, states + 1))
    augmented[0, :states] = -continuous_den[1:] * h  # companion matrix, first row
    augmented[1:states, :states - 1] = np.eye(states - 1) * h
    augmented[0, states] = h  # the input enters the first state
    hold = expm(augmented)
    state_matrix, input_matrix = hold[:states, :states], hold[:states, states]
    output_matrix = np.zeros(states)
    output_matrix[-1] = b  # y = b x_last: numerator b over the whole denominator
    den = np.poly(state_matrix)
    num = np.poly(state_matrix - np.outer(input_matrix, output_matrix)) - den
    return _leading_zeros_removed(num), den


def _plant_polynomials(b: float, a: float, h: float,
                       lateral: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """
    ZOH discretisation at ``h`` of ``b / (s (s + a))`` times ``(1 + lateral / s)``.

    ``(num, den)`` in ``z``; ``lateral`` is ``k_lat v`` (rad/s), 0: the plant alone. The hold
    is linear in the plant, so the ZOH of ``G (1 + lateral / s)`` is ``ZOH[G] + lateral
    ZOH[G / s]``: both parts are memoised per plant, and a new ``k_lat`` costs two polynomial
    operations, not a discretisation (a tuner searching ``k_lat`` asks for thousands).
    """
    num, den = _zoh_polynomials(b, a, h, 1)
    if lateral == 0.0:
        return num, den
    integrated_num, integrated_den = _zoh_polynomials(b, a, h, 2)  # den (z - 1), monic
    return np.polyadd(np.polymul(num, [1.0, -1.0]), lateral * integrated_num), integrated_den


def pid_polynomials(kp: float, ki: float, kd: float, h: float,
                    tf: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """
    ``(num, den)`` of the core's discrete PID ``kp + ki h z/(z-1) + kd (z-1)/((tf+h) z - tf)``.

    A term whose gain is 0 adds no pole (so no cancelled pole-zero pair enters the loop).
    """
    integral_den = np.array([1.0, -1.0]) if ki != 0.0 else np.array([1.0])
    derivative_den = np.array([tf + h, -tf]) if kd != 0.0 else np.array([1.0])
    den = np.polymul(integral_den, derivative_den)
    num = kp * den
    if ki != 0.0:
        num = np.polyadd(num, np.polymul([ki * h, 0.0], derivative_den))
    if kd != 0.0:
        num = np.polyadd(num, np.polymul([kd, -kd], integral_den))
    return num, den


def pid_loop_polynomials(b: float, a: float, kp: float, ki: float, kd: float, h: float,
                         tf: float = 0.0, delay: int = 0,
                         lateral: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``(num, den)`` in ``z`` of ``pid_loop``'s open loop, ``den`` monic, nothing cancelled."""
    if not h > 0.0:
        raise ValueError(f'h must be > 0, got {h}')
    if not tf >= 0.0:
        raise ValueError(f'the derivative filter time constant must be >= 0, got {tf}')
    if int(delay) != delay or delay < 0:
        raise ValueError(f'delay must be a whole number >= 0, got {delay}')
    if not (math.isfinite(lateral) and lateral >= 0.0):
        raise ValueError(f'the lateral crossover k_lat v must be finite and >= 0, got {lateral}')
    plant_num, plant_den = _plant_polynomials(float(b), float(a), float(h), float(lateral))
    pid_num, pid_den = pid_polynomials(float(kp), float(ki), float(kd), float(h), float(tf))
    num = np.polymul(pid_num, plant_num)
    den = np.polymul(pid_den, plant_den)
    if delay:
        den = np.concatenate([den, np.zeros(int(delay))])  # times z^delay
    return num / den[0], den / den[0]


def pid_loop(b: float, a: float, kp: float, ki: float, kd: float, h: float, tf: float = 0.0,
             delay: int = 0, lateral: float = 0.0) -> DiscreteLoop:
    """
    Open loop ``L(z) = C(z) z^-delay G(z)``: the discrete PID on the ZOH of ``b/(s (s+a))``.

    ``delay`` is in steps of ``h``; ``tf`` is the derivative filter time constant (s);
    ``lateral`` > 0 (``k_lat v``, rad/s) makes the plant ``b (s + lateral) / (s^2 (s + a))``
    (the azimuth loop with line of sight, module doc).
    """
    num, den = pid_loop_polynomials(b, a, kp, ki, kd, h, tf, delay, lateral)
    return discrete_loop(DiscreteLoop(num, den, h))


def closed_loop_poles(loop) -> np.ndarray:
    """Poles of ``feedback(loop, 1)``: the roots of ``den + num`` of the open loop."""
    loop = discrete_loop(loop)
    return np.roots(np.polyadd(loop.den, loop.num))


def _unit_circle_crossings(difference: np.ndarray, degree: int,
                           dt: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the roots ``z`` of ``difference`` on the upper unit circle and their ``w`` (rad/s).

    A root counts when ``||z| - 1| < eps ** (1 / degree)`` (``degree`` the length of the
    longer product polynomial), with ``0 <= arg z < pi``: python-control's ``_z_filter``.
    """
    z = np.roots(difference)
    z = z[np.abs(np.abs(z) - 1.0) < np.finfo(float).eps ** (1.0 / degree)]
    angle = np.angle(z)
    upper = (angle >= 0.0) & (angle < math.pi)
    return z[upper], angle[upper] / dt


def crossover_margins(loop) -> tuple[np.ndarray, ...]:
    """
    Return every gain margin, phase margin and their crossovers of a discrete open loop.

    What ``control.stability_margins(loop, returnall=True, method='poly')`` returns, less the
    stability margin (which that function finds with scipy's minimiser; no caller here uses
    it), computed as that function computes it: with ``p`` and ``q`` the degrees of ``num``
    and ``den``, the phase crossings solve ``num(z) den(1/z) z^q = num(1/z) den(z) z^p``
    (``L(z) = L(1/z)``: ``L`` real) and the gain crossings ``num(z) num(1/z) z^p = den(z)
    den(1/z) z^q`` (``|L| = 1``), both on the unit circle; only the crossings of the negative
    real axis are phase crossovers. ``loop`` is a ``DiscreteLoop`` or a python-control system.
    A test holds the two to the same numbers.
    """
    loop = discrete_loop(loop)
    num, den, dt = loop.num, loop.den, loop.dt
    excess = len(num) - len(den)  # p - q <= 0: proper
    if excess > 0:
        raise ValueError('not a proper transfer function: the numerator is of higher degree')
    shift = [1.0] + [0.0] * (-excess)  # z^(q - p)
    real_left = np.polymul(num, den[::-1])
    real_right = np.polymul(np.polymul(num[::-1], den), shift)
    z_phase, w_phase = _unit_circle_crossings(np.polysub(real_left, real_right),
                                              len(real_right), dt)
    magnitude_left = np.polymul(np.polymul(num, num[::-1]), shift)
    magnitude_right = np.polymul(den, den[::-1])
    z_gain, w_gain = _unit_circle_crossings(np.polysub(magnitude_left, magnitude_right),
                                            len(magnitude_right), dt)
    keep = w_gain > 0.0
    z_gain, w_gain = z_gain[keep], w_gain[keep]
    phase_response = loop(z_phase)
    negative = phase_response <= 0.0  # only the crossings of the negative real axis
    w_phase, phase_response = w_phase[negative], phase_response[negative]
    order = np.argsort(w_phase)
    w_phase, phase_response = w_phase[order], phase_response[order]
    gain_response = loop(z_gain)
    order = np.argsort(w_gain)
    w_gain, gain_response = w_gain[order], gain_response[order]
    with np.errstate(all='ignore'):  # |L| = 0 gives an infinite gain margin, as there
        gms = 1.0 / np.abs(phase_response)
    pms = np.remainder(np.angle(gain_response, deg=True), 360.0) - 180.0
    return (np.asarray(gms, dtype=float), np.asarray(pms, dtype=float),
            np.asarray(w_phase, dtype=float), np.asarray(w_gain, dtype=float))


def margins_of(loop, characteristic: np.ndarray | None = None) -> dict[str, Any]:
    """
    Margins of a discrete SISO open loop with unit negative feedback (see the module doc).

    Returns ``gain_margin``, ``phase_margin_deg``, ``delay_margin_s``, ``crossover_rad_s``
    (gain crossover), ``phase_crossover_rad_s``, ``stable`` and ``max_pole_modulus`` (the
    largest closed-loop pole modulus: below 1 is stable, a continuous measure for a tuner).
    ``characteristic`` (the closed loop's denominator ``den + num``) overrides the one taken
    from ``loop``, which reduces to ``1`` when ``loop`` is 0 (all gains 0). ``loop`` is a
    ``DiscreteLoop`` or a python-control system.
    """
    loop = discrete_loop(loop)
    h = loop.dt
    with warnings.catch_warnings():  # |L| = inf at a crossing on z = 1 is expected
        warnings.simplefilter('ignore', RuntimeWarning)
        gms, pms, w_phase, w_gain = crossover_margins(loop)
    gms, pms = np.asarray(gms, dtype=float), np.asarray(pms, dtype=float)
    w_phase, w_gain = np.asarray(w_phase, dtype=float), np.asarray(w_gain, dtype=float)
    keep = w_phase >= PHASE_CROSSOVER_FLOOR * math.pi / h
    gms, w_phase = gms[keep], w_phase[keep]
    gain_margin, phase_crossover = math.inf, math.nan
    if gms.size and not np.isinf(gms).all():
        with np.errstate(divide='ignore'):
            index = int(np.argmin(np.abs(np.log(gms))))
        gain_margin, phase_crossover = float(gms[index]), float(w_phase[index])
    phase_margin, crossover = math.inf, math.nan
    if pms.size:
        index = int(np.argmin(np.abs(pms)))
        phase_margin, crossover = float(pms[index]), float(w_gain[index])
    if characteristic is None:
        poles = closed_loop_poles(loop)
    else:
        poles = np.roots(characteristic)
    pole_modulus = float(np.max(np.abs(poles), initial=0.0))
    stable = pole_modulus < 1.0 - STABILITY_TOLERANCE
    if not stable:
        delay_margin = 0.0
    elif pms.size:
        # The delay that turns each gain crossover's phase lag to -180 deg; the first one wins.
        delay_margin = float(np.min(np.radians(np.remainder(pms, 360.0)) / w_gain))
    else:
        delay_margin = math.inf
    return {'gain_margin': gain_margin, 'phase_margin_deg': phase_margin,
            'delay_margin_s': delay_margin, 'crossover_rad_s': crossover,
            'phase_crossover_rad_s': phase_crossover, 'stable': bool(stable),
            'max_pole_modulus': pole_modulus}


def loop_arguments(scenario, gains, derivative_filter_time_constant: float | None = None,
                   delay_samples: int | None = None) -> list[tuple[str, tuple]]:
    """
    Return ``[(loop name, (b, a, kp, ki, kd, h, Tf, delay steps, lateral)), ...]``, both loops.

    The arguments of ``single_loop_margins`` and ``single_loop_pole_modulus``: the plants of
    ``loop_plants``, the loop's three gains, the control period, ``Tf``, the sensing delay
    in control steps (the scenario's unless given) and the lateral loop's crossover ``k_lat
    v`` (``lateral_gain_of`` times ``path_speed``; the azimuth loop's, 0 for the velocity
    loop).
    """
    gains = np.asarray(gains, dtype=float).reshape(-1)
    lateral_gain = lateral_gain_of(scenario, gains)
    if not (math.isfinite(lateral_gain) and lateral_gain >= 0.0):
        raise ValueError(f'k_lat must be finite and >= 0, got {lateral_gain}')
    if derivative_filter_time_constant is None:
        derivative_filter_time_constant = scenario.controller.derivative_filter_time_constant
    if delay_samples is None:
        delay_samples = scenario.sensing.delay_samples
    tf = float(derivative_filter_time_constant)
    if int(delay_samples) != delay_samples or delay_samples < 0:
        raise ValueError(f'delay_samples must be a whole number >= 0, got {delay_samples}')
    steps = int(delay_samples) * int(scenario.sampling.substeps)
    h = float(scenario.control_dt)
    plants = loop_plants(scenario)
    lateral = {'velocity': 0.0,
               'azimuth': lateral_gain * path_speed(scenario) if lateral_gain else 0.0}
    return [(name, (*plants[name], *(float(g) for g in gains[3 * index:3 * index + 3]), h,
                    tf, steps, lateral[name]))
            for index, name in enumerate(LOOPS)]


def loop_margins(scenario, gains, *, derivative_filter_time_constant: float | None = None,
                 delay_samples: int | None = None) -> dict[str, dict[str, Any]]:
    """
    Margins of the velocity (gains 0-2) and azimuth (gains 3-5, with ``k_lat``) loops.

    ``gains`` is ``[kp1, ki1, kd1, kp2, ki2, kd2]`` or that and ``k_lat`` (with 6, ``k_lat``
    is the scenario's ``controller.lateral_gain``): the azimuth loop includes the lateral
    loop of line of sight at ``path_speed`` (module doc). ``Tf`` and the sensing delay ``d`` (in
    samples of ``sampling.dt``) are the scenario's ``controller.derivative_filter_time_constant``
    and ``sensing.delay_samples`` unless given: the loop as it is deployed, so the delay
    margin is the delay it tolerates on top of the modelled one. Loop-at-a-time, linearised
    about ``v_d(0)``, cross-coupling neglected (module doc). Returns
    ``{'velocity': {...}, 'azimuth': {...}}``, each as ``margins_of`` plus the plant's
    ``plant_gain`` ``b``, ``plant_pole`` ``a`` and ``lateral_crossover_rad_s`` ``k_lat v``.
    """
    return {name: dict(single_loop_margins(*arguments)) for name, arguments in loop_arguments(
        scenario, gains, derivative_filter_time_constant, delay_samples)}


def closed_loop_pole_modulus(scenario, gains) -> float:
    """Return the largest closed-loop pole modulus of both loops (numpy only, no margins)."""
    return max(single_loop_pole_modulus(*arguments)
               for _, arguments in loop_arguments(scenario, gains))


@lru_cache(maxsize=65536)
def single_loop_pole_modulus(b: float, a: float, kp: float, ki: float, kd: float, h: float,
                             tf: float, delay: int, lateral: float = 0.0) -> float:
    """Return the largest closed-loop pole modulus of one loop, memoised like the margins."""
    num, den = pid_loop_polynomials(b, a, kp, ki, kd, h, tf=tf, delay=delay, lateral=lateral)
    return float(np.max(np.abs(np.roots(np.polyadd(den, num))), initial=0.0))


@lru_cache(maxsize=65536)
def single_loop_margins(b: float, a: float, kp: float, ki: float, kd: float, h: float,
                        tf: float, delay: int, lateral: float = 0.0) -> dict[str, Any]:
    """
    Return ``margins_of`` one loop (and its plant and lateral crossover), memoised.

    The keys added are ``plant_gain``, ``plant_pole`` and ``lateral_crossover_rad_s``.

    A tuner asks for the same loop again and again: ABC changes one gain per candidate, so
    one of the two loops is its parent's, and the velocity plant is the same on every path.
    Callers must not change the returned dict (``loop_margins`` copies it).
    """
    num, den = pid_loop_polynomials(b, a, kp, ki, kd, h, tf=tf, delay=delay, lateral=lateral)
    record = margins_of(DiscreteLoop(num, den, h), characteristic=np.polyadd(den, num))
    record['plant_gain'] = b
    record['plant_pole'] = a
    record['lateral_crossover_rad_s'] = float(lateral)
    return record


def _plain(value: Any) -> Any:
    """Return ``value`` as a JSON-ready bool, float or ``None`` (for inf and nan)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, float, np.integer, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def margins_record(margins: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """``loop_margins``'s result with plain floats, bools and ``None`` for inf/nan (JSON)."""
    return {loop: {key: _plain(value) for key, value in values.items()}
            for loop, values in margins.items()}


def min_margins(record: Mapping[str, Mapping[str, Any]]) -> tuple[float, float]:
    """
    ``(phase_margin_deg, delay_margin_s)`` of the worse loop, for tuner constraints.

    A loop that is not stable gives ``(-inf, 0.0)``, so any stability requirement rejects it.
    ``None`` (a JSON record's inf or nan) counts as inf. Each value is the minimum over the
    loops on its own (the two may come from different loops).
    """
    phase_margin, delay_margin = math.inf, math.inf
    for values in record.values():
        if not values['stable']:
            return -math.inf, 0.0
        loop_phase = values['phase_margin_deg']
        loop_delay = values['delay_margin_s']
        phase_margin = min(phase_margin, math.inf if loop_phase is None else float(loop_phase))
        delay_margin = min(delay_margin, math.inf if loop_delay is None else float(loop_delay))
    return phase_margin, delay_margin


def batch_min_margins(scenario, gains_array, **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """``min_margins`` of each row of ``gains_array`` (N, 6 or 7): arrays ``(pm_deg, dm_s)``."""
    gains_array = np.atleast_2d(np.asarray(gains_array, dtype=float))
    phase_margins = np.empty(gains_array.shape[0])
    delay_margins = np.empty(gains_array.shape[0])
    for row, gains in enumerate(gains_array):
        phase_margins[row], delay_margins[row] = min_margins(
            loop_margins(scenario, gains, **kwargs))
    return phase_margins, delay_margins
