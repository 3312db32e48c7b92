"""EpisodeRecorder writes real MCAP on Foxglove schemas; the reader survives killed runs, rejects non-MCAP."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from pharmapick.recording import (
    TOPIC_SCHEMAS,
    EpisodeRecorder,
    McapReadError,
    next_free_path,
    read_episodes,
    read_log,
    run_metadata,
)
from pharmapick.recording.annotations import box_corners
from pharmapick.recording.synthetic import synthetic_episode

EXPECTED_SCHEMAS = {
    "/camera/rgb": ("foxglove.CompressedImage", "protobuf", "protobuf"),
    "/camera/depth": ("foxglove.RawImage", "protobuf", "protobuf"),
    "/perception/annotations": ("foxglove.ImageAnnotations", "protobuf", "protobuf"),
    "/grasp": ("pharmapick.Grasp", "jsonschema", "json"),
    "/outcome": ("pharmapick.Outcome", "jsonschema", "json"),
    "/train/metrics": ("pharmapick.TrainMetrics", "jsonschema", "json"),
    "/sim/randomization": ("pharmapick.Randomization", "jsonschema", "json"),
}


def write_log(path: Path, n: int, *, size: int = 64, metrics_every: int = 5, **kwargs) -> list[dict]:
    """Record n synthetic episodes; returns the keyword arguments of every record_episode call."""
    rng = np.random.default_rng(1)
    episodes = [synthetic_episode(i, rng, size=size, n_candidates=8) for i in range(n)]
    kwargs.setdefault("metadata", {"seed": 7, "config": "algo: self_ddpg\nseed: 7\n"})
    with EpisodeRecorder(path, **kwargs) as rec:
        for i, ep in enumerate(episodes):
            rec.record_episode(**ep)
            if i % metrics_every == 0:
                rec.record_metrics(ep["step"], {"train/actor_loss": 0.5 / (i + 1), "train/sigma": 0.1})
    return episodes


def test_topics_schemas_and_counts_as_standard_tools_see_them(tmp_path: Path) -> None:
    path = tmp_path / "episodes.mcap"
    written = write_log(path, 12)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        seen = {
            ch.topic: (
                summary.schemas[ch.schema_id].name,
                summary.schemas[ch.schema_id].encoding,
                ch.message_encoding,
            )
            for ch in summary.channels.values()
        }
        assert seen == EXPECTED_SCHEMAS
        counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        assert counts["/outcome"] == counts["/camera/rgb"] == counts["/grasp"] == len(written) == 12
        assert counts["/train/metrics"] == 3
        # protobuf messages decode with mcap-protobuf-support's own decoder
        _, _, _, depth = next(reader.iter_decoded_messages(topics=["/camera/depth"]))
        assert (depth.encoding, depth.width, depth.height, depth.step) == ("32FC1", 64, 64, 256)
    assert {t: s for t, (s, _, _) in EXPECTED_SCHEMAS.items()} == TOPIC_SCHEMAS


def test_round_trip_of_images_grasp_outcome_metrics_and_metadata(tmp_path: Path) -> None:
    path = tmp_path / "episodes.mcap"
    written = write_log(path, 6)
    log = read_log(path, images=True)
    assert log.topics == TOPIC_SCHEMAS and not log.truncated
    assert [ep.episode for ep in log.episodes] == list(range(6))
    for ep, src in zip(log.episodes, written, strict=True):
        assert ep.outcome["success"] == src["outcome"]["success"] and ep.outcome["drug"] == src["outcome"]["drug"]
        assert ep.grasp["candidate_index"] == src["chosen"] and ep.phase == src["phase"]
        np.testing.assert_array_equal(ep.depth, src["depth"])
        assert np.abs(ep.rgb().astype(int) - src["rgb"]).mean() < 4  # JPEG quality 90
        kinds = [kv.value for p in ep.annotations.points for kv in p.metadata if kv.key == "kind"]
        assert kinds.count("detection") == 3 and kinds.count("candidate") == 1 and kinds.count("chosen") == 1
        assert len(ep.annotations.texts) == 3 and len(ep.annotations.circles) == 1
    assert log.metrics[0] == {"step": 1, "metrics": {"train/actor_loss": 0.5, "train/sigma": 0.1}}
    meta = run_metadata(log)
    assert meta["seed"] == 7 and meta["config"].startswith("algo: self_ddpg") and "mcap" in meta["versions"]
    assert all(isinstance(v, str) for v in log.metadata["pharmapick"].values())


@pytest.mark.parametrize(
    ("mode", "every", "expected"), [("every_n", 3, [0, 3, 6, 9]), ("every_n", 4, [0, 4, 8, 9]), ("eval_only", 1, [9])]
)
def test_every_n_and_eval_only(tmp_path: Path, mode: str, every: int, expected: list[int]) -> None:
    path = tmp_path / "episodes.mcap"
    write_log(path, 12, mode=mode, every=every)  # synthetic episodes 9, 19, ... are evaluation episodes
    log = read_log(path)
    assert [ep.episode for ep in log.episodes] == expected
    assert log.message_counts["/outcome"] == log.message_counts["/camera/rgb"] == len(expected)
    assert run_metadata(log)["recording_mode"] == mode


def test_bad_options_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not one of all, every_n, eval_only"):
        EpisodeRecorder(tmp_path / "a.mcap", mode="sometimes")
    with pytest.raises(ValueError, match="needs mode='every_n'"):
        EpisodeRecorder(tmp_path / "b.mcap", every=5)


def _chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(end offset, last log time) of every chunk, from the finished file's index."""
    with open(path, "rb") as f:
        idx = make_reader(f).get_summary().chunk_indexes
    return [(c.chunk_start_offset + c.chunk_length, c.message_end_time) for c in idx]


@pytest.mark.parametrize("background", [True, False])
def test_truncated_copies_return_every_complete_episode(tmp_path: Path, background: bool) -> None:
    path = tmp_path / "episodes.mcap"
    write_log(path, 30, max_episodes_per_chunk=3, background=background)
    full = read_log(path).episodes
    assert len(full) == 30
    data = path.read_bytes()
    chunks = _chunk_ends(path)
    assert len(chunks) >= 10
    cuts = [int(len(data) * f) for f in (0.25, 0.6, 0.61, 0.9, 0.999)] + [chunks[2][0], chunks[2][0] - 1]
    for cut in cuts:
        cut_path = tmp_path / f"cut-{cut}.mcap"
        cut_path.write_bytes(data[:cut])
        log = read_log(cut_path)
        # every episode whose chunk ended before the cut, and nothing else
        last_time = max((t for end, t in chunks if end <= cut), default=-1)
        expected = [ep.episode for ep in full if ep.log_time_ns <= last_time]
        assert [ep.episode for ep in log.episodes] == expected, cut
        assert log.truncated == [cut_path]
        assert len(list(read_episodes(cut_path, images=True))) == len(expected)
    assert len(read_log(tmp_path / f"cut-{int(len(data) * 0.6)}.mcap").episodes) >= 12


def test_killed_writer_leaves_its_complete_chunks(tmp_path: Path) -> None:
    path = tmp_path / "episodes.mcap"
    script = f"""
        import os, numpy as np
        from pharmapick.recording import EpisodeRecorder
        from pharmapick.recording.synthetic import synthetic_episode
        rng = np.random.default_rng(0)
        rec = EpisodeRecorder({str(path)!r}, max_episodes_per_chunk=4)
        for i in range(22):
            rec.record_episode(**synthetic_episode(i, rng, size=64, n_candidates=8))
        rec._queue.join()  # the writer thread has handled every episode; the last chunk is still open
        os._exit(9)  # no close(): like a SIGKILL, nothing else reaches the file
    """
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, text=True)
    assert proc.returncode == 9, proc.stderr
    log = read_log(path)
    assert [ep.episode for ep in log.episodes] == list(range(20))  # 5 complete chunks of 4 episodes
    assert log.truncated == [path]


def test_not_mcap_and_header_cuts_are_one_line_errors(tmp_path: Path) -> None:
    good = tmp_path / "episodes.mcap"
    write_log(good, 2)
    data = good.read_bytes()
    cases = {
        "text.mcap": (b"episode,success\n0,1\n", "is not an MCAP file (bad magic)"),
        "empty.mcap": (b"", "truncated inside its MCAP header"),
        "magic5.mcap": (data[:5], "truncated inside its MCAP header"),
        "header.mcap": (data[:20], "truncated inside its MCAP header"),
    }
    for name, (content, message) in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(McapReadError, match=re.escape(message)) as info:
            read_log(tmp_path / name)
        assert "\n" not in str(info.value)
    with pytest.raises(McapReadError, match="does not exist"):
        read_log(tmp_path / "missing.mcap")
    (tmp_path / "empty_run").mkdir()
    with pytest.raises(McapReadError, match="holds no episodes"):
        read_log(tmp_path / "empty_run")


def test_refuses_to_overwrite_and_run_directory_reads_every_file(tmp_path: Path) -> None:
    first = tmp_path / "episodes.mcap"
    write_log(first, 3)
    size = first.stat().st_size
    with pytest.raises(FileExistsError, match="overwrite=True.*episodes-0001.mcap"):
        EpisodeRecorder(first)
    assert first.stat().st_size == size  # untouched
    second = next_free_path(tmp_path)
    assert second.name == "episodes-0001.mcap"
    write_log(second, 4)
    log = read_log(tmp_path)
    assert log.files == [first, second] and len(log.episodes) == 7
    assert log.message_counts["/outcome"] == 7
    write_log(first, 1, overwrite=True)
    assert len(read_log(first).episodes) == 1


def test_non_finite_metrics_are_strict_json(tmp_path: Path) -> None:
    path = tmp_path / "episodes.mcap"
    with EpisodeRecorder(path, background=False) as rec:
        rec.record_metrics(3, {"eval/success": np.float32(0.5), "train/loss": float("nan")})
    (msg,) = read_log(path).metrics
    assert msg == {"step": 3, "metrics": {"eval/success": 0.5, "train/loss": None}}
    json.dumps(msg, allow_nan=False)


def test_box_corners_match_opencv_box_points() -> None:
    boxes = np.array([[100.0, 80.0, 40.0, 20.0, 0.3], [50.0, 60.0, 10.0, 30.0, -1.2]])
    for box, corners in zip(boxes, box_corners(boxes), strict=True):
        cx, cy, w, h, theta = box
        expected = cv2.boxPoints(((cx, cy), (w, h), np.degrees(theta)))
        np.testing.assert_allclose(corners, expected, atol=1e-3)  # pixels


def test_a_frame_labels_each_detection_with_what_identity_says() -> None:
    """A class-agnostic detection reads as the SKU its code or appearance named, or as ``pack`` where nothing is
    known (not the catalogue's first SKU), and the label says how the cell knew."""
    import numpy as np

    from pharmapick.recording.annotations import build_annotations
    from pharmapick.training.episode_records import _identity

    names = ["sachet_00000", "tube_00001", "blister_00002"]
    det = np.array([50, 60, 30, 15, 0.1, 0, 0.97, -1], np.float32)  # drug 0: the agnostic detector's one class
    assert _identity(det, np.array([2, 2]), names) == {"drug": "blister_00002", "identity": "code"}
    assert _identity(det, np.array([1, 3]), names) == {"drug": "tube_00001", "identity": "appearance"}
    assert _identity(det, np.array([-1, 0]), names) == {"drug": "pack", "identity": "none"}
    assert _identity(det, None, names) == {"drug": "sachet_00000", "identity": "detector"}  # an older record
    dets = [
        {"cx": 50.0, "cy": 60.0, "w": 30.0, "h": 15.0, "theta": 0.1, "confidence": 0.97, **_identity(det, i, names)}
        for i in (np.array([2, 2]), np.array([-1, 0]))
    ]
    from google.protobuf.timestamp_pb2 import Timestamp

    msg = build_annotations(Timestamp(), dets, None, chosen=-1, episode=3)
    assert [t.text for t in msg.texts] == ["blister_00002 (code) 0.97", "pack 0.97"]
