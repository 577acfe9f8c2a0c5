"""The plan of every task, by name: one skill family's plan bound to that task's arguments.

A plan is a generator of relative actions that reads the scene when each of its moves starts,
so it works from any start state in which its task is feasible, including a state another
expert left behind. The families, over the shared primitives of :mod:`~nvs_envs.experts.motion`:
:mod:`~nvs_envs.experts.pick` (pick, release, rotate, stack), :mod:`~nvs_envs.experts.place`
(lift from and place into the table, the compartments and the drawer), :mod:`~nvs_envs.experts.compartment`
(taking a block out of a compartment), :mod:`~nvs_envs.experts.push` and
:mod:`~nvs_envs.experts.articulations` (door, drawer, button, switch); :mod:`~nvs_envs.experts.grasp`
holds the grasp geometry they share.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import partial
from types import MappingProxyType

from nvs_envs.experts.articulations import drawer, flip_switch, press_button, slide_door
from nvs_envs.experts.motion import Actions, Motion
from nvs_envs.experts.pick import rotate, stack, unstack
from nvs_envs.experts.place import lift, place
from nvs_envs.experts.push import push, push_into_drawer
from nvs_envs.scene.variants import BLOCKS
from nvs_envs.tasks.predicates import COLOURS, get_task

Plan = Callable[[Motion], Actions]


def _block_plans() -> dict[str, Plan]:
    """The plans of the tasks named after a block: rotate, push and lift."""
    table: dict[str, Plan] = {}
    for colour, block in zip(COLOURS, BLOCKS):
        for side, sign in (("left", 1), ("right", -1)):
            table[f"rotate_{colour}_block_{side}"] = partial(rotate, block=block, sign=sign)
        for side, sign in (("right", 1), ("left", -1)):
            table[f"push_{colour}_block_{side}"] = partial(push, block=block, sign=sign)
        for where in ("table", "slider", "drawer"):
            table[f"lift_{colour}_block_{where}"] = partial(lift, block=block, where=where)
    return table


PLANS: Mapping[str, Plan] = MappingProxyType({
    **_block_plans(),
    "move_slider_left": partial(slide_door, sign=+1),
    "move_slider_right": partial(slide_door, sign=-1),
    "open_drawer": partial(drawer, sign=+1),
    "close_drawer": partial(drawer, sign=-1),
    "place_in_slider": partial(place, where="slider"),
    "place_in_drawer": partial(place, where="drawer"),
    "push_into_drawer": push_into_drawer,
    "turn_on_led": press_button,
    "turn_off_led": press_button,
    "turn_on_lightbulb": partial(flip_switch, on=True),
    "turn_off_lightbulb": partial(flip_switch, on=False),
    "stack_block": stack,
    "unstack_block": unstack,
})


def plan_for(task: str) -> Plan:
    """The plan of ``task`` (raises ValueError, listing the valid names, for an unknown one)."""
    get_task(task)
    return PLANS[task]
