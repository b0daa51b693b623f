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
The sections of a scenario as frozen dataclasses, each key with its schema (``core.schema``).

``robot``, ``sampling``, ``controller``, ``sensing``, ``cost``, ``initial_offset`` and
``plant`` (``trajectory`` is ``core.references.TrajectoryParams``, beside its registry of
shapes). Each field's ``Setting`` is the one place its meaning, unit, range and choices are
written. This module imports no numba, so a scenario is read and checked without compiling.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from diffdrive_pid.core.schema import setting
import numpy as np

DISTANCE_ERROR_MODES = ('signed', 'unsigned', 'along')
ANTIWINDUP_STRATEGIES = ('none', 'conditional_integration', 'back_calculation')
DELAY_COMPENSATIONS = ('none', 'reference_time')
CONTACT_MODELS = ('stiff', 'default')  # plant.contact: the generated MJCF's (docs/mujoco.md)
LATERAL_GAIN_BOUNDS = (0.0, 20.0)  # k_lat's own search space [1/m] (MODEL.md)
INITIAL_STATES = ('matched', 'v1', 'rest')
MAX_SEED = 2 ** 63 - 1
_MUJOCO_ONLY = 'mujoco_simulator: '  # how a description of a key only that node reads starts


@dataclass(frozen=True)
class RobotParams:
    """Table 1 of the paper plus the constants it leaves out (Ic, k, c)."""

    R: float = setting(0.05, 'wheel radius', unit='m', note=' (> 0)', low=0, low_open=True)
    L: float = setting(0.1, 'half the wheel separation', unit='m', note=' (> 0)', low=0,
                       low_open=True)
    d: float = setting(0.1, 'centre of mass ahead of the axle centre', unit='m')
    mc: float = setting(1.8, 'chassis mass', unit='kg')
    mw: float = setting(0.1, 'mass of one wheel', unit='kg')
    m: float = setting(2.0, 'total mass, mc + 2 mw', unit='kg', note=' (> 0)', low=0,
                       low_open=True)
    Im: float = setting(0.0025, 'inertia of a wheel about a diameter', unit='kg m^2')
    Iw: float = setting(0.001, 'inertia of a wheel about its axle', unit='kg m^2',
                        note=' (> 0)', low=0, low_open=True)
    Ic: float = setting(0.0, 'chassis yaw inertia about the centre of mass', unit='kg m^2')
    k: float = setting(1.0, 'torque gain (K = k I)')
    c: float = setting(0.0, 'viscous friction of the wheels', unit='N m s')
    centripetal: bool = setting(True, 'the centripetal term of eq 8')
    tau_max: float = setting(0.0, "the motors' torque limit per wheel, applied to whatever "
                             'arrives', unit='N m', note='; 0 = none', low=0)
    # the paper's symbol; overrides the sum when given (null in YAML, 0.0 as a ROS parameter)
    I: float | None = setting(None, 'total yaw inertia', unit='kg m^2',  # noqa: E741
                              note='; 0 = Ic + mc d^2 + 2 mw L^2 + 2 Im',
                              null='computed from the parts')

    @property
    def inertia(self) -> float:
        """Total yaw inertia ``I = Ic + mc d^2 + 2 mw L^2 + 2 Im`` unless given directly."""
        if self.I is not None:
            return self.I
        return self.Ic + self.mc * self.d ** 2 + 2 * self.mw * self.L ** 2 + 2 * self.Im

    @property
    def m11(self) -> float:
        """Diagonal entry of M: ``Iw + R^2/(4L^2) (m L^2 + I)``."""
        return self.Iw + self.R ** 2 / (4 * self.L ** 2) * (self.m * self.L ** 2 + self.inertia)

    @property
    def m12(self) -> float:
        """Off-diagonal entry of M: ``R^2/(4L^2) (m L^2 - I)``."""
        return self.R ** 2 / (4 * self.L ** 2) * (self.m * self.L ** 2 - self.inertia)

    @property
    def c0(self) -> float:
        """Centripetal coefficient ``R^2 mc d / (2L)`` (0 when the term is switched off)."""
        return self.R ** 2 * self.mc * self.d / (2 * self.L) if self.centripetal else 0.0

    @property
    def mass_matrix(self) -> np.ndarray:
        """Return the 2x2 inertia matrix M of eq 8."""
        return np.array([[self.m11, self.m12], [self.m12, self.m11]])

    @property
    def azimuth_gain(self) -> float:
        """``b_theta = k R / (L (m11 - m12))``: rad/s^2 of yaw per N m of ``u_theta``."""
        return self.k * self.R / (self.L * (self.m11 - self.m12))

    def packed(self) -> np.ndarray:
        """Parameters as the float64 vector the jitted functions take (``core.model.P_*``)."""
        return np.array([self.R, self.L, self.m11, self.m12, self.c0, self.k, self.c])

    def wheel_speeds(self, v: float, theta_dot: float) -> tuple[float, float]:
        """Return wheel speeds ``wR = (v + L theta_dot)/R``, ``wL = (v - L theta_dot)/R``."""
        return (v + self.L * theta_dot) / self.R, (v - self.L * theta_dot) / self.R

    def body_speeds(self, omega_right: float, omega_left: float) -> tuple[float, float]:
        """Body speed and turn rate ``(v, theta_dot)`` of eq 4 (``core.model.body_velocity``)."""
        from diffdrive_pid.core.model import body_velocity  # jitted: numba only when asked
        return body_velocity(omega_right, omega_left, self.packed())


@dataclass(frozen=True)
class SamplingParams:
    """Sample period ``dt`` and the number of control/RK4 substeps per sample."""

    dt: float = setting(0.01, 'sample period', unit='s', note=' (> 0)', low=0, low_open=True)
    substeps: int = setting(1, 'control steps per sample: the PID and RK4 period is '
                            'dt/substeps', low=1)


@dataclass(frozen=True)
class ControllerParams:
    """
    The ``controller`` section of a scenario (the controller node's parameters).

    ``torque_limit`` (N m, 0 = none) defaults to ``robot.tau_max`` when a scenario is loaded;
    ``tracking_time_constant`` ``Tt`` (s) 0 means control_toolbox's rule (``sqrt(kd/ki)``, or
    ``kp/ki`` without ``kd``); ``derivative_filter_time_constant`` ``Tf`` (s) 0 means none.
    ``lateral_gain`` ``k_lat`` (1/m) steers back onto the path: the azimuth loop tracks
    ``theta_ref = theta_d + atan(k_lat n)`` (0: the paper's ``theta_d``); with
    ``delay_compensation`` ``reference_time`` a pose ``d`` samples old meets the reference of
    its own time (MODEL.md, "Converging to the path").
    """

    distance_error: str = setting('along', 'distance error e_d of the velocity loop',
                                  choices=DISTANCE_ERROR_MODES)
    torque_limit: float = setting(0.0, "the controller's clamp on each wheel torque", unit='N m',
                                  note='; 0 = none', low=0, null='robot.tau_max')
    antiwindup_strategy: str = setting('none', 'anti-windup of both loops (control_toolbox '
                                       'names)', choices=ANTIWINDUP_STRATEGIES)
    tracking_time_constant: float = setting(
        0.0, 'back-calculation tracking time constant Tt', unit='s',
        note='; 0 = sqrt(kd/ki), or kp/ki without kd', low=0)
    derivative_filter_time_constant: float = setting(
        0.0, 'derivative filter Tf of kd s/(Tf s + 1)', unit='s', note='; 0 = unfiltered',
        low=0)
    lateral_gain: float = setting(
        0.0, 'k_lat: the azimuth loop tracks theta_d + atan(k_lat n), n the cross-track error',
        unit='1/m', note="; 0 = the paper's theta_d", low=0)
    delay_compensation: str = setting(
        'none', "which reference a delayed pose is compared with: now's, or reference_time: "
        "the pose's own", choices=DELAY_COMPENSATIONS)

    def packed(self) -> np.ndarray:
        """Return the settings as the float64 vector the jitted PID takes (``C_*`` indices)."""
        return np.array([self.torque_limit,
                         float(ANTIWINDUP_STRATEGIES.index(self.antiwindup_strategy)),
                         self.tracking_time_constant, self.derivative_filter_time_constant])


@dataclass(frozen=True)
class SensingParams:
    """
    What the controller sees: the true pose ``delay_samples`` samples ago, plus noise.

    The noise is one fixed sequence per scenario and ``seed`` (``Scenario.sensing_noise``),
    Gaussian with ``pose_noise_stddev`` (m, on x and y) and ``yaw_noise_stddev`` (rad).
    """

    pose_noise_stddev: float = setting(0.0, 'Gaussian noise on the x and y of /odom', unit='m',
                                       low=0)
    yaw_noise_stddev: float = setting(0.0, 'Gaussian noise on the yaw of /odom', unit='rad',
                                      low=0)
    delay_samples: int = setting(0, '/odom reports the pose of this many samples ago (the '
                                 'controller: for delay_compensation)', low=0)
    seed: int = setting(0, 'seed of the fixed /odom noise sequence', low=0, below=MAX_SEED + 1)

    @property
    def active(self) -> bool:
        """Tell whether the controller sees anything but the true pose."""
        return self.pose_noise_stddev > 0 or self.yaw_noise_stddev > 0 or self.delay_samples > 0


@dataclass(frozen=True)
class CostParams:
    """
    Effort terms of the optimizer's cost ``J = MSE + we mean(tau^2) + ws mean(dtau^2)``.

    And the rule of an episode's ``outcome`` (``core.metrics``): ``lost`` when the position
    error passes ``lost_distance`` at a sample with ``t >= settle_time``, ``limit_cycle`` when
    more than ``max_saturated_fraction`` of the control steps from then on have a wheel at the
    torque limit.
    """

    effort_weight: float = setting(0.0, "the tuning cost's weight of the mean squared wheel "
                                   'torque', low=0)
    smoothness_weight: float = setting(0.0, "the tuning cost's weight of the mean squared "
                                       'torque change per control step', low=0)
    settle_time: float = setting(1.0, 'the outcome judges the samples from this time on',
                                 unit='s', low=0)
    lost_distance: float = setting(0.2, 'an episode whose position error passes this after '
                                   'settle_time is lost', unit='m', note=' (> 0)', low=0,
                                   low_open=True)
    max_saturated_fraction: float = setting(
        0.5, 'an episode with more of its control steps after settle_time at the torque limit '
        'is a limit cycle', low=0, high=1)


def settle_indices(settle_time: float, dt: float, control_dt: float) -> tuple[int, int]:
    """Return the first sample (period ``dt``) and control step with ``t >= settle_time``."""
    def first(period: float) -> int:
        return max(0, int(math.ceil(settle_time / period - 1e-9)))
    return first(dt), first(control_dt)


@dataclass(frozen=True)
class InitialOffset:
    """An offset added to the start pose ``(x_d(0), y_d(0), theta_d(0))``."""

    x: float = setting(0.0, 'offset of the initial x from the reference', unit='m')
    y: float = setting(0.0, 'offset of the initial y from the reference', unit='m')
    theta: float = setting(0.0, 'offset of the initial heading from the reference', unit='rad')


@dataclass(frozen=True)
class PlantParams:
    """
    The MuJoCo plant (``diffdrive_pid.physics``), used when ``--plant mujoco`` is chosen.

    ``mjcf`` '' means the robot's MJCF generated from ``robot.*``; a user's file names its two
    wheel motors (``right_actuator``, ``left_actuator``) and the chassis body (its frame is
    ``base_link``, with a free joint). ``timestep`` (s) must divide the control step.
    ``contact`` is the generated MJCF's: ``stiff`` (nearly rigid, so the wheels roll as the
    model's do) or ``default`` (MuJoCo's own soft contact, where the wheels creep).
    """

    mjcf: str = setting('', f"{_MUJOCO_ONLY}the robot's MJCF file",
                        note="; '' = generated from robot.*")
    timestep: float = setting(0.001, f"{_MUJOCO_ONLY}MuJoCo's timestep", unit='s',
                              note='; must divide dt / substeps', low=0, low_open=True)
    right_actuator: str = setting('right_motor',
                                  f'{_MUJOCO_ONLY}the right wheel motor in the MJCF')
    left_actuator: str = setting('left_motor', f'{_MUJOCO_ONLY}the left wheel motor in the MJCF')
    chassis_body: str = setting('chassis',
                                f'{_MUJOCO_ONLY}the chassis body (base_link, a free joint)')
    contact: str = setting('stiff', f"{_MUJOCO_ONLY}the generated MJCF's contact: stiff "
                           "(rolls like the model) or default (MuJoCo's soft contact)",
                           note='; with plant.mjcf, that file sets its own',
                           choices=CONTACT_MODELS)
