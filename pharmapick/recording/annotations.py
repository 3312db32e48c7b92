"""Detections, candidate regions and the chosen grasp as ``foxglove.ImageAnnotations``.

Boxes are ``(cx, cy, w, h, theta)`` in image pixels (x right, y down), theta in radians with OpenCV's
``boxPoints`` orientation. Every annotation carries a ``kind`` metadata entry (``detection``, ``candidate``,
``chosen``, ``label``) so readers can tell them apart without relying on colours.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.CircleAnnotation_pb2 import CircleAnnotation
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.TextAnnotation_pb2 import TextAnnotation
from google.protobuf.timestamp_pb2 import Timestamp

#: RGBA colours (0..1) per annotation kind; replay draws frames with the same colours.
COLORS: dict[str, tuple[float, float, float, float]] = {
    "detection": (0.1, 0.9, 0.2, 1.0),
    "candidate": (1.0, 0.85, 0.1, 0.8),
    "chosen": (1.0, 0.1, 0.1, 1.0),
    "label": (1.0, 1.0, 1.0, 1.0),
}
_LABEL_BACKGROUND = Color(r=0.0, g=0.0, b=0.0, a=0.6)


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """Corners [N, 4, 2] of rotated boxes [N, 5], in the order ``cv2.boxPoints`` returns them."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    cx, cy, w, h, theta = boxes.T
    b = np.cos(theta) * 0.5
    a = np.sin(theta) * 0.5
    p0 = np.stack([cx - a * h - b * w, cy + b * h - a * w], axis=-1)
    p1 = np.stack([cx + a * h - b * w, cy - b * h - a * w], axis=-1)
    centre = np.stack([cx, cy], axis=-1)
    return np.stack([p0, p1, 2 * centre - p0, 2 * centre - p1], axis=1)


def _color(kind: str) -> Color:
    r, g, b, a = COLORS[kind]
    return Color(r=r, g=g, b=b, a=a)


def _polygon(corners: np.ndarray, kind: str, stamp: Timestamp, meta: dict[str, str]) -> PointsAnnotation:
    return PointsAnnotation(
        timestamp=stamp,
        type=PointsAnnotation.LINE_LOOP,
        points=[Point2(x=x, y=y) for x, y in corners.tolist()],
        outline_color=_color(kind),
        thickness=2.0,
        metadata=[KeyValuePair(key=k, value=v) for k, v in {"kind": kind, **meta}.items()],
    )


def build_annotations(
    stamp: Timestamp,
    detections: Sequence[Mapping[str, Any]],
    candidates: np.ndarray | None,
    chosen: int,
    episode: int,
) -> ImageAnnotations:
    """One ``ImageAnnotations`` message: detection boxes with labels, candidates, the chosen grasp."""
    msg = ImageAnnotations(metadata=[KeyValuePair(key="episode", value=str(episode))])
    if detections:
        det_boxes = np.array([[d["cx"], d["cy"], d["w"], d["h"], d.get("theta", 0.0)] for d in detections])
        for i, (det, corners) in enumerate(zip(detections, box_corners(det_boxes), strict=True)):
            drug = str(det.get("drug", ""))
            conf = det.get("confidence")
            identity = det.get("identity")  # how the cell knows what the pack is: code, appearance, detector, none
            meta = {"index": str(i), "drug": drug}
            label = drug
            if identity is not None:
                meta["identity"] = str(identity)
                if identity in ("code", "appearance"):
                    label = f"{drug} ({identity})"
            if conf is not None:
                meta["confidence"] = f"{float(conf):.4f}"
                label = f"{label} {float(conf):.2f}".strip()
            msg.points.append(_polygon(corners, "detection", stamp, meta))
            top = corners[np.argmin(corners[:, 1])]
            msg.texts.append(
                TextAnnotation(
                    timestamp=stamp,
                    position=Point2(x=float(top[0]), y=float(top[1]) - 4.0),
                    text=label,
                    font_size=12.0,
                    text_color=_color("label"),
                    background_color=_LABEL_BACKGROUND,
                    metadata=[KeyValuePair(key="kind", value="label")],
                )
            )
    if candidates is not None and len(candidates):
        cand = np.asarray(candidates, dtype=np.float64).reshape(-1, 5)
        # Padding rows (non-finite or empty boxes) are dropped; all candidates go into one LINE_LIST
        # annotation, because one protobuf polygon per candidate costs ~30 us each.
        valid = np.isfinite(cand).all(axis=1) & (cand[:, 2] > 0) & (cand[:, 3] > 0)
        corners = box_corners(cand[valid])
        segments = np.stack([corners, np.roll(corners, -1, axis=1)], axis=2).reshape(-1, 2).tolist()
        msg.points.append(
            PointsAnnotation(
                timestamp=stamp,
                type=PointsAnnotation.LINE_LIST,
                points=[Point2(x=x, y=y) for x, y in segments],
                outline_color=_color("candidate"),
                thickness=1.0,
                metadata=[
                    KeyValuePair(key="kind", value="candidate"),
                    KeyValuePair(key="count", value=str(len(corners))),
                ],
            )
        )
        if 0 <= chosen < len(cand) and valid[chosen]:
            msg.points.append(_polygon(box_corners(cand[chosen])[0], "chosen", stamp, {"index": str(chosen)}))
            msg.circles.append(
                CircleAnnotation(
                    timestamp=stamp,
                    position=Point2(x=float(cand[chosen, 0]), y=float(cand[chosen, 1])),
                    diameter=8.0,
                    thickness=2.0,
                    fill_color=_color("chosen"),
                    outline_color=_color("chosen"),
                    metadata=[
                        KeyValuePair(key="kind", value="chosen"),
                        KeyValuePair(key="index", value=str(chosen)),
                    ],
                )
            )
    return msg
