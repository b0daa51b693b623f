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
The robot in MuJoCo as a ``core.plant.Plant``: reset to a state, hold two torques per step.

``MujocoModel`` compiles the MJCF once per scenario (``plant.mjcf`` or the one ``mjcf``
generates) and finds the chassis's free joint and the two wheel motors; ``MujocoPlant`` owns
one ``MjData`` (one per thread: MuJoCo releases the GIL while it steps). A control step of
``h`` is ``h / plant.timestep`` MuJoCo steps with ``ctrl = (tau_right, tau_left)``. The
state it reports is the chassis frame's ``x``, ``y`` and yaw (unwrapped, as the model's
``theta``) and the two motor joints' speeds. MuJoCo's automatic reset on an unstable step is
switched off, so a diverging episode reads as non-finite and is scored as diverged.
"""

from __future__ import annotations

import math
import os
import sys
import threading

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.extras import import_extra
from diffdrive_pid.core.plant import PlantEpisodeRunner, State
from diffdrive_pid.core.scenario import quote, Scenario
from diffdrive_pid.physics.mjcf import robot_mjcf

mujoco = import_extra('mujoco')

STEP_TOLERANCE = 1e-9  # relative: how exactly plant.timestep must divide the control step
_stepping = threading.local()  # set while this thread is inside MujocoPlant.step
_handler_lock = threading.Lock()
_handler_installed = False


def _install_warning_handler() -> None:
    """
    Keep MuJoCo's warnings while stepping off stderr; print the others (model loading).

    MuJoCo's default handler also appends every warning to ``MUJOCO_LOG.TXT`` in the
    working directory, the user's; with this one nothing is written there.

    Stepping warnings (an unstable step, a near-singular inertia, a non-convex line search)
    come from candidates whose torques run away; the episode reports them as diverged. The
    hook is process-wide in MuJoCo.
    """
    global _handler_installed
    with _handler_lock:
        if _handler_installed:
            return

        def handler(message: str) -> None:
            if not getattr(_stepping, 'active', False):
                print(f'MuJoCo warning: {message}', file=sys.stderr)

        mujoco.set_mju_user_warning(handler)
        _handler_installed = True


def steps_per_control_step(scenario: Scenario) -> int:
    """Return ``h / plant.timestep``; ``UsageError`` unless it is a whole number."""
    ratio = scenario.control_dt / scenario.plant.timestep
    steps = round(ratio)
    if steps < 1 or abs(ratio - steps) > STEP_TOLERANCE * ratio:
        raise UsageError(f'plant.timestep ({scenario.plant.timestep:g} s) must divide the '
                         f'control step dt / substeps ({scenario.control_dt:g} s)')
    return steps


class MujocoModel:
    """The compiled MJCF of a scenario, its chassis joint and wheel motors (read-only)."""

    def __init__(self, scenario: Scenario) -> None:
        _install_warning_handler()  # before compiling: MuJoCo's own would write MUJOCO_LOG.TXT
        settings = scenario.plant
        self.robot = scenario.robot
        self.steps = steps_per_control_step(scenario)
        if settings.mjcf:
            path = settings.mjcf
            if settings.contact != 'stiff':
                raise UsageError(f'plant.contact: {settings.contact} is for the generated MJCF; '
                                 f'plant.mjcf {quote(path)} sets its own contact')
            if not os.path.isfile(path):
                raise UsageError(f'plant.mjcf: {quote(path)}: no such file')
            try:
                self.model = mujoco.MjModel.from_xml_path(path)
            except ValueError as error:
                raise UsageError(f'plant.mjcf: {quote(path)}: '
                                 f'{_first_line(error)}') from None
            where = f'plant.mjcf {quote(path)}'
        else:
            self.model = mujoco.MjModel.from_xml_string(robot_mjcf(
                scenario.robot, settings.timestep, settings.contact))
            where = 'the generated MJCF'
        model = self.model
        model.opt.timestep = settings.timestep
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        self.wheel_dofs = tuple(self._motor_dof(name, where, f'plant.{key}')
                                for key, name in (('right_actuator', settings.right_actuator),
                                                  ('left_actuator', settings.left_actuator)))
        self.actuators = tuple(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
                               for name in (settings.right_actuator, settings.left_actuator))
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, settings.chassis_body)
        if body < 0:
            raise UsageError(f'plant.chassis_body {quote(settings.chassis_body)} is not a body '
                             f'of {where} (bodies: {_names(model, mujoco.mjtObj.mjOBJ_BODY)})')
        joint = model.body_jntadr[body]
        if joint < 0 or model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_FREE:
            raise UsageError(f'plant.chassis_body {quote(settings.chassis_body)} of {where} '
                             'needs a free joint (its first joint)')
        self.chassis_qpos = int(model.jnt_qposadr[joint])
        self.chassis_dof = int(model.jnt_dofadr[joint])

    def body_speeds(self, omega_right: float, omega_left: float) -> tuple[float, float]:
        """Return eq 4's ``(v, theta_dot)`` of the wheel speeds (``robot.R``, ``robot.L``)."""
        return self.robot.body_speeds(omega_right, omega_left)

    def _motor_dof(self, name: str, where: str, key: str) -> int:
        model = self.model
        actuator = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        if actuator < 0:
            raise UsageError(f'{key} {quote(name)} is not an actuator of {where} (actuators: '
                             f'{_names(model, mujoco.mjtObj.mjOBJ_ACTUATOR)})')
        joint = model.actuator_trnid[actuator, 0]
        if model.actuator_trntype[actuator] != mujoco.mjtTrn.mjTRN_JOINT or \
                model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_HINGE:
            raise UsageError(f'{key} {quote(name)} of {where} must drive a hinge joint')
        return int(model.jnt_dofadr[joint])


class MujocoPlant:
    """One robot in MuJoCo: ``reset(state)`` and ``step(tau_right, tau_left)``."""

    def __init__(self, model: MujocoModel) -> None:
        self.mujoco_model = model
        self.data = mujoco.MjData(model.model)
        self.state: State = (0.0,) * 5

    def reset(self, state: State) -> State:
        """
        Put the chassis at ``(x, y, theta)`` on the floor, moving as the wheel speeds say.

        Everything else starts as the MJCF places it (``qpos0``), at rest; the wheels roll
        without slip: body speed ``v = R (wR + wL) / 2``, turn rate ``R (wR - wL) / (2 L)``
        are set on the free joint by the model's eq 4 (``robot.R``, ``robot.L``).
        """
        model, data = self.mujoco_model, self.data
        mujoco.mj_resetData(model.model, data)
        x, y, theta, omega_right, omega_left = (float(v) for v in state)
        q = model.chassis_qpos
        data.qpos[q:q + 2] = (x, y)
        data.qpos[q + 3:q + 7] = (math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2))
        v, theta_dot = model.body_speeds(omega_right, omega_left)
        dof = model.chassis_dof
        data.qvel[dof:dof + 3] = (v * math.cos(theta), v * math.sin(theta), 0.0)  # world
        data.qvel[dof + 3:dof + 6] = (0.0, 0.0, theta_dot)  # the chassis frame
        data.qvel[model.wheel_dofs[0]] = omega_right
        data.qvel[model.wheel_dofs[1]] = omega_left
        mujoco.mj_forward(model.model, data)
        self.state = (x, y, theta, omega_right, omega_left)
        return self.state

    def step(self, tau_right: float, tau_left: float) -> State:
        """Hold both torques over one control step: ``MujocoModel.steps`` MuJoCo steps."""
        model, data = self.mujoco_model, self.data
        data.ctrl[model.actuators[0]] = tau_right
        data.ctrl[model.actuators[1]] = tau_left
        _stepping.active = True
        try:
            mujoco.mj_step(model.model, data, nstep=model.steps)
        finally:
            _stepping.active = False
        q = model.chassis_qpos
        w, qx, qy, qz = data.qpos[q + 3:q + 7]
        yaw = math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        previous = self.state[2]
        turned = math.remainder(yaw - previous, 2.0 * math.pi)  # unwrap: |turn| < pi per step
        self.state = (float(data.qpos[q]), float(data.qpos[q + 1]), previous + turned,
                      float(data.qvel[model.wheel_dofs[0]]),
                      float(data.qvel[model.wheel_dofs[1]]))
        return self.state


def mujoco_runner(scenario: Scenario, threads: int = 1) -> PlantEpisodeRunner:
    """Return an ``EpisodeRunner``-like runner of ``scenario`` on MuJoCo (one model shared)."""
    model = MujocoModel(scenario)
    return PlantEpisodeRunner(scenario, lambda _: MujocoPlant(model), threads=threads)


def _names(model, kind) -> str:
    count = {mujoco.mjtObj.mjOBJ_BODY: model.nbody,
             mujoco.mjtObj.mjOBJ_ACTUATOR: model.nu}[kind]
    names = [mujoco.mj_id2name(model, kind, i) or f'#{i}' for i in range(count)]
    return quote(', '.join(names)) if names else 'none'


def _first_line(error: Exception) -> str:
    text = ' '.join(line.strip() for line in str(error).splitlines() if line.strip())
    return text[:200] if text else type(error).__name__
