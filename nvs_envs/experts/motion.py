"""Motion primitives of the scripted experts, as generators of 7-D relative actions.

Each primitive steers the controller's persistent target pose (read through
:class:`~nvs_envs.experts.view.DeskView`) toward a waypoint with relative actions, so a
recorded action sequence replays exactly. Task plans compose them with ``yield from``.
Noise (seeded): waypoint offsets, per-move speed changes and DART-style action noise, which
the closed loop then corrects.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass

import numpy as np

from nvs_envs.experts.view import DeskView
from nvs_envs.rotations import euler_to_mat, mat_to_euler, rotation_angle, wrap_angle
from nvs_envs.scene.robot import RobotSpec
from nvs_envs.scene.variants import BLOCKS

Actions = Generator[np.ndarray, None, None]
OPEN, CLOSE = 1.0, -1.0
SAFE_Z = 0.60  # TCP height for free-space moves over the desk
BASE_XY = np.array(RobotSpec().base_pos[:2])  # the robot's base
HOME_POS = np.array([0.03, -0.23, 0.58])  # about the initial TCP position
HOME_YAW = np.pi / 2
COMPARTMENT_EXIT_Y = -0.11  # TCP y to back out to from a compartment
REACH_START = 0.66  # horizontal TCP distance from the base beyond which the fingers lean out
REACH_SPAN = 0.14  # ... reaching the full lean this much further out
REACH_TILT = 0.6  # rad: the full lean, which brings the wrist 0.14 m nearer the base


@dataclass(frozen=True)
class ExpertConfig:
    """How fast and how regular an expert is.

    ``speed`` is the largest relative-action component of free moves (1 = 2 cm a step);
    ``waypoint_noise`` (m) jitters free-space waypoints and, scaled by 0.15, contact ones;
    ``speed_noise`` is the log-normal spread of each move's speed; ``action_noise`` is the
    standard deviation of Gaussian noise added to every executed action (DART).
    """

    speed: float = 0.8
    fine_speed: float = 0.4
    waypoint_noise: float = 0.0
    speed_noise: float = 0.0
    action_noise: float = 0.0

    def __post_init__(self) -> None:
        for name in ("speed", "fine_speed"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)}")
        for name in ("waypoint_noise", "speed_noise", "action_noise"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @classmethod
    def noisy(cls, level: float = 1.0) -> "ExpertConfig":
        """A less regular expert for play data (``level`` scales all noise)."""
        return cls(waypoint_noise=0.01 * level, speed_noise=0.2 * level, action_noise=0.1 * level)


def top_down(yaw: float) -> np.ndarray:
    """TCP rotation pointing the fingers straight down, closing along heading ``yaw - pi/2``."""
    return euler_to_mat(np.array([np.pi, 0.0, yaw]))


def reach_lean(pos: np.ndarray) -> tuple[float, np.ndarray]:
    """How far (rad) the fingers lean outward at ``pos`` and the horizontal direction from the
    base: a top-down hand cannot reach the desk's far corners, a leaning one can."""
    d = np.asarray(pos[:2], float) - BASE_XY
    dist = float(np.linalg.norm(d))
    return REACH_TILT * float(np.clip((dist - REACH_START) / REACH_SPAN, 0.0, 1.0)), d / max(dist, 1e-9)


def lean_out(rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """``rot`` (a downward hand) leaned away from the base as :func:`reach_lean` says."""
    angle, d = reach_lean(pos)
    if angle == 0.0 or rot[2, 2] > -0.9:
        return rot
    axis = np.array([d[1], -d[0], 0.0])  # horizontal; turning about it moves the fingertips outward
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    turn = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)  # Rodrigues
    return turn @ rot


def tilted_down(yaw: float, tilt: float) -> np.ndarray:
    """:func:`top_down` with the fingers leaning ``tilt`` rad toward +y (hand toward -y)."""
    return _tilt_x(tilt) @ top_down(yaw)


def _tilt_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def facing_forward(down: float = 0.0) -> np.ndarray:
    """TCP rotation pointing the fingers along +y (away from the robot), closing along z;
    ``down`` tilts the fingers that many rad below level."""
    return _tilt_x(-down) @ euler_to_mat(np.array([-np.pi / 2, 0.0, 0.0]))


ARRIVE_TOL = 1e-3  # m: a move's target this near its goal has arrived
ARRIVE_NOISE = 4.0  # ... or, once its clean action got there, within this many standard deviations of a step's noise
HALT_STEPS = 5  # steps a halting move's hand stands still, its target arrived, before it gives up the tolerance
HALT_MOVE = 0.001  # m: ... moving less than this over them
HALT_TURN = 0.01  # rad: ... and turning less than this


class Motion:
    """The primitives bound to one view, config and random generator."""

    def __init__(self, view: DeskView, config: ExpertConfig, rng: np.random.Generator) -> None:
        self.view = view
        self.config = config
        self.rng = rng
        self.gripper = OPEN if view.sim.gripper_action > 0 else CLOSE
        self.clean_action = np.zeros(7)  # the last emitted action without its DART noise
        # where the blocks lay when the expert began: its task counts a push from there, also
        # when a later plan starts from where an earlier one left the block
        self.start_blocks = {b: view.block_pos(b) for b in BLOCKS}
        self.start_held = view.held_block()  # a place or stack task may have to pick it up again

    # ----------------------------------------------------------- helpers
    def jitter(self, pos: np.ndarray, contact: bool = False) -> np.ndarray:
        """``pos`` plus the configured waypoint noise (smaller for contact waypoints)."""
        sigma = self.config.waypoint_noise * (0.15 if contact else 1.0)
        if sigma == 0.0:
            return np.asarray(pos, float)
        return np.asarray(pos, float) + self.rng.normal(0.0, sigma, 3)

    def _speed(self, speed: float | None) -> float:
        s = self.config.speed if speed is None else speed
        if self.config.speed_noise:
            s *= float(np.exp(self.rng.normal(0.0, self.config.speed_noise)))
        return float(np.clip(s, 0.15, 1.0))

    def _emit(self, action: np.ndarray) -> np.ndarray:
        """The executed action: ``action`` plus the DART noise, clipped; ``clean_action`` keeps it without the noise."""
        self.clean_action = action.copy()
        self.clean_action[:6] = np.clip(action[:6], -1.0, 1.0)
        if self.config.action_noise:
            action = action.copy()
            action[:6] += self.rng.normal(0.0, self.config.action_noise, 6)
        action[:6] = np.clip(action[:6], -1.0, 1.0)
        return action

    def _arrived(self, pos: np.ndarray, reached: bool) -> bool:
        """Whether the target is at ``pos``. Under action noise it never settles within
        ARRIVE_TOL; waiting until it does by chance would put random pauses into the data
        (the state does not show when they end), so once the last clean action ``reached``
        ``pos`` the spread of one step's noise counts as arrived too."""
        slack = ARRIVE_NOISE * self.config.action_noise * self.view.pos_step if reached else 0.0
        return bool(np.linalg.norm(self.view.target_pos() - pos) < ARRIVE_TOL + slack)

    def _reaches(self, action: np.ndarray, pos: np.ndarray) -> bool:
        """Whether ``action`` without its noise brings the target to ``pos``."""
        return bool(np.linalg.norm(self.view.target_pos() + action[:3] * self.view.pos_step - pos) < 1e-9)

    def _action(self, pos: np.ndarray, rot: np.ndarray | None, speed: float) -> np.ndarray:
        v = self.view
        action = np.zeros(7)
        dpos = (pos - v.target_pos()) / v.pos_step
        peak = np.abs(dpos).max()
        action[:3] = dpos * (speed / peak) if peak > speed else dpos
        if rot is not None:
            deul = wrap_angle(mat_to_euler(rot) - v.target_euler()) / v.rot_step
            peak = np.abs(deul).max()
            action[3:6] = deul * (speed / peak) if peak > speed else deul
        action[6] = self.gripper
        return action

    # ----------------------------------------------------------- primitives
    def _resolve(self, rot: np.ndarray | None, pos: np.ndarray, exact: bool, reach: bool = True) -> np.ndarray | None:
        """The hand rotation to steer to: leaned out for reach (unless not ``reach``: a pose
        checked to be within reach as it is) and, unless ``exact``, the nearer of ``rot`` and
        its half turn about the approach axis (the two fingers are alike), so the wrist never
        winds up toward its limits over a chain of tasks."""
        if rot is None:
            return None
        if not exact:
            flipped = rot @ np.diag([-1.0, -1.0, 1.0])
            now = self.view.target_mat()
            if self._turn_cost(now, flipped) < self._turn_cost(now, rot):
                rot = flipped
        return lean_out(rot, pos) if reach else rot

    def _turn_cost(self, now: np.ndarray, rot: np.ndarray) -> float:
        """The turn from ``now`` to ``rot`` plus how far it would leave the wrist from rest
        (a turn about the approach axis goes to the wrist joint, against its sign)."""
        q7, _, _ = self.view.joint7()
        dyaw = float(wrap_angle(mat_to_euler(rot)[2] - mat_to_euler(now)[2]))
        rest = float(self.view.sim.controller.rest[6])
        return _angle(now, rot) + abs(q7 - dyaw - rest)

    def move(self, pos: np.ndarray, rot: np.ndarray | None = None, *, speed: float | None = None,
             tol: float = 0.006, rot_tol: float = 0.06, max_steps: int = 80,
             until: Callable[[], bool] | None = None, exact: bool = False, leash: float | None = None,
             reach: bool = True, halt: bool = True) -> Actions:
        """Drive the target to ``pos`` (and rotation ``rot``), then wait for the TCP to
        arrive within ``tol`` m / ``rot_tol`` rad; stop early when ``until()`` holds, or (with
        ``halt``) once the hand has stood still for HALT_STEPS steps after its target arrived:
        a pose a little out of reach (fingertips come down on a surface above where the plan
        put them, a hand stopped short of a handle) gains nothing from waiting out
        ``max_steps``. (Under action noise the hand rarely stands that still, so a noisy
        expert's moves seldom halt.)
        ``exact`` keeps ``rot`` as given (grasps whose wrist turn was planned). With a
        ``leash`` the target waits while the TCP lags it by more than that many metres:
        where the arm, stretched out, swings joints 1 and 3 against their torque limits, a
        target running ahead would drag the hand off its straight line. ``reach`` False steers
        to ``rot`` as given, not leaned out (see :meth:`_resolve`)."""
        pos = np.asarray(pos, float)
        rot = self._resolve(rot, pos, exact, reach)
        s = self._speed(speed)
        still: list[tuple[np.ndarray, np.ndarray]] = []  # the hand's poses since its target arrived
        reached = False
        for _ in range(max_steps):
            if until is not None and until():
                return
            v = self.view
            err = np.linalg.norm(v.tcp_pos() - pos)
            rerr = 0.0 if rot is None else _angle(v.tcp_mat(), rot)
            arrived = self._arrived(pos, reached)
            if err < tol and rerr < rot_tol and arrived:
                return
            turned = rot is None or _angle(v.target_mat(), rot) < HALT_TURN  # the target's rotation arrived too
            if halt and arrived and turned:
                still.append((v.tcp_pos(), v.tcp_mat()))
                del still[:-HALT_STEPS]
                if len(still) == HALT_STEPS and np.linalg.norm(still[-1][0] - still[0][0]) < HALT_MOVE \
                        and _angle(still[0][1], still[-1][1]) < HALT_TURN:
                    return
            else:
                still.clear()
            action = self._action(pos, rot, s)
            if leash is not None and np.linalg.norm(v.target_pos() - v.tcp_pos()) > leash:
                action[:3] = 0.0
            reached = self._reaches(action, pos)
            yield self._emit(action)

    def push(self, pos: np.ndarray, rot: np.ndarray | None = None, *, speed: float | None = None,
             max_steps: int = 80, until: Callable[[], bool] | None = None, exact: bool = False) -> Actions:
        """Drive the target to ``pos`` against resistance: done when ``until()`` holds, the
        target arrived and the TCP stopped moving, or after ``max_steps``."""
        pos = np.asarray(pos, float)
        rot = self._resolve(rot, pos, exact)
        s = self._speed(speed if speed is not None else self.config.fine_speed)
        last = self.view.tcp_pos()
        still = 0
        reached = False
        for _ in range(max_steps):
            if until is not None and until():
                return
            v = self.view
            now = v.tcp_pos()
            still = still + 1 if self._arrived(pos, reached) and np.linalg.norm(now - last) < 5e-4 else 0
            if still >= 3:
                return
            last = now
            action = self._action(pos, rot, s)
            reached = self._reaches(action, pos)
            yield self._emit(action)

    def lead_push(self, pos: np.ndarray, direction: np.ndarray, lead: float, rot: np.ndarray | None = None, *,
                  max_steps: int = 60, until: Callable[[], bool] | None = None) -> Actions:
        """Push along the horizontal unit ``direction`` through ``pos`` (the other two axes are
        held at ``pos``) with the target kept ``lead`` m ahead of the TCP: a steady push at the
        speed the arm takes, from which :meth:`brake` stops the hand within a step. Done when
        ``until()`` holds or after ``max_steps``."""
        d = np.array([direction[0], direction[1], 0.0]) / np.linalg.norm(direction[:2])
        pos = np.asarray(pos, float)
        rot = self._resolve(rot, pos, False)
        for _ in range(max_steps):
            if until is not None and until():
                return
            tcp = self.view.tcp_pos()
            along = float((tcp - pos) @ d)
            yield self._emit(self._action(pos + d * (along + lead), rot, 1.0))

    def brake(self, direction: np.ndarray, back: float = 0.008) -> Actions:
        """Stop the hand at once: the target jumps to ``back`` m behind the TCP along the
        horizontal unit ``direction`` (one step, for a target at most 2 cm ahead), so that a
        block it was pushing slides on alone."""
        d = np.array([direction[0], direction[1], 0.0]) / np.linalg.norm(direction[:2])
        target = self.view.target_pos()
        tcp = self.view.tcp_pos()
        target -= d * float((target - tcp) @ d + back)
        yield self._emit(self._action(target, None, 1.0))

    def hold(self, steps: int) -> Actions:
        """Keep the target where it is for ``steps`` steps."""
        for _ in range(steps):
            yield self._emit(self._action(self.view.target_pos(), None, 1.0))

    def grip(self, close: bool, max_steps: int = 12) -> Actions:
        """Close or open the fingers and wait until they stop moving."""
        self.gripper = CLOSE if close else OPEN
        last = self.view.gripper_width()
        for i in range(max_steps):
            yield self._emit(self._action(self.view.target_pos(), None, 1.0))
            w = self.view.gripper_width()
            if i >= 3 and abs(w - last) < 2e-4:
                return
            last = w

    def home(self, max_wait: int = 30) -> Actions:
        """Return to the initial hand pose and let the arm settle into its initial posture
        (the IK's posture term pulls it there), so that a large reorientation afterwards
        starts from the same arm configuration whatever came before."""
        yield from self.lift_clear()
        yield from self._go_home(max_wait)

    def _go_home(self, max_wait: int = 30) -> Actions:
        p = self.view.tcp_pos()
        if p[1] > -0.2 and p[2] < 0.5:  # clear of the desk before swinging back
            yield from self.move([p[0], -0.25, max(p[2], 0.5)], None, max_steps=40, tol=0.02)
        yield from self.move(HOME_POS, top_down(HOME_YAW), max_steps=100, tol=0.015, exact=True)
        for _ in range(max_wait):
            if _rest_error(self.view) < 0.1:
                return
            yield self._emit(self._action(self.view.target_pos(), None, 1.0))

    def lift_clear(self, z: float = SAFE_Z) -> Actions:
        """Leave the current spot safely: out of a compartment, from under the desk top, up."""
        p = self.view.tcp_pos()
        if p[2] < z - 0.01:
            if p[1] > 0.0 and p[2] < 0.62:  # inside a slider compartment: back out first, past
                # the door handle (it stands out to y = -0.04) with room for a held block
                yield from self.move([p[0], COMPARTMENT_EXIT_Y, p[2] + 0.01], max_steps=50, tol=0.01)
                p = self.view.tcp_pos()
            yield from self.move([p[0], p[1], z], max_steps=60, tol=0.02)
        if self.view.tcp_mat()[2, 2] > -0.85:  # the hand is not pointing down: reset the arm
            yield from self._go_home()


def _rest_error(view: DeskView) -> float:
    """Largest arm-joint distance (rad) from the controller's rest (initial) posture."""
    c = view.sim.controller
    return float(np.abs(view.sim.data.qpos[view.sim.arm_qpos] - c.rest).max())


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """The angle (rad) of the rotation from ``a`` to ``b``."""
    return rotation_angle(a.T @ b)
