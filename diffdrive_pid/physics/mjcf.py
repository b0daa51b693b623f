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
The robot's MJCF, generated from the scenario's ``robot.*`` so MuJoCo and eq 8 model one robot.

Bodies (``base_link`` is the chassis frame: the middle of the axle, ``x`` forward)::

    chassis   free joint; mass mc at (d, 0, 0), yaw inertia Ic about its centre of mass
    wheels    at (0, -L, 0) and (0, +L, 0): hinge about y (positive = forward), mass mw,
              inertia Iw about the axle and Im about a diameter, viscous damping c
    motors    right_motor, left_motor: torque gear k, ctrlrange +-tau_max (0: none)

With these, MuJoCo's total yaw inertia is ``Ic + mc d^2 + 2 mw L^2 + 2 Im`` (the model's
``I``), its wheel-space mass matrix is eq 8's ``M`` and the centre-of-mass offset gives the
centripetal coupling ``c0`` by itself. The choices that make MuJoCo's contact behave like the
model's ideal rolling wheel, each measured (docs/mujoco.md):

- The wheels collide as spheres of radius R: one contact point, as in the model. A cylinder
  touches with its rim edges and scrubs when the robot turns (metres off in 5 s).
- The floor has no friction of its own (MuJoCo takes the larger friction and condim of the
  two geoms): wheel contacts get the wheels' friction 1 with condim 3, the casters none, so
  they carry load without braking (a braking caster lifted the robot off the floor).
- One load-carrying caster at ``2d`` ahead of the axle (each wheel then carries
  ``g (mw + mc/4)``, 5.4 N by default) and an anti-tip caster behind, 2 mm above the floor:
  with both touching they would share the weight with the wheels in a way the model has not.
- Stiff, nearly rigid contact (``contact='stiff'``, ``plant.contact``'s default):
  ``solref = (2 timestep, 1)``, ``solimp = (0.99, 0.999, 0.001)``, elliptic friction cones
  with ``impratio 100`` and noslip iterations, so the wheels neither sink nor creep; the
  ``implicitfast`` integrator. ``contact='default'`` leaves these contact settings at MuJoCo's
  defaults (``solref (0.02, 1)``, ``solimp (0.9, 0.95, 0.001)``, pyramidal cones, ``impratio
  1``, no noslip iterations) and keeps everything else: the second plant variant, in which
  the soft contact lets the wheels creep (slip by 90-125 mm over 5 s open loop).
"""

from __future__ import annotations

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.model import RobotParams
from diffdrive_pid.core.parameters import CONTACT_MODELS

ANTI_TIP_CLEARANCE = 0.002  # m above the floor: it only touches when the robot tips back
MIN_YAW_INERTIA = 1e-9  # kg m^2: MuJoCo needs a positive inertia where the model's Ic is 0
NOSLIP_ITERATIONS = 10
WHEEL_WIDTH = 0.02  # m, of the drawn wheels (not collided: the spheres are)


def check_representable(robot: RobotParams) -> None:
    """Raise ``UsageError`` for robot parameters that no rigid-body MJCF can have."""
    if abs(robot.m - (robot.mc + 2 * robot.mw)) > 1e-9 * robot.m:
        raise UsageError(f'the MuJoCo plant needs robot.m = mc + 2 mw (m = {robot.m:g}, '
                         f'mc + 2 mw = {robot.mc + 2 * robot.mw:g})')
    if not robot.centripetal:
        raise UsageError('robot.centripetal: false has no MuJoCo counterpart (physics always '
                         'has the centre-of-mass coupling)')
    if robot.mc <= 0 or robot.mw <= 0 or robot.Im <= 0:
        raise UsageError('the MuJoCo plant needs robot.mc, mw and Im > 0')
    if chassis_yaw_inertia(robot) < -1e-9 * robot.inertia:  # not rounding
        raise UsageError(f'robot.I = {robot.inertia:g} is below mc d^2 + 2 mw L^2 + 2 Im: no '
                         'chassis has a negative inertia')


def chassis_yaw_inertia(robot: RobotParams) -> float:
    """Return the chassis's yaw inertia about its centre of mass: ``Ic``, or what ``I`` leaves."""
    return robot.inertia - robot.mc * robot.d ** 2 - 2 * robot.mw * robot.L ** 2 - 2 * robot.Im


def contact_xml(timestep: float, contact: str = 'stiff') -> tuple[str, str]:
    """
    Return the ``<option>`` attributes after the integrator and the ``<default>`` element.

    ``stiff``: the nearly rigid contact of the module doc; ``default``: MuJoCo's own (nothing
    set). ``UsageError`` for another name.
    """
    if contact not in CONTACT_MODELS:
        raise UsageError(f'unknown plant.contact {contact!r} (known: {", ".join(CONTACT_MODELS)})')
    if contact == 'default':
        return '', ''
    return (f' cone="elliptic" impratio="100"\n          noslip_iterations="{NOSLIP_ITERATIONS}"',
            f"""
  <default>
    <geom solref="{2 * timestep!r} 1" solimp="0.99 0.999 0.001"/>
  </default>""")


def robot_mjcf(robot: RobotParams, timestep: float, contact: str = 'stiff') -> str:
    """Return the MJCF (XML text) of ``robot`` with MuJoCo's ``timestep`` [s] and ``contact``."""
    options, defaults = contact_xml(timestep, contact)
    check_representable(robot)
    R, L, d = robot.R, robot.L, robot.d  # noqa: N806 (the paper's symbols)
    ahead = 1.0 if d >= 0 else -1.0
    caster_x = 2 * abs(d) if abs(d) > R / 2 else L  # the load caster, on the side of the COM
    caster_radius = R / 2
    caster_z = caster_radius - R
    # Roll and pitch inertias of a chassis plate (2 caster_x by 2 L); equal, so a zero yaw
    # inertia still meets MuJoCo's triangle inequality.
    tilt_inertia = robot.mc * ((2 * caster_x) ** 2 + (2 * L) ** 2) / 24
    yaw_inertia = max(chassis_yaw_inertia(robot), MIN_YAW_INERTIA)
    limit = (f' ctrllimited="true" ctrlrange="{-robot.tau_max!r} {robot.tau_max!r}"'
             if robot.tau_max > 0 else '')

    def wheel(name: str, side: float) -> str:
        return f"""
      <body name="{name}_wheel" pos="0 {side * L!r} 0">
        <joint name="{name}_wheel_joint" type="hinge" axis="0 1 0" damping="{robot.c!r}"/>
        <inertial pos="0 0 0" mass="{robot.mw!r}"
                  diaginertia="{robot.Im!r} {robot.Iw!r} {robot.Im!r}"/>
        <geom name="{name}_wheel_contact" type="sphere" size="{R!r}" friction="1 0 0"
              condim="3" group="3"/>
        <geom name="{name}_wheel_visual" type="cylinder" size="{R!r} {WHEEL_WIDTH / 2!r}"
              zaxis="0 1 0" contype="0" conaffinity="0" group="1"/>
      </body>"""

    wheels = wheel('right', -1.0) + wheel('left', 1.0)
    return f"""<mujoco model="diffdrive_pid">
  <compiler angle="radian"/>
  <option timestep="{timestep!r}" integrator="implicitfast"{options}/>{defaults}
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" friction="0 0 0" condim="1"/>
    <body name="chassis" pos="0 0 {R!r}">
      <freejoint name="base_link"/>
      <inertial pos="{d!r} 0 0" mass="{robot.mc!r}"
                diaginertia="{tilt_inertia!r} {tilt_inertia!r} {yaw_inertia!r}"/>
      <geom name="caster" type="sphere" size="{caster_radius!r}"
            pos="{ahead * caster_x!r} 0 {caster_z!r}" friction="0 0 0" condim="1"/>
      <geom name="anti_tip_caster" type="sphere" size="{caster_radius!r}"
            pos="{-ahead * caster_x!r} 0 {caster_z + ANTI_TIP_CLEARANCE!r}" friction="0 0 0"
            condim="1"/>{wheels}
    </body>
  </worldbody>
  <actuator>
    <motor name="right_motor" joint="right_wheel_joint" gear="{robot.k!r}"{limit}/>
    <motor name="left_motor" joint="left_wheel_joint" gear="{robot.k!r}"{limit}/>
  </actuator>
</mujoco>
"""
