"""``python -m pharmapick.export checkpoint=PATH out=DIR``: the planner's networks as ONNX files and a manifest.

``checkpoint`` is a training checkpoint or run directory, or a policy pack (``pharmapick/deploy/pretrained``).
``DIR`` receives:

* ``policy.onnx``: ``candidates`` float32 [K, C, S, S] (the candidate crops perception cuts: RGB in [0, 1], height
  above the table in metres, the box-context channels) -> ``action`` [K, 6] (the clean actor's action in [-1, 1])
  and ``q`` [K] (the critic's Q(c, mu(c)), the ranking score), in the networks evaluation acts with;
* ``detector.onnx`` with ``detector.pt`` / ``detector.json`` (the learned detector: its input scaling and batch
  norms inside the graph; uint8 RGB-D input of any size), when the policy plans with the learned detector;
* ``manifest.json``: the catalogue, how the policy tells packs apart (``identity``: ``by`` ``code`` for a policy
  trained on coded stock, catalogue=generated, with its GTIN table, name -> GTIN), the crop and action-mapping
  settings, the image size, the algorithm and the networks it acts with, the training config, package versions,
  the source, and the sha256 of every file.

Each graph is checked against torch before it is written (largest difference <= 1e-4 on random crops); the
directory's files are written whole (temporary names, then renames; the manifest last), so a crash leaves no
manifest that names a half-written file. ``GraspPlanner.from_export(DIR)`` plans with them on onnxruntime.
"""

from __future__ import annotations

import json
import platform
import shutil
import sys
from pathlib import Path

import numpy as np
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pharmapick.deploy.pack import identity_info, write_whole
from pharmapick.perception.detector.export import quiet_exporter
from pharmapick.recording.writer import package_versions

__all__ = ["export", "main"]

PARITY_TOLERANCE = 1e-4
VERSIONED = ("pharmapick", "torch", "torchrl", "onnx", "onnxruntime", "numpy", "opencv-python-headless")
"""The packages whose versions the manifest records (with python's)."""
_USAGE = (
    "usage: python -m pharmapick.export checkpoint=PATH out=DIR  (PATH: a checkpoint, a run directory or a policy pack)"
)


def _export_policy(planner, out: Path) -> float:
    """Write ``policy.onnx``, the graph of the planner's policy's acting networks, checked against that policy's own
    scoring (the standalone copy, then the graph on onnxruntime); returns the graph's largest difference."""
    import onnxruntime as ort

    from pharmapick.deploy.planner import POLICY_ONNX

    policy = planner.policy
    networks = policy.acting_networks()
    g = torch.Generator().manual_seed(0)
    crops = torch.rand(7, *planner.crop_shape, generator=g)
    ref_a, ref_q = (t.numpy() for t in policy.score(crops))

    def largest_difference(a: np.ndarray, q: np.ndarray, n: int) -> float:
        return max(float(np.abs(a - ref_a[:n]).max()), float(np.abs(q - ref_q[:n]).max()))

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        diff = largest_difference(*(t.numpy() for t in networks(crops)), len(crops))
    if not diff <= PARITY_TOLERANCE:
        name, tol = policy.agent.name, PARITY_TOLERANCE
        raise ValueError(f"{name}: the standalone networks differ from the agent's by {diff:.2e} (> {tol})")
    with quiet_exporter():
        program = torch.onnx.export(
            networks,
            (torch.zeros(2, *planner.crop_shape),),
            input_names=["candidates"],
            output_names=["action", "q"],
            dynamo=True,
            dynamic_shapes=({0: "candidates"},),
            verbose=False,
        )
    data = program.model_proto.SerializeToString()
    session = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    worst = max(largest_difference(*session.run(None, {"candidates": crops[:n].numpy()}), n) for n in (1, 7))
    if not worst <= PARITY_TOLERANCE:
        raise RuntimeError(f"the ONNX policy differs from torch by {worst:.2e} (> {PARITY_TOLERANCE}); not written")
    write_whole(out / POLICY_ONNX, lambda p: p.write_bytes(data))
    return worst


def _export_detector(planner, out: Path) -> list[str]:
    """Copy the learned detector's weights and export their graph beside them (none for other detectors)."""
    from pharmapick.deploy.planner import DETECTOR_WEIGHTS
    from pharmapick.perception.detector.export import export_onnx
    from pharmapick.perception.detector.model import default_weights_for

    cfg = planner._detector_config("torch")
    if cfg.name != "learned":
        return []
    shipped = default_weights_for(planner.coded, planner.layout)  # as make_detector chooses
    src = Path(cfg.weights) if cfg.weights else shipped
    dst = out / DETECTOR_WEIGHTS
    for a, b in ((src, dst), (src.with_suffix(".json"), dst.with_suffix(".json"))):
        write_whole(b, lambda p, a=a: shutil.copyfile(a, p))
    onnx_path = export_onnx(dst)  # beside the weights, written whole, its parity with torch checked
    return [dst.name, dst.with_suffix(".json").name, onnx_path.name]


def export(checkpoint: str | Path, out: str | Path) -> dict:
    """Export the planner of ``checkpoint`` (a checkpoint, run directory or pack) into ``out``; returns the manifest."""
    from pharmapick.deploy.planner import MANIFEST, POLICY_ONNX, GraspPlanner
    from pharmapick.perception.detector.model import sha256_of

    src = Path(checkpoint)
    is_pack = (src / "policy.json").is_file() or src.name == "policy.json"
    planner = GraspPlanner.from_pretrained(src) if is_pack else GraspPlanner.from_checkpoint(src)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / MANIFEST).unlink(missing_ok=True)  # the old manifest goes first: no manifest names a file being replaced
    diff = _export_policy(planner, out)
    files = [POLICY_ONNX, *_export_detector(planner, out)]
    p = planner.perception
    manifest = {
        "format": 1,
        "algo": planner.algo,
        "eval_networks": planner.eval_networks,
        "detector": planner.detector_name,
        "catalogue": planner.catalogue.names,
        "identity": identity_info(planner.catalogue, planner.source.config, gtins=planner.coded),
        "image_size": list(planner.image_size),
        "crop": {
            "crop_size": p.crop_size,
            "crop_pool": p.crop_pool,
            "box_channels": p.box_channels,
            "spacing_px": p.spacing_px,
            "max_candidates": p.max_candidates,
        },
        "action_mapping": vars(p.action_mapping()),
        "policy_io": {"input": "candidates [K, C, S, S] float32", "outputs": ["action [K, 6]", "q [K]"]},
        "parity_max_abs_diff": diff,
        "source": planner.source.origin,
        "versions": {"python": platform.python_version(), **package_versions(VERSIONED)},
        "files": {name: sha256_of(out / name) for name in files},
        "config": planner.source.config,
    }
    write_whole(
        out / MANIFEST, lambda p: p.write_text(json.dumps(manifest, indent=1, sort_keys=True, default=float) + "\n")
    )
    return manifest


def main(argv: list[str] | None = None) -> int:
    """Entry point; bad arguments and unreadable checkpoints are one line on stderr and exit status 2."""
    args = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in args):
        print(__doc__.strip() + "\n\n" + _USAGE)
        return 0
    kv = {}
    for a in args:
        key, sep, value = a.partition("=")
        if not sep or key not in ("checkpoint", "out"):
            print(f"error: {a!r}: expected checkpoint=PATH or out=DIR\n{_USAGE}", file=sys.stderr)
            return 2
        kv[key] = value
    if set(kv) != {"checkpoint", "out"}:
        print(f"error: checkpoint= and out= are both required\n{_USAGE}", file=sys.stderr)
        return 2
    try:
        manifest = export(kv["checkpoint"], kv["out"])
    except (OSError, ValueError, RuntimeError) as err:
        from pharmapick.training.checkpoint import CheckpointError

        kind = "" if isinstance(err, ValueError | CheckpointError | OSError) else f"{type(err).__name__}: "
        print(f"error: {kind}{' '.join(str(err).split())}", file=sys.stderr)
        return 2
    print(
        json.dumps(
            {"out": kv["out"], "files": manifest["files"], "parity_max_abs_diff": manifest["parity_max_abs_diff"]}
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
