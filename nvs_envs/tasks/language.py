"""This project's language instructions for the 34 subtasks.

Each task has ten training paraphrases and one evaluation phrasing that is never among any
task's training ones, so that evaluation measures generalisation to unseen wording. Block
tasks share templates in which ``{c}`` stands for the block's colour.
"""

from __future__ import annotations

import numpy as np

from nvs_envs.tasks.predicates import COLOURS, Task, get_task

# task-name template -> (training templates, evaluation template)
_TEMPLATES: dict[str, tuple[tuple[str, ...], str]] = {
    "rotate_{c}_block_right": ((
        "rotate the {c} block to the right",
        "turn the {c} block clockwise",
        "twist the {c} block rightwards",
        "spin the {c} block a quarter turn to the right",
        "give the {c} block a clockwise turn",
        "rotate the {c} cube clockwise",
        "turn the {c} block towards the right",
        "grab the {c} block and twist it to the right",
        "swivel the {c} block round to the right",
        "twist the {c} cube clockwise without moving it away",
    ), "take the {c} block and turn it right"),
    "rotate_{c}_block_left": ((
        "rotate the {c} block to the left",
        "turn the {c} block counterclockwise",
        "twist the {c} block leftwards",
        "spin the {c} block a quarter turn to the left",
        "give the {c} block an anticlockwise turn",
        "rotate the {c} cube anticlockwise",
        "turn the {c} block towards the left",
        "grab the {c} block and twist it to the left",
        "swivel the {c} block round to the left",
        "twist the {c} cube counterclockwise without moving it away",
    ), "take the {c} block and turn it left"),
    "push_{c}_block_right": ((
        "push the {c} block to the right",
        "slide the {c} block rightwards",
        "nudge the {c} block to the right",
        "shove the {c} block towards the right",
        "move the {c} block right by pushing it",
        "give the {c} block a push to the right",
        "slide the {c} cube to the right along the table",
        "push the {c} block right across the desk",
        "sweep the {c} block over to the right",
        "press against the {c} block so it slides right",
    ), "push the {c} block over to the right side"),
    "push_{c}_block_left": ((
        "push the {c} block to the left",
        "slide the {c} block leftwards",
        "nudge the {c} block to the left",
        "shove the {c} block towards the left",
        "move the {c} block left by pushing it",
        "give the {c} block a push to the left",
        "slide the {c} cube to the left along the table",
        "push the {c} block left across the desk",
        "sweep the {c} block over to the left",
        "press against the {c} block so it slides left",
    ), "push the {c} block over to the left side"),
    "lift_{c}_block_table": ((
        "lift the {c} block off the table",
        "pick up the {c} block from the table",
        "grab the {c} block on the table and raise it",
        "take the {c} block from the desk surface",
        "raise the {c} block up from the table",
        "grasp the {c} block lying on the table and lift it",
        "pick the {c} block up off the desk",
        "hold the {c} block from the table up in the air",
        "get the {c} block off the tabletop",
        "lift up the {c} cube sitting on the table",
    ), "pick up the {c} block lying on the table"),
    "lift_{c}_block_slider": ((
        "lift the {c} block out of the cabinet",
        "pick up the {c} block from the sliding cabinet",
        "take the {c} block out of the shelf",
        "grab the {c} block inside the cupboard",
        "raise the {c} block from the cabinet shelf",
        "retrieve the {c} block from behind the sliding door",
        "pull the {c} block out of the compartment",
        "get the {c} block out of the slider",
        "lift up the {c} cube in the cabinet",
        "grasp the {c} block on the shelf and lift it",
    ), "take the {c} block from the sliding cabinet"),
    "lift_{c}_block_drawer": ((
        "lift the {c} block out of the drawer",
        "pick up the {c} block from the drawer",
        "take the {c} block out of the drawer",
        "grab the {c} block lying in the drawer",
        "raise the {c} block from inside the drawer",
        "retrieve the {c} block from the drawer",
        "get the {c} block out of the open drawer",
        "lift up the {c} cube in the drawer",
        "grasp the {c} block in the drawer and pull it up",
        "fish the {c} block out of the drawer",
    ), "pick the {c} block up out of the drawer"),
    "move_slider_left": ((
        "move the sliding door to the left",
        "slide the door left",
        "push the cabinet door to the left",
        "shift the slider to the left side",
        "uncover the right side of the cabinet by sliding the door left",
        "move the slider left",
        "slide the cupboard door leftwards",
        "drag the sliding panel to the left",
        "pull the door of the cabinet over to the left",
        "push the slider all the way left",
    ), "slide the cabinet door over to the left"),
    "move_slider_right": ((
        "move the sliding door to the right",
        "slide the door right",
        "push the cabinet door to the right",
        "shift the slider to the right side",
        "uncover the left side of the cabinet by sliding the door right",
        "move the slider right",
        "slide the cupboard door rightwards",
        "drag the sliding panel to the right",
        "pull the door of the cabinet over to the right",
        "push the slider all the way right",
    ), "slide the cabinet door over to the right"),
    "open_drawer": ((
        "open the drawer",
        "pull the drawer open",
        "slide the drawer out",
        "pull out the drawer",
        "open up the drawer under the table",
        "grab the drawer handle and pull",
        "draw the drawer out towards you",
        "get the drawer open",
        "pull the desk drawer outwards",
        "open the drawer beneath the desk",
    ), "grasp the handle and open the drawer"),
    "close_drawer": ((
        "close the drawer",
        "push the drawer shut",
        "slide the drawer back in",
        "push in the drawer",
        "shut the drawer",
        "close the drawer under the table",
        "press the drawer closed",
        "push the drawer all the way in",
        "get the drawer closed",
        "slide the desk drawer shut",
    ), "push on the front of the drawer until it is closed"),
    "place_in_slider": ((
        "put the block in the cabinet",
        "place the block into the sliding cabinet",
        "set the block down on the shelf",
        "store the object in the cabinet",
        "drop the block into the open compartment",
        "put the grasped block in the slider",
        "place the object you are holding in the cupboard",
        "leave the block inside the cabinet",
        "put it away in the cabinet",
        "place the block on the cabinet shelf",
    ), "put the block you hold into the cabinet"),
    "place_in_drawer": ((
        "put the block in the drawer",
        "place the block into the drawer",
        "drop the block in the drawer",
        "store the object in the drawer",
        "set the block down inside the drawer",
        "put the grasped block into the open drawer",
        "place what you are holding in the drawer",
        "leave the block in the drawer",
        "put it away in the drawer",
        "lower the block into the drawer",
    ), "put the block you hold into the drawer"),
    "push_into_drawer": ((
        "push the block into the drawer",
        "sweep the block into the drawer",
        "slide the block off the table into the drawer",
        "shove the block into the open drawer",
        "push the object into the drawer",
        "nudge the block over the edge into the drawer",
        "slide the block into the drawer",
        "push the block from the table down into the drawer",
        "knock the block into the drawer",
        "sweep the object off the desk into the drawer",
    ), "push the block on the table so that it falls into the drawer"),
    "turn_on_lightbulb": ((
        "turn on the light bulb",
        "switch on the lightbulb",
        "flip the switch to turn on the light",
        "light up the bulb",
        "make the bulb glow",
        "push the switch up to turn on the lamp",
        "turn the yellow light on",
        "switch the lamp on",
        "get the light bulb to shine",
        "power on the bulb",
    ), "move the switch so the bulb lights up"),
    "turn_off_lightbulb": ((
        "turn off the light bulb",
        "switch off the lightbulb",
        "flip the switch to turn off the light",
        "put out the bulb",
        "make the bulb go dark",
        "push the switch down to turn off the lamp",
        "turn the yellow light off",
        "switch the lamp off",
        "stop the light bulb from shining",
        "power off the bulb",
    ), "move the switch so the bulb goes dark"),
    "turn_on_led": ((
        "turn on the led",
        "switch on the green light",
        "press the button to turn on the led",
        "light up the led",
        "make the led glow",
        "push the button so the led turns on",
        "turn the green lamp on",
        "activate the led",
        "get the led shining",
        "power on the led light",
    ), "press the button until the green light comes on"),
    "turn_off_led": ((
        "turn off the led",
        "switch off the green light",
        "press the button to turn off the led",
        "put out the led",
        "make the led go dark",
        "push the button so the led turns off",
        "turn the green lamp off",
        "deactivate the led",
        "stop the led from shining",
        "power off the led light",
    ), "press the button until the green light goes out"),
    "stack_block": ((
        "stack the blocks",
        "put the block on top of another block",
        "place the block on the other block",
        "stack the block you hold on another one",
        "build a tower of two blocks",
        "set the block on top of a block",
        "pile the block onto another block",
        "stack one block on top of the other",
        "put the object onto the other block",
        "place it on top of a block",
    ), "stack the grasped block on a block on the table"),
    "unstack_block": ((
        "unstack the blocks",
        "take the block off the top of the other",
        "remove the top block from the stack",
        "lift the upper block off the pile",
        "take the tower apart",
        "take down the stacked block",
        "separate the stacked blocks",
        "get the top block off the other block",
        "move the top block away from the stack",
        "split the stack of blocks",
    ), "take the upper block down from the stack"),
}


def _expand() -> dict[str, tuple[tuple[str, ...], str]]:
    """Fill in the colour of every block template: task name -> (training, evaluation)."""
    out: dict[str, tuple[tuple[str, ...], str]] = {}
    for key, (train, ev) in _TEMPLATES.items():
        for c in COLOURS if "{c}" in key else ("",):
            out[key.format(c=c)] = (tuple(t.format(c=c) for t in train), ev.format(c=c))
    return out


_PHRASINGS = _expand()


def _name(task: str | Task) -> str:
    return get_task(task.name if isinstance(task, Task) else task).name


def train_phrasings(task: str | Task) -> tuple[str, ...]:
    """The training paraphrases of ``task`` (a name or a :class:`Task`)."""
    return _PHRASINGS[_name(task)][0]


def eval_phrasing(task: str | Task) -> str:
    """The single evaluation instruction of ``task``; it never occurs in training."""
    return _PHRASINGS[_name(task)][1]


def sample_phrasing(task: str | Task, rng: np.random.Generator, split: str = "train") -> str:
    """A training paraphrase drawn uniformly with ``rng``, or the evaluation one (``split='eval'``)."""
    if split == "eval":
        return eval_phrasing(task)
    if split != "train":
        raise ValueError(f"split must be 'train' or 'eval', got {split!r}")
    options = train_phrasings(task)
    return options[int(rng.integers(len(options)))]
