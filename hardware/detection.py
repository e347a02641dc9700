"""What a camera reports per frame, and whose robot a sighting is (depthai-free: the fake camera uses it too).

The robots' LEDs are all red, so the camera cannot tell robots apart. The rule
(``camera.identity: sole_peer``): a sighting is the only possible peer's, i.e.
the one other robot ``protocol.swarm_ids`` lists, or else the one peer whose
pose has been heard; with more candidates it is unidentified (``robot_id``
None, which the frame estimation drops and counts). LED colour codes per robot
would lift this limit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from common.types import Sighting


@dataclass(frozen=True, slots=True)
class Detection:
    """One frame's result: red pixels in the window, whether that is a robot, and where it is when depth says so.

    ``sighting`` is None without a robot or without usable depth; its ``robot_id`` is None until ``identify``.
    """

    stamp: float
    red_pixels: int
    robot_seen: bool
    sighting: Sighting | None = None


def sole_peer(own_id: int, swarm_ids: Sequence[int] | None, heard: Sequence[int]) -> int | None:
    """The one robot a sighting can be: the only other listed robot, else the only peer heard; None if several."""
    listed = sorted(set(swarm_ids or ()) - {own_id})
    if len(listed) == 1:
        return listed[0]
    others = sorted(set(heard) - {own_id})
    if len(others) == 1 and (not listed or others[0] in listed):
        return others[0]
    return None
