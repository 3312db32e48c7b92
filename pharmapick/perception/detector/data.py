"""Exact labels of simulator renders for the learned detector, and the data set's file format.

Labels come from the simulator's state: each pack's whole top face projected into the image (:func:`true_boxes`,
the ``Detection`` box convention) and its visible part (the instance segmentation restricted to that projection: side
faces and covered parts are excluded, :func:`visible_top_faces`); :meth:`LabelledFrame.from_observation` labels one
env observation. The renders themselves come from the project's environments: ``python -m pharmapick.detector_data``.

Each scene is written to ``OUT/<scene>.npz`` (:func:`scene_arrays`): ``x`` uint8 [N, 4, 256 / d, 256 / d] (the
network input at ``d`` = ``--input-downsample`` camera pixels per input pixel, 2 by default: 128 x 128, see
:func:`pharmapick.perception.detector.model.net_input`), ``cells`` uint8 [N, 128 / d, 128 / d] (slot + 1 of the
visible top face covering each output cell's centre pixel, cells of 2d camera pixels; 0 none), ``boxes`` float32
[N, M, 5], ``drugs`` int16 [N, M] (-1: no pack), ``visible_px`` int32 [N, M] (visible top-face pixels at camera
resolution) and ``target`` int16 [N] (the requested slot).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from pharmapick.perception.camera import world_to_pixel
from pharmapick.perception.detector.model import INPUT_DOWNSAMPLE, net_input
from pharmapick.perception.detectors import Frame, canonical_box

__all__ = ["LabelledFrame", "scene_arrays", "top_face_corners", "true_boxes", "visible_top_faces"]


def _rotations(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices [N, 3, 3] of quaternions (w, x, y, z) [N, 4]."""
    w, x, y, z = np.moveaxis(np.asarray(quat, np.float64), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def top_face_corners(box_pose: np.ndarray, box_size: np.ndarray, K: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Image corners [N, 4, 2] (u, v) of each box's upward face (the face whose normal is closest to world +z)."""
    pose = np.asarray(box_pose, np.float64).reshape(-1, 7)
    half = np.asarray(box_size, np.float64).reshape(-1, 3) / 2
    R = _rotations(pose[:, 3:7])
    out = np.zeros((len(pose), 4, 2))
    for i in range(len(pose)):
        k = int(np.argmax(np.abs(R[i, 2])))
        a, b = [j for j in range(3) if j != k]
        centre = pose[i, :3] + np.sign(R[i, 2, k]) * R[i, :, k] * half[i, k]
        ea, eb = R[i, :, a] * half[i, a], R[i, :, b] * half[i, b]
        corners = np.stack([centre + ea + eb, centre - ea + eb, centre - ea - eb, centre + ea - eb])
        out[i] = world_to_pixel(corners, K, T)[0]
    return out


def true_boxes(corners: np.ndarray) -> np.ndarray:
    """Canonical rotated boxes [N, 5] (cx, cy, w, h, theta) of top-face corners [N, 4, 2]."""
    boxes = np.zeros((len(corners), 5), np.float32)
    for i, c in enumerate(corners):
        (cx, cy), (w, h), ang = cv2.minAreaRect(c.astype(np.float32))
        boxes[i] = canonical_box(cx, cy, w, h, np.deg2rad(ang))
    return boxes


def visible_top_faces(segmentation: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Slot + 1 where a pack's top face is seen (segmentation inside its projected top face), 0 elsewhere."""
    seg = np.asarray(segmentation).reshape(np.shape(segmentation)[:2])
    out = np.zeros(seg.shape, np.uint8)
    for i, c in enumerate(corners):
        face = np.zeros(seg.shape, np.uint8)
        cv2.fillPoly(face, [np.rint(c * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
        out[(seg == i + 1) & face.astype(bool)] = i + 1
    return out


@dataclass
class LabelledFrame:
    """One render with its exact labels (camera resolution)."""

    frame: Frame
    boxes: np.ndarray  # float32 [N, 5], whole top faces
    drugs: np.ndarray  # int [N]
    visible: np.ndarray  # uint8 [H, W], slot + 1 of the visible top face
    visible_px: np.ndarray  # int [N]
    target: int

    @classmethod
    def from_observation(cls, obs: Mapping[str, np.ndarray]) -> LabelledFrame:
        """One env observation (numpy arrays: the frame, ``box_pose``, ``box_size``, ``box_drug``, ``target_slot``)
        with its labels, projected through the frame's camera."""
        frame = Frame.from_mapping(obs)
        corners = top_face_corners(obs["box_pose"], obs["box_size"], frame.K, frame.T_world_cam)
        visible = visible_top_faces(frame.segmentation, corners)
        n = len(corners)
        return cls(
            frame=frame,
            boxes=true_boxes(corners),
            drugs=np.asarray(obs["box_drug"], np.int64),
            visible=visible,
            visible_px=np.bincount(visible.ravel(), minlength=n + 1)[1 : n + 1],
            target=int(np.ravel(obs["target_slot"])[0]),
        )


def scene_arrays(
    frames: Iterable[LabelledFrame], count: int, packs: int, input_downsample: int = INPUT_DOWNSAMPLE, side: int = 256
) -> dict[str, np.ndarray]:
    """The arrays of ``OUT/<scene>.npz`` (module doc) for ``count`` labelled ``side`` x ``side`` frames of at most
    ``packs`` packs, the network input at 1/``input_downsample`` of the camera's resolution."""
    ds = int(input_downsample)
    stride = 2 * ds  # camera pixels per output cell
    x = np.zeros((count, 4, side // ds, side // ds), np.uint8)
    cells = np.zeros((count, side // stride, side // stride), np.uint8)
    boxes = np.zeros((count, packs, 5), np.float32)
    drugs = np.full((count, packs), -1, np.int16)
    vis = np.zeros((count, packs), np.int32)
    target = np.zeros(count, np.int16)
    for i, lf in enumerate(frames):
        f = lf.frame
        x[i] = net_input(f.rgb, f.depth, f.table_depth(), ds)
        half = stride // 2
        cells[i] = lf.visible[half::stride, half::stride]
        n = len(lf.boxes)
        boxes[i, :n], drugs[i, :n], vis[i, :n], target[i] = lf.boxes, lf.drugs, lf.visible_px, lf.target
    return {"x": x, "cells": cells, "boxes": boxes, "drugs": drugs, "visible_px": vis, "target": target}
