"""Colours and sizes of the view, shared by the Rerun view and the Foxglove channels."""

from __future__ import annotations

from swarm_runtime.view.scene import Match

RGB = tuple[int, int, int]

TRUTH_RGB: RGB = (255, 140, 0)  # the true drones (the screenshot test looks for this colour)
MATCH_RGB: dict[Match, RGB] = {
    Match.UNMATCHED: (150, 150, 150),
    Match.CORRECT: (40, 200, 80),
    Match.WRONG: (235, 40, 40),
}
TREE_RGB: RGB = (60, 120, 55)
RANGE_RGBA = (90, 160, 255, 70)
DRONE_RADIUS_M = 0.25
HEADING_M = 1.0  # [m] length of the heading arrows
MAX_SIGMA_DRAWN_M = 2.0  # [m] larger 1-sigma spheres are drawn at this radius
# observer colours (Tableau 10 without its orange, which is the truth's)
PALETTE: tuple[RGB, ...] = (
    (31, 119, 180),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)


def observer_rgb(drone: int) -> RGB:
    """The colour of observer ``drone``'s estimates and plots."""
    return PALETTE[drone % len(PALETTE)]
