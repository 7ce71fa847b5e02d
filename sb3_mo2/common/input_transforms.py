"""The registry of frame transforms: how a pi^L torso that sees the state in a body's own frame reads its inputs.

A frame torso of the options (``low_level_torso="heading_frame"``, :class:`sb3_mo2.options.networks.LowLevelNetwork`)
feeds one network, shared by the options, the state seen from the body's own frame, with option k's compass heading
given as a direction in that frame. What the frame is belongs to the domain: the ant maze's (the ant's proprioception
with its yaw removed, :mod:`sb3_mo2.ant.frames`) is registered from :mod:`sb3_mo2.ant` under the torso's name.

A transform is named by an entry point string (``"module:attribute"``,
:class:`~sb3_mo2.common.entry_points.EntryPointRegistry`), so that neither this registry nor the options import a
domain package; the entry point is loaded on first use. On the ground floor of the package (no torch, no numpy here),
so that any layer may register one. A transform provides:

- ``state_dim``: the state it reads (the options' state dimension);
- ``feature_dim``: the frame features it gives (the torso's first layer then reads them and a 2-dim direction);
- ``describe``: a phrase naming that state, for error messages;
- ``torch_features(states)``: ``[..., state_dim]`` states -> ``([..., feature_dim]`` frame features, ``[...]`` the
  body's heading angle in the world frame) in torch (differentiable, batched);
- ``numpy_observation(state, direction)``: one ``[state_dim]`` state and a world-frame xy direction -> float32
  ``[feature_dim + 2]``: its frame features and the direction in the body's frame (the torch function's features and
  ``rotate(direction, -heading)``).
"""

from __future__ import annotations

from typing import Any

from sb3_mo2.common.entry_points import EntryPointRegistry

__all__ = ["FRAME_TRANSFORMS", "frame_transform", "frame_transform_names", "register_frame_transform"]

#: torso name -> frame transform
FRAME_TRANSFORMS = EntryPointRegistry("frame transform")


def register_frame_transform(name: str, transform: Any) -> None:
    """Add (or replace) a frame transform.

    :param name: the torso name that uses it (e.g. ``"heading_frame"``)
    :param transform: an entry point ``"module:attribute"`` (loaded on first use), or the transform object
    :raises ValueError: an entry point string without ``module:attribute``
    """
    FRAME_TRANSFORMS.register(name, transform)


def frame_transform_names() -> tuple[str, ...]:
    """The names of the registered frame transforms."""
    return FRAME_TRANSFORMS.names()


def frame_transform(name: str) -> Any:
    """The frame transform registered under ``name`` (its module is imported on the first call).

    :param name: a registered name
    :raises ValueError: no transform has that name (the message lists them)
    """
    return FRAME_TRANSFORMS.get(name)
