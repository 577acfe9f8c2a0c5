"""A scripted person at the teleop keyboard: steers the TCP above the button, then presses it."""

from __future__ import annotations

import numpy as np

from nvs_envs.data import teleop

AXIS_KEYS = [(ord("W"), ord("S")), (ord("A"), ord("D")), (ord("R"), ord("F"))]  # (+, -) of x, y, z
HOVER, PRESS, TOL = 0.07, -0.02, 0.005  # m above the cap's centre while moving there, while pressing


class ButtonPresser:
    """A key source for teleop sessions of turn_on_led: closes the gripper, then latches and
    unlatches the motion keys like a person watching the TCP (it starts afresh at step 0)."""

    def __init__(self, env) -> None:
        self.sim = env.unwrapped.sim

    def __call__(self, step: int) -> list[int]:
        if step == 0:
            self.cmd, self.pressing = teleop.TeleopCommand(), False
        keys = [teleop.GRIPPER_KEY] if step == 0 else []
        cap = self.sim.data.geom("button_cap").xpos
        tcp = self.sim.snapshot().robot_obs[:3]
        goal = np.array([cap[0], cap[1], cap[2] + HOVER])
        self.pressing = self.pressing or bool(np.all(np.abs(goal - tcp) < 2 * TOL))
        if self.pressing:
            goal[2] = cap[2] + PRESS
        for axis, (plus, minus) in enumerate(AXIS_KEYS):
            err = goal[axis] - tcp[axis]
            want, have = (0.0 if abs(err) < TOL else float(np.sign(err))), self.cmd.motion[axis]
            if want != have:
                keys.append(plus if (want or have) > 0 else minus)
        for key in keys:
            self.cmd = teleop.apply_key(self.cmd, key)
        return keys
