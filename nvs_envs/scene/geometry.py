"""The desk's and the hand's dimensions, declared once for the builder, the task model, the
reset sampler and the experts.

:data:`DESK` holds the static desk that all four scenes share (what differs per scene is in
:class:`~nvs_envs.scene.variants.SceneVariant`) and the few sizes of ``nvs_envs/assets/desk.xml``'s
movable parts that other modules reason about (``tests/test_geometry.py`` checks those against
the compiled model). :data:`HAND` is the Panda hand in the TCP frame as the experts see it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Box = tuple[tuple[float, float, float], tuple[float, float, float]]  # lo, hi corners


@dataclass(frozen=True)
class DeskGeometry:
    """The static desk (m, world frame): work surface, compartments, cabinet, drawer tray."""

    table_z: float = 0.44  # the work surface's top, level with the compartments' floor
    table_bottom_z: float = 0.40  # the work surface's underside
    table_front_y: float = -0.18  # the work surface's front edge (the drawer opens out below it)
    table_half_x: float = 0.44  # the work surface's side edges lie at x = -+ this
    shelf_front_y: float = 0.02  # the work surface's back edge, where the compartments' floor begins
    compartment_back_wall_y: float = 0.16  # the compartments' back wall's front face
    cabinet_back_y: float = 0.18  # the cabinet's back face
    top_plate_front_y: float = 0.15  # the top plate is shallow over the compartments: a hand reaches in from above
    cabinet_top: tuple[float, float] = (0.612, 0.628)  # the top plate's underside and top
    divider_half: float = 0.005  # half the wall between the two compartments
    # parts of nvs_envs/assets/desk.xml
    drawer_floor_z: float = 0.28  # top of the tray's bottom: a block centre between it and the work surface is inside
    drawer_half_width: float = 0.22  # the tray spans drawer_x -+ this
    drawer_inner_from_handle: float = 0.05  # from the drawer handle's centre back to the front wall's inner face
    door_y: tuple[float, float] = (0.002, 0.018)  # the sliding door's faces
    door_handle_half_width: float = 0.008  # the door handle's bar, half its width along x
    button_radius: float = 0.032  # the button's cap

    @property
    def compartment_y(self) -> tuple[float, float]:
        """The compartments' depth: from the work surface's back edge to the back wall."""
        return (self.shelf_front_y, self.compartment_back_wall_y)


@dataclass(frozen=True)
class HandGeometry:
    """The Panda hand as boxes in the TCP frame (closing along y, fingers toward -z) and the
    clearances the experts and the scene layouts keep from it."""

    body_half_length: float = 0.104  # the hand body, half its extent along the closing axis
    body_half_width: float = 0.032  # ... across it
    body_z: tuple[float, float] = (-0.166, -0.074)  # ... and its span along the fingers (above the TCP)
    wrist: Box = ((-0.044, -0.054, -0.195), (0.044, 0.088, -0.14))  # the wrist (link 7) above the body
    closed_tips: Box = ((-0.017, -0.016, -0.012), (0.017, 0.016, 0.013))  # the closed fingertips
    closed_fingers: Box = ((-0.019, -0.021, -0.044), (0.019, 0.021, -0.012))  # ... and the fingers above them
    finger_span: float = 0.048  # from the grasp point to each open finger
    finger_radius: float = 0.015
    finger_half_thickness: float = 0.011  # an open finger, half its extent along the closing axis
    finger_gap: float = 0.037  # from the middle of the open hand to a finger's inner face, less a little clearance
    reach_clearance: float = 0.001  # kept beyond the body along the closing axis when judging what it strikes
    width_clearance: float = 0.003  # ... and across it
    length_clearance: float = 0.012  # added to the body's length where a compartment must hold the hand
    fit_margin: float = 0.005  # kept between a hand grasping in a compartment and its walls

    @property
    def finger_half_width(self) -> float:
        """The closed fingertips, half their extent across the closing axis."""
        return self.closed_tips[1][0]

    @property
    def half_length(self) -> float:
        """The hand along its closing axis, with its clearance."""
        return self.body_half_length + self.reach_clearance

    @property
    def half_width(self) -> float:
        """The hand across its closing axis, with its clearance."""
        return self.body_half_width + self.width_clearance

    @property
    def length(self) -> float:
        """The hand's full length with a little clearance (what a compartment has to hold)."""
        return 2 * self.body_half_length + self.length_clearance

    @property
    def fit(self) -> float:
        """The compartment width a hand closing along x needs."""
        return self.length + self.fit_margin

    @property
    def body(self) -> tuple[np.ndarray, np.ndarray]:
        """The hand body's box (lo, hi corners)."""
        lo = np.array([-self.body_half_width, -self.body_half_length, self.body_z[0]])
        hi = np.array([self.body_half_width, self.body_half_length, self.body_z[1]])
        return lo, hi


DESK = DeskGeometry()
HAND = HandGeometry()
