"""ONNX export of the learned detector's network, for the onnxruntime path of :class:`LearnedDetector`.

``python -m pharmapick.perception.detector.export [WEIGHTS.pt] [--out X.onnx]`` writes the network (batch norms
folded into the convolutions, uint8 input [B, 4, H, W] of any size, the input scaling inside) beside its weights:
``learned_detector.onnx`` next to ``learned_detector.pt`` by default. The file records the sha256 of the weights it
was exported from (metadata ``pharmapick.source_sha256``); the detector uses it only while that matches, so weights
trained again never run with a stale export. Before writing, the export is checked against the torch network on
random frames (largest difference of any output <= 1e-3; ~1e-5 in practice) and written whole (a temporary file,
then a rename).

On one CPU thread onnxruntime runs the 128x128 forward in ~3.1 ms against ~4.1-4.5 ms for torch's fused
channels-last network (``python -m pharmapick.bench perception``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch

from pharmapick.perception.detector.model import (
    ONNX_SOURCE_KEY,
    default_weights_path,
    fused_for_inference,
    load_detector_net,
    onnx_beside,
    sha256_of,
)
from pharmapick.validation import OneLineParser, path_type

__all__ = ["export_onnx", "main"]

PARITY_TOLERANCE = 1e-3


@contextlib.contextmanager
def quiet_exporter() -> Iterator[None]:
    """torch's dynamo exporter logs a warning for every torchvision op it knows of when torchvision is absent (none is
    used here), and its pytree code warns of its own deprecated ``LeafSpec`` check: both silenced while it runs."""
    log = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated")
            yield
    finally:
        log.setLevel(level)


def export_onnx(weights: str | Path, out: str | Path | None = None) -> Path:
    """Export the network of ``weights`` to ``out`` (default: beside them), checked against torch; returns the path."""
    import onnx

    weights = Path(weights)
    out = Path(out) if out is not None else onnx_beside(weights)
    net = fused_for_inference(load_detector_net(weights)).to(memory_format=torch.contiguous_format)
    example = torch.zeros(1, 4, 128, 128, dtype=torch.uint8)
    with quiet_exporter():
        program = torch.onnx.export(
            net,
            (example,),
            input_names=["x"],
            output_names=["y"],
            dynamo=True,
            dynamic_shapes=({0: "batch", 2: "height", 3: "width"},),
            verbose=False,
        )
    model = program.model_proto
    entry = model.metadata_props.add()
    entry.key, entry.value = ONNX_SOURCE_KEY, sha256_of(weights)
    _check_parity(net, model.SerializeToString())
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
    os.close(fd)
    try:
        onnx.save(model, tmp)
        os.chmod(tmp, 0o644)  # a data file like the weights beside it (mkstemp makes it private)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def _check_parity(net: torch.nn.Module, model_bytes: bytes) -> None:
    import onnxruntime as ort

    session = ort.InferenceSession(model_bytes, providers=["CPUExecutionProvider"])
    gen = torch.Generator().manual_seed(0)
    for h, w in ((128, 128), (96, 160)):
        x = torch.randint(0, 256, (1, 4, h, w), dtype=torch.uint8, generator=gen)
        with torch.inference_mode():
            want = net(x).numpy()
        got = session.run(None, {"x": x.numpy()})[0]
        worst = float(np.abs(want - got).max())
        if worst > PARITY_TOLERANCE:
            raise RuntimeError(f"the ONNX export differs from the torch network by {worst:.2e} (> {PARITY_TOLERANCE})")


def main(argv: list[str] | None = None) -> int:
    """Export the shipped weights (or the given ones) beside themselves, or to ``--out``."""
    parser = OneLineParser(prog="python -m pharmapick.perception.detector.export", description=__doc__)
    parser.add_argument("weights", nargs="?", type=path_type("file", ".pt"), help="weights (.pt; default: shipped)")
    parser.add_argument("--out", type=path_type("output_file", ".onnx"), help="where to write (default: beside)")
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    if args.weights is None:
        args.weights = default_weights_path()
    out = export_onnx(args.weights, args.out)
    print(f"wrote {out} (from {args.weights}, sha256 {sha256_of(args.weights)[:12]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
