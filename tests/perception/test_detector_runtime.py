"""The learned detector on onnxruntime: the shipped export is of the shipped weights, gives the torch network's
detections, and is used only while it matches the weights beside it; the export command writes a checked file."""

import shutil

import numpy as np
import pytest

from pharmapick.detector_data import labelled_frames
from pharmapick.perception.detector.export import main as export_main
from pharmapick.perception.detector.model import (
    ONNX_SOURCE_KEY,
    LearnedDetector,
    default_weights_path,
    onnx_session,
    sha256_of,
)


@pytest.fixture(scope="module")
def frames():
    return [
        lf.frame for scene, seed in (("multi_drug", 21), ("clutter", 22)) for lf in labelled_frames(scene, seed, 10)
    ]


def test_the_shipped_export_is_of_the_shipped_weights():
    session = onnx_session(default_weights_path())
    assert session is not None
    assert session.get_modelmeta().custom_metadata_map[ONNX_SOURCE_KEY] == sha256_of(default_weights_path())
    assert LearnedDetector.from_weights().session is not None  # auto takes it


def test_onnxruntime_and_torch_detect_the_same_packs(frames):
    """20 rendered frames (multi_drug and clutter): the same packs, drugs and visible cells; boxes within 1e-3 px."""
    fast, ref = LearnedDetector.from_weights(runtime="onnxruntime"), LearnedDetector.from_weights(runtime="torch")
    assert fast.session is not None and ref.session is None
    for frame in frames:
        a, b = fast(frame), ref(frame)
        assert len(a) == len(b) > 0
        for p, q in zip(a, b, strict=True):
            assert p.drug == q.drug and np.array_equal(p.cells, q.cells)
            np.testing.assert_allclose(p.to_array(), q.to_array(), atol=1e-3)


def test_an_export_of_other_weights_is_not_used(tmp_path):
    weights = tmp_path / "mine.pt"
    for suffix in (".pt", ".json", ".onnx"):
        shutil.copy(default_weights_path().with_suffix(suffix), weights.with_suffix(suffix))
    assert LearnedDetector.from_weights(weights).session is not None
    weights.write_bytes(weights.read_bytes() + b"\0")  # the weights changed after their export
    assert LearnedDetector.from_weights(weights).session is None  # auto: torch
    with pytest.raises(FileNotFoundError, match=r"no ONNX export of .*mine\.pt.* beside it; python -m"):
        LearnedDetector.from_weights(weights, runtime="onnxruntime")
    with pytest.raises(ValueError, match="runtime='tpu': must be one of auto, torch, onnxruntime"):
        LearnedDetector.from_weights(weights, runtime="tpu")
    weights.with_suffix(".onnx").write_bytes(b"not an onnx file")  # a corrupt export: auto runs torch
    assert LearnedDetector.from_weights(weights).session is None


@pytest.mark.slow
def test_the_export_command_writes_a_checked_export_beside_the_weights(tmp_path, capsys, frames):
    weights = tmp_path / "mine.pt"
    for suffix in (".pt", ".json"):
        shutil.copy(default_weights_path().with_suffix(suffix), weights.with_suffix(suffix))
    assert LearnedDetector.from_weights(weights).session is None
    assert export_main([str(weights)]) == 0
    assert "wrote" in capsys.readouterr().out
    det = LearnedDetector.from_weights(weights, runtime="onnxruntime")
    ref = LearnedDetector.from_weights(weights, runtime="torch")
    assert [d.drug for d in det(frames[0])] == [d.drug for d in ref(frames[0])]
    assert not list(tmp_path.glob(".*.tmp"))  # written whole


def test_export_command_errors_are_one_line(tmp_path, capsys):
    assert export_main([str(tmp_path / "missing.pt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.pt" in err[0]


def test_the_tote_with_printed_codes_gets_the_full_resolution_weights_on_onnxruntime():
    """detector=learned without weights=: per drug on the paper's catalogue, class-agnostic with codes, and in the
    tote the full-picture weights, each with its ONNX export (exported from exactly those weights)."""
    from pharmapick.perception.config import DetectorConfig, make_detector
    from pharmapick.sim.catalogue import Catalogue
    from pharmapick.sim.stock import CatalogueConfig, make_catalogue

    coded = make_catalogue(CatalogueConfig(source="generated", split="heldout"))
    tote = make_detector(DetectorConfig(name="learned"), coded, layout="tote")
    clutter = make_detector(DetectorConfig(name="learned"), coded, layout="clutter")
    paper = make_detector(DetectorConfig(name="learned"), Catalogue(), layout="tote")
    assert tote.agnostic and tote.net.cfg.input_downsample == 1 and tote.session is not None
    assert clutter.agnostic and clutter.net.cfg.input_downsample == 2 and clutter.session is not None
    assert not paper.agnostic and paper.net.cfg.input_downsample == 2
