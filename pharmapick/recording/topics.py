"""Topic names, schema names and JSON schemas of the pharmapick episode log (``episodes.mcap``).

Images and annotations use Foxglove's protobuf schemas so any Foxglove-compatible viewer shows them without
plugins; the grasp, the outcome and the training metrics are JSON messages described by a JSON schema
(schema encoding ``jsonschema``), which Foxglove shows in its raw-message and plot panels.
"""

from __future__ import annotations

import json
from typing import Any

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

RGB_TOPIC = "/camera/rgb"
DEPTH_TOPIC = "/camera/depth"
ANNOTATIONS_TOPIC = "/perception/annotations"
GRASP_TOPIC = "/grasp"
OUTCOME_TOPIC = "/outcome"
METRICS_TOPIC = "/train/metrics"
RANDOMIZATION_TOPIC = "/sim/randomization"

#: Name of the MCAP metadata record that holds the resolved config, package versions and seed.
METADATA_NAME = "pharmapick"
#: Version of the layout below; bump it when a topic or a field changes meaning.
LOG_FORMAT_VERSION = "1"
#: ``frame_id`` of both camera images (the annotations are drawn in this image's pixel coordinates).
CAMERA_FRAME = "camera"

#: Protobuf message classes per topic; the schema name is the class's full name (``foxglove.RawImage``...).
PROTOBUF_TOPICS: dict[str, Any] = {
    RGB_TOPIC: CompressedImage,
    DEPTH_TOPIC: RawImage,
    ANNOTATIONS_TOPIC: ImageAnnotations,
}

_NUMBER = {"type": "number"}
_EPISODE_FIELDS: dict[str, Any] = {
    "episode": {"type": "integer", "description": "episode index as counted by the caller"},
    "step": {"type": "integer", "description": "grasp attempts so far (environment steps), the x-axis"},
    "phase": {"type": "string", "enum": ["train", "eval"]},
}

GRASP_SCHEMA: dict[str, Any] = {
    "title": "pharmapick.Grasp",
    "description": "The grasp the policy chose for one attempt.",
    "type": "object",
    "properties": {
        **_EPISODE_FIELDS,
        "action": {"type": "array", "items": _NUMBER, "description": "raw policy action"},
        "pose": {"type": "array", "items": _NUMBER, "description": "suction pose the action maps to"},
        "candidate_index": {"type": "integer", "description": "chosen candidate region (-1: none)"},
        "q_value": {"type": ["number", "null"], "description": "critic value of the chosen action"},
        "camera": {
            "type": "object",
            "description": "the camera as the policy knew it: K (3x3), T_world_cam (4x4), table_height (m)",
        },
    },
    "required": ["episode", "step", "phase"],
}

OUTCOME_SCHEMA: dict[str, Any] = {
    "title": "pharmapick.Outcome",
    "description": "What happened when the grasp was executed.",
    "type": "object",
    "properties": {
        **_EPISODE_FIELDS,
        "reward": _NUMBER,
        "success": {"type": "boolean"},
        "mispick": {"type": "boolean", "description": "a drug other than the requested one was lifted"},
        "force": {"type": ["number", "null"], "description": "suction normal force after the lift, N"},
        "held_mass_g": {"type": ["number", "null"], "description": "mass the interlock weighed, g (0: not run)"},
        "motion_s": {
            "type": ["number", "null"],
            "description": "the simulated robot's motion for the attempt, s (descent, seal, lift, hold, weighing, put "
            "back; the carriage's travel to and from the pose is not simulated; 0: no motion)",
        },
        "interlock": {
            "type": "string",
            "description": "the interlock's verdict: passed, weight_mismatch, code_mismatch, no_read ('': not run)",
        },
        "lift_height": {"type": ["number", "null"], "description": "height the box was lifted, m"},
        "reason": {
            "type": "string",
            "description": "why the attempt succeeded or failed (wrong_drug: a wrong pack dispensed; mispick_caught: "
            "lifted, caught by the interlock and put back)",
        },
        "drug": {"type": "string", "description": "requested drug"},
        "scene": {"type": "string"},
        "request": {
            "type": "integer",
            "description": "the request's index in its work order (0: the scene was set up for it; env.order_size)",
        },
        "packs_left": {"type": "integer", "description": "packs in the scene when the request's picture was taken"},
        "motion": {
            "type": "integer",
            "description": "the attempt's index among its request's (a request not served is tried again)",
        },
        "faults": {
            "type": "array",
            "items": {"type": "string"},
            "description": "faults the cell noticed in this attempt (pharmapick.sim.faults; absent: none)",
        },
        "faults_injected": {
            "type": "array",
            "items": {"type": "string"},
            "description": "faults that bit in this attempt, the simulator's ground truth (absent: none)",
        },
    },
    "required": ["episode", "step", "phase", "success"],
}

RANDOMIZATION_SCHEMA: dict[str, Any] = {
    "title": "pharmapick.Randomization",
    "description": "The domain-randomization draws of one attempt (pharmapick.sim.randomization.DRAW_FIELDS; the clean "
    "cell's neutral values under randomization=none).",
    "type": "object",
    "properties": {
        **_EPISODE_FIELDS,
        "values": {"type": "object", "additionalProperties": _NUMBER},
    },
    "required": ["episode", "step", "phase", "values"],
}

METRICS_SCHEMA: dict[str, Any] = {
    "title": "pharmapick.TrainMetrics",
    "description": "Scalar training/evaluation metrics (train/..., eval/..., time/...) at one step.",
    "type": "object",
    "properties": {
        "step": {"type": "integer"},
        "metrics": {"type": "object", "additionalProperties": {"type": ["number", "null"]}},
    },
    "required": ["step", "metrics"],
}

#: JSON topics and their (schema name, schema) pairs.
JSON_TOPICS: dict[str, dict[str, Any]] = {
    GRASP_TOPIC: GRASP_SCHEMA,
    OUTCOME_TOPIC: OUTCOME_SCHEMA,
    METRICS_TOPIC: METRICS_SCHEMA,
    RANDOMIZATION_TOPIC: RANDOMIZATION_SCHEMA,
}

#: Every topic and the schema name a viewer sees for it.
TOPIC_SCHEMAS: dict[str, str] = {
    **{topic: cls.DESCRIPTOR.full_name for topic, cls in PROTOBUF_TOPICS.items()},
    **{topic: schema["title"] for topic, schema in JSON_TOPICS.items()},
}


def schema_bytes(schema: dict[str, Any]) -> bytes:
    """The JSON schema as the UTF-8 bytes stored in the MCAP schema record."""
    return json.dumps(schema, separators=(",", ":")).encode()
