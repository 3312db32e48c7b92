"""Perception: camera geometry, drug detectors, boundary candidate regions, action mapping and grasp metrics.

Modules: ``camera``, ``depth`` (table plane), ``detectors`` (the Frame/Detection interface, oracle and depth
detectors), ``detector/`` (the learned detector: model, training data, training, its accuracy metrics, weights),
``regions`` (candidate grasp regions on a detection's boundary), ``selection`` (acting on a chosen candidate),
``action_mapping``, ``grasp_metrics`` (Cornell and suction-point accuracy), ``transforms`` (TorchRL), ``synthetic``.

The numpy/OpenCV functions import eagerly; the TorchRL transforms and candidate selection import on first use.
"""

from pharmapick.perception.action_mapping import (
    ActionMappingConfig,
    GraspPose,
    action_to_grasp,
    action_to_pixel,
    grasp_to_action,
    pixel_to_action,
)
from pharmapick.perception.camera import (
    TopDownCamera,
    image_angle_to_world_yaw,
    pixel_to_world,
    table_depth_map,
    world_to_pixel,
    world_yaw_to_image_angle,
)
from pharmapick.perception.detectors import (
    ORACLE_EXACT,
    DepthDetector,
    Detection,
    DrugDescriptor,
    Frame,
    OracleDetector,
    OracleErrorModel,
)
from pharmapick.perception.grasp_metrics import cornell_success, rect_iou, suction_point_success
from pharmapick.perception.regions import Candidates, extract_candidates

_LAZY = {
    "CandidateRegions": "pharmapick.perception.transforms",
    "GraspActionMapping": "pharmapick.perception.transforms",
    "PerceptionStatus": "pharmapick.perception.transforms",
    "apply_selection": "pharmapick.perception.selection",
}

__all__ = [
    "ORACLE_EXACT",
    "ActionMappingConfig",
    "Candidates",
    "DepthDetector",
    "Detection",
    "DrugDescriptor",
    "Frame",
    "GraspPose",
    "OracleDetector",
    "OracleErrorModel",
    "TopDownCamera",
    "action_to_grasp",
    "action_to_pixel",
    "cornell_success",
    "extract_candidates",
    "grasp_to_action",
    "image_angle_to_world_yaw",
    "pixel_to_action",
    "pixel_to_world",
    "rect_iou",
    "suction_point_success",
    "table_depth_map",
    "world_to_pixel",
    "world_yaw_to_image_angle",
    *_LAZY,
]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pharmapick.perception' has no attribute {name!r}")
