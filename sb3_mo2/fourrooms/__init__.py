"""The four-rooms gridworld (Sutton, Precup & Singh 1999) on minigrid, its shortest-path data and its doorway metrics:
the textbook domain of bottleneck options."""

from __future__ import annotations

from sb3_mo2.fourrooms.layout import DOORWAYS, FOUR_ROOMS, FourRoomsGeometry, room_of

__all__ = ["DOORWAYS", "FOUR_ROOMS", "FourRoomsGeometry", "room_of"]
