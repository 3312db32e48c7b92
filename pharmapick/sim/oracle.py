"""Scripted (oracle) grasps from the simulator's ground truth: the centre of a box's top face."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def top_face_grasp(env, slot: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pose (x, y, z, yaw) at the centre of the slot's top face, its rotation matrix, its full size).

    `slot` defaults to the requested drug's slot. The top face is whichever face points up most.
    """
    st = env.box_state()
    i = st["target_slot"] if slot is None else slot
    p, size = st["pose"][i], st["size"][i]
    R = Rotation.from_quat([p[4], p[5], p[6], p[3]]).as_matrix()
    up_axis = int(np.argmax(np.abs(R[2])))
    sign = np.sign(R[2, up_axis])
    top = p[:3] + R[:, up_axis] * sign * size[up_axis] / 2
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return np.array([top[0], top[1], top[2], yaw]), R, size
