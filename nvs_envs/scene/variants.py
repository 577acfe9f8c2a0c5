"""The four CALVIN scene layouts (A, B, C, D) as data.

Numbers are CALVIN's world values (already scaled by 0.8); see ``shared/spec/calvin.md``
section 1. Only x positions, the door travel, block sizes and the desk texture differ.
"""

from __future__ import annotations

from dataclasses import dataclass

from nvs_envs.scene.geometry import HAND

BLOCKS: tuple[str, ...] = ("red_block", "blue_block", "pink_block")

#: Full box sizes (x, y, z) in metres.
BLOCK_SIZES: dict[str, tuple[float, float, float]] = {
    "big": (0.08, 0.04, 0.04),
    "middle": (0.056, 0.04, 0.04),
    "small": (0.04, 0.04, 0.04),
}

Box2D = tuple[float, float, float, float]  # x_lo, x_hi, y_lo, y_hi


@dataclass(frozen=True)
class SceneVariant:
    """One scene's layout: joint-origin x positions, door travel, block sizes, textures."""

    name: str
    button_x: float
    switch_x: float
    led_x: float
    slider_x: float
    slider_travel: float
    drawer_x: float
    shelf_x: float
    block_size: tuple[str, str, str]  # red, blue, pink
    texture: str
    desk_rgb: tuple[int, int, int]  # mean colour of CALVIN's desk texture (for reference)
    table: Box2D
    slider_left: Box2D
    slider_right: Box2D

    def block_half_size(self, block: str) -> tuple[float, float, float]:
        """Half sizes of a block in this scene."""
        full = BLOCK_SIZES[self.block_size[BLOCKS.index(block)]]
        return (full[0] / 2, full[1] / 2, full[2] / 2)

    @property
    def spawn_surfaces(self) -> dict[str, Box2D]:
        """Areas where the default reset places blocks (z = 0.46)."""
        return {"table": self.table, "slider_left": self.slider_left, "slider_right": self.slider_right}

    @property
    def table_slots(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The two table positions of the evaluation reset (scene D: x 0.05 and 0.23).

        Other scenes keep D's positions relative to their own table spawn box.
        """
        lo, hi = self.table[0], self.table[1]
        return ((round(lo + 0.143 * (hi - lo), 4), -0.12), (round(lo + 0.657 * (hi - lo), 4), -0.12))

    @property
    def slider_slots(self) -> dict[str, tuple[float, float]]:
        """Block positions in each compartment for the evaluation reset (D: x -0.2409, 0.0703).

        A compartment spans one door travel on each side of the door origin. Other scenes keep
        D's offsets from the compartment centres, scaled by the room the hand has to spare
        (a compartment wider than the hand by less than D's leaves a smaller offset), so that
        a top-down grasp fits in every scene.
        """
        room = (self.slider_travel - HAND.length) / (SCENE_D_TRAVEL - HAND.length)
        half = self.slider_travel / 2
        return {
            "slider_left": (round(self.slider_x - half - 0.0009 * room, 4), 0.0924),
            "slider_right": (round(self.slider_x + half + 0.0303 * room, 4), 0.0924),
        }


SCENE_D_TRAVEL = 0.28
_Y_SPAWN_TABLE = (-0.15, -0.03)
_Y_SPAWN_SLIDER = (0.05, 0.12)

SCENES: dict[str, SceneVariant] = {
    "A": SceneVariant("A", -0.28, 0.30, -0.28, -0.10, 0.28, 0.10, -0.10, ("middle", "big", "small"),
                      "wood_A", (121, 70, 46), (-0.2, 0.35, *_Y_SPAWN_TABLE),
                      (-0.32, -0.16, *_Y_SPAWN_SLIDER), (-0.05, 0.13, *_Y_SPAWN_SLIDER)),
    # B and C: CALVIN's compartment spawn boxes reach our divider (at the door origin) or
    # outer wall (one travel beyond it); they are cut back so a block clears them (4 cm).
    "B": SceneVariant("B", 0.28, -0.32, 0.28, 0.088, 0.304, 0.18, 0.08, ("small", "big", "middle"),
                      "wood_B", (244, 196, 140), (-0.35, 0.15, *_Y_SPAWN_TABLE),
                      (-0.12, 0.048, *_Y_SPAWN_SLIDER), (0.15, 0.33, *_Y_SPAWN_SLIDER)),
    "C": SceneVariant("C", -0.12, -0.32, -0.12, 0.06, 0.24, 0.10, 0.08, ("big", "small", "middle"),
                      "wood_C", (159, 108, 64), (0.0, 0.35, *_Y_SPAWN_TABLE),
                      (-0.12, 0.02, *_Y_SPAWN_SLIDER), (0.15, 0.26, *_Y_SPAWN_SLIDER)),
    "D": SceneVariant("D", -0.12, 0.30, -0.12, -0.10, 0.28, 0.18, -0.10, ("middle", "small", "big"),
                      "wood_D", (157, 117, 78), (0.0, 0.35, *_Y_SPAWN_TABLE),
                      (-0.32, -0.16, *_Y_SPAWN_SLIDER), (-0.05, 0.13, *_Y_SPAWN_SLIDER)),
}


def get_scene(name: str | SceneVariant) -> SceneVariant:
    """The scene variant called ``name`` (one of A, B, C, D, case-insensitive)."""
    if isinstance(name, SceneVariant):
        return name
    key = name.upper() if isinstance(name, str) else name
    if key not in SCENES:
        raise ValueError(f"unknown scene {name!r}; valid scenes: {', '.join(SCENES)}")
    return SCENES[key]
