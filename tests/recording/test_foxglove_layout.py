"""docs/foxglove-layout.json shows what the recorder writes: every topic and field it names exists in episodes.mcap."""

import json
import re
from pathlib import Path

from pharmapick.recording import TOPIC_SCHEMAS, read_log
from pharmapick.recording.topics import (
    ANNOTATIONS_TOPIC,
    DEPTH_TOPIC,
    GRASP_TOPIC,
    JSON_TOPICS,
    METRICS_TOPIC,
    OUTCOME_TOPIC,
    RANDOMIZATION_TOPIC,
    RGB_TOPIC,
)

ROOT = Path(__file__).resolve().parents[2]

LAYOUT = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
# Foxglove message paths: the topic, then .field or ."quoted field" (topic names have no dots).
_FIELD = re.compile(r'\.(?:"([^"]*)"|([A-Za-z0-9_-]+))')


def _message_path(path: str) -> tuple[str, list[str]]:
    topic, dot, rest = path.partition(".")
    fields = [quoted or plain for quoted, plain in _FIELD.findall(dot + rest)]
    assert "".join(f'."{f}"' if "/" in f else f".{f}" for f in fields) == dot + rest, path  # parsed all of it
    return topic, fields


def _leaves(node) -> list[str]:
    return [node] if isinstance(node, str) else _leaves(node["first"]) + _leaves(node["second"])


def _panels(kind: str) -> dict[str, dict]:
    return {pid: cfg for pid, cfg in LAYOUT["configById"].items() if pid.split("!")[0] == kind}


def _plot_paths() -> list[tuple[str, list[str]]]:
    paths = []
    for cfg in _panels("Plot").values():
        paths += [_message_path(p["value"]) for p in cfg["paths"]]
        paths.append(_message_path(cfg["xAxisPath"]["value"]))
    return paths


def test_the_layout_tree_places_every_configured_panel():
    leaves = _leaves(LAYOUT["layout"])
    assert sorted(leaves) == sorted(LAYOUT["configById"]) and len(set(leaves)) == len(leaves)
    assert {pid.split("!")[0] for pid in leaves} == {"Image", "Plot", "RawMessages"}


def test_every_topic_the_layout_names_is_recorded_and_every_recorded_topic_is_shown():
    images = {cfg["imageMode"]["imageTopic"]: cfg["imageMode"] for cfg in _panels("Image").values()}
    assert set(images) == {RGB_TOPIC, DEPTH_TOPIC}
    assert set(images[RGB_TOPIC]["annotations"]) == {ANNOTATIONS_TOPIC}  # detections, candidates, chosen grasp
    raw = {cfg["topicPath"] for cfg in _panels("RawMessages").values()}
    assert raw == {GRASP_TOPIC, OUTCOME_TOPIC, RANDOMIZATION_TOPIC}
    plotted = {topic for topic, _ in _plot_paths()}
    assert plotted == {METRICS_TOPIC}
    named = set(images) | set(images[RGB_TOPIC]["annotations"]) | raw | plotted
    assert named == set(TOPIC_SCHEMAS)
    assert TOPIC_SCHEMAS[RGB_TOPIC] == "foxglove.CompressedImage" and TOPIC_SCHEMAS[DEPTH_TOPIC] == "foxglove.RawImage"
    assert TOPIC_SCHEMAS[ANNOTATIONS_TOPIC] == "foxglove.ImageAnnotations"


def test_plotted_fields_are_in_the_metrics_schema():
    properties = JSON_TOPICS[METRICS_TOPIC]["properties"]
    fields = [f for _, f in _plot_paths()]
    assert ["step"] in fields  # x-axis = grasp attempts, as every metric in the project
    assert all(f[0] in properties for f in fields)
    assert {f[1] for f in fields if f[0] == "metrics"} == {
        "train/success_rate",
        "eval/success_rate",
        "eval/mispick_rate",
    }


def test_a_real_run_writes_the_plotted_metrics(tiny_run):
    log = read_log(tiny_run / "episodes.mcap")
    assert log.topics == TOPIC_SCHEMAS
    assert [m["step"] for m in log.metrics] == [16, 32]
    for topic, fields in _plot_paths():
        for message in log.metrics:
            value = message
            for f in fields:
                value = value[f]
            assert isinstance(value, int | float), (topic, fields)
    rates = [m["metrics"]["eval/success_rate"] for m in log.metrics]
    assert all(0.0 <= r <= 1.0 for r in rates)
