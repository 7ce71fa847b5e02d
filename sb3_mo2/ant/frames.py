"""Heading-frame observations for the ant walker.

The ant's 27-dim proprioceptive observation (gymnasium-robotics AntMaze ``obs["observation"]``, MuJoCo Ant v5 with
``include_cfrc_ext_in_observation=False``) is laid out as::

    [0]      torso z
    [1:5]    torso orientation quaternion (w, x, y, z), world frame
    [5:13]   8 joint angles
    [13:16]  torso linear velocity, world frame (MuJoCo free joint)
    [16:19]  torso angular velocity, body frame (MuJoCo free joint)
    [19:27]  8 joint velocities

On a flat floor the ant's dynamics do not depend on its yaw, so the walker observes everything in the ant's
heading frame: the yaw is removed from the quaternion, the world-frame linear velocity and the commanded walking
direction are rotated into the heading frame (the angular velocity is already in the body frame). The policy is
then exactly invariant to rotations about the vertical axis, which makes the directional task easier to learn and
means a waypoint controller only has to pass the world-frame direction to the next waypoint.
"""

from __future__ import annotations

import numpy as np
import torch

PROPRIO_DIM = 27
WALKER_OBS_DIM = PROPRIO_DIM + 2

_QUAT = slice(1, 5)
_LIN_VEL = slice(13, 16)


def yaw_from_quat(quat: np.ndarray) -> np.ndarray:
    """Yaw (heading) of the torso: the angle of its body x axis projected onto the world xy plane.

    :param quat: quaternions (w, x, y, z), shape [..., 4]
    :return: yaw angles in radians, shape [...]
    """
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def up_z_from_quat(quat: np.ndarray) -> np.ndarray:
    """World z component of the torso's body z axis (1 upright, 0 on its side, -1 upside down).

    :param quat: quaternions (w, x, y, z), shape [..., 4]
    :return: shape [...]
    """
    x, y = quat[..., 1], quat[..., 2]
    return 1.0 - 2.0 * (x * x + y * y)


def is_flipped(proprio: np.ndarray) -> bool:
    """Whether the ant lies tilted past the horizontal (torso up axis pointing down), from its 27-dim proprioception.

    :param proprio: AntMaze ``obs["observation"]`` (torso orientation quaternion at indices 1-4)
    """
    return bool(up_z_from_quat(np.asarray(proprio)[_QUAT]) < 0.0)


def rotate_xy(vec: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate the first two components of ``vec`` by ``angle`` (counter-clockwise) about the z axis.

    :param vec: shape [..., k] with k >= 2
    :param angle: shape [...] (broadcast against ``vec[..., 0]``)
    :return: a rotated copy, same shape as ``vec``
    """
    c, s = np.cos(angle), np.sin(angle)
    out = np.array(vec, dtype=np.float64, copy=True)
    out[..., 0] = c * vec[..., 0] - s * vec[..., 1]
    out[..., 1] = s * vec[..., 0] + c * vec[..., 1]
    return out


def heading_frame_observation(proprio: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """The walker's observation: heading-frame proprioception and commanded direction.

    :param proprio: the ant's 27-dim proprioceptive observation (see module docstring), shape [..., 27]
    :param direction: commanded walking direction in the world xy plane, shape [..., 2] (normalised here)
    :return: float32 array [..., 29]: canonical proprioception (27) then the unit direction in the heading frame (2)
    """
    proprio = np.asarray(proprio, dtype=np.float64)
    direction = np.asarray(direction, dtype=np.float64)
    if proprio.shape[-1] != PROPRIO_DIM:
        raise ValueError(
            f"proprio must have {PROPRIO_DIM} dims in its last axis (ant obs['observation']), got {proprio.shape}"
        )
    if direction.shape[-1] != 2:
        raise ValueError(f"direction must be an xy vector (last axis 2), got shape {direction.shape}")
    norm = np.linalg.norm(direction, axis=-1, keepdims=True)
    if np.any(norm < 1e-8):
        raise ValueError("direction must be a non-zero xy vector")
    direction = direction / norm

    quat = proprio[..., _QUAT]
    yaw = yaw_from_quat(quat)
    out = proprio.copy()
    # q_canonical = q_z(-yaw) * q, with q_z(-yaw) = (cos(yaw/2), 0, 0, -sin(yaw/2))
    cw, sz = np.cos(0.5 * yaw), -np.sin(0.5 * yaw)
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    canon = np.stack([cw * w - sz * z, cw * x - sz * y, cw * y + sz * x, cw * z + sz * w], axis=-1)
    # fix the quaternion's sign (q and -q are the same rotation) so the observation is continuous
    canon = np.where(canon[..., :1] < 0.0, -canon, canon)
    out[..., _QUAT] = canon
    out[..., _LIN_VEL] = rotate_xy(proprio[..., _LIN_VEL], -yaw)
    local_dir = rotate_xy(direction, -yaw)
    return np.concatenate([out, local_dir], axis=-1).astype(np.float32)


def canonical_proprio_torch(proprio: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`heading_frame_observation`'s canonical proprioception in torch (differentiable, batched), and the yaw.

    :param proprio: ``[..., 27]`` the ant's proprioception
    :return: ``([..., 27]`` yaw-free proprioception, ``[...]`` yaw)
    """
    quat = proprio[..., _QUAT]
    w, x, y, z = quat.unbind(-1)
    yaw = torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    cw, sz = torch.cos(0.5 * yaw), -torch.sin(0.5 * yaw)
    canon = torch.stack([cw * w - sz * z, cw * x - sz * y, cw * y + sz * x, cw * z + sz * w], dim=-1)
    canon = torch.where(canon[..., :1] < 0.0, -canon, canon)
    c, s = torch.cos(yaw), torch.sin(yaw)
    vx, vy, vz = proprio[..., 13], proprio[..., 14], proprio[..., 15]
    velocity = torch.stack([c * vx + s * vy, -s * vx + c * vy, vz], dim=-1)  # rotated by -yaw
    out = torch.cat([proprio[..., :1], canon, proprio[..., 5:13], velocity, proprio[..., 16:]], dim=-1)
    return out, yaw


class HeadingFrame:
    """The ant's heading frame as the options' ``heading_frame`` torso reads it (:mod:`sb3_mo2.common.input_transforms`,
    registered by :func:`sb3_mo2.ant.registration.register_ant`): the ant maze's option state (x, y, then the
    27-dim proprioception) seen without the yaw, and the direction of each option's heading in the ant's frame."""

    #: x, y and the 27-dim proprioception
    state_dim = 2 + PROPRIO_DIM
    #: the yaw-free proprioception
    feature_dim = PROPRIO_DIM
    describe = f"ant states (x, y and the {PROPRIO_DIM}-dim proprioception, {2 + PROPRIO_DIM} dims)"

    @staticmethod
    def torch_features(states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:func:`canonical_proprio_torch` of the proprioception of ``[..., 29]`` option states: features and yaw."""
        return canonical_proprio_torch(states[..., 2:])

    @staticmethod
    def numpy_observation(state: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """:func:`heading_frame_observation` of one ``[29]`` option state's proprioception and a world direction."""
        return heading_frame_observation(state[2:], direction)


#: the transform of the options' ``heading_frame`` torso
HEADING_FRAME = HeadingFrame()
