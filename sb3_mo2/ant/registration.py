"""What the ant registers with the rest of the package, by entry point (no torch is imported here); ``import sb3_mo2``
runs :func:`register_ant`:

- the heading frame of the options' ``heading_frame`` torso (:class:`sb3_mo2.ant.frames.HeadingFrame`), into the frame
  transforms of :mod:`sb3_mo2.common.input_transforms`;
- the ant walker that the scripted corridor options of the ant maze drive
  (:class:`sb3_mo2.ant.controller.AntCorridorWalker`), into the walkers of :mod:`sb3_mo2.common.walkers`.
"""

from __future__ import annotations

from sb3_mo2.common.input_transforms import register_frame_transform
from sb3_mo2.common.walkers import register_walker

__all__ = ["register_ant"]


def register_ant() -> None:
    """Register the ant's heading frame (torso ``heading_frame``) and its walker (state layout ``ant``); idempotent."""
    register_frame_transform("heading_frame", "sb3_mo2.ant.frames:HEADING_FRAME")
    register_walker("ant", "sb3_mo2.ant.controller:ANT_CORRIDOR_WALKER")
