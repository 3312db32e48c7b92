"""Train the learned drug detector: ``python -m pharmapick.perception.detector.train DATA [...]``.

``DATA`` folders hold ``<scene>.npz`` files from ``python -m pharmapick.detector_data``. Each step
draws a batch, applies one of the eight flips/transposes of the square image to it (the top-down camera is
symmetric about its axis, so a flipped scene is a valid scene; labels are transformed exactly), and minimises

    cross-entropy(class per cell) + smooth-L1(offset, log size, doubled angle on visible top-face cells).

One thread (the machine is shared); a progress bar; ``WORK/checkpoint.pt`` after every epoch (network, optimiser,
schedule, RNG, epoch: ``--resume`` continues it); at the end the weights and a JSON beside them (the network's
shape, this command line, the data sets' commands and seeds, the validation figures) are written to ``--weights``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from pharmapick.perception.detector.metrics import DetectionScore, match_frame
from pharmapick.perception.detector.model import (
    OFFSET_SCALE_PX,
    SIZE_SCALE_PX,
    DetectorNetConfig,
    DrugSegNet,
    LearnedDetector,
    cell_centres,
    load_detector_net,
    save_detector_net,
)
from pharmapick.sim.catalogue import Catalogue
from pharmapick.validation import Allowed, OneLineParser, checked

__all__ = ["DetectorData", "batch_targets", "detector_loss", "evaluate", "main", "train"]

IMAGE_SIDE = 256  # camera pixels of the frames the data sets hold


class DetectorData:
    """All ``<scene>.npz`` arrays of some data folders, concatenated (uint8 images stay uint8 in memory)."""

    def __init__(self, folders: list[str | Path], limit: int | None = None):
        parts: dict[str, list[np.ndarray]] = {}
        self.meta: list[dict] = []
        for folder in folders:
            folder = Path(folder)
            files = sorted(folder.glob("*.npz"))
            if not files:
                raise FileNotFoundError(
                    f"no <scene>.npz in {str(folder)!r}; render one with python -m pharmapick.detector_data"
                )
            meta = folder / "meta.json"
            self.meta.append(json.loads(meta.read_text()) if meta.is_file() else {"folder": str(folder)})
            for f in files:
                with np.load(f) as z:
                    for k in ("x", "cells", "boxes", "drugs", "visible_px", "target"):
                        parts.setdefault(k, []).append(z[k][:limit])
        if len({a.shape[-1] for a in parts["x"]}) > 1:
            raise ValueError("the data folders hold frames at different network input resolutions (--input-downsample)")
        packs = max(a.shape[1] for a in parts["boxes"])  # a tote's files hold more packs per frame: pad the rest
        for key, fill in (("boxes", 0), ("drugs", -1), ("visible_px", 0)):
            parts[key] = [
                np.concatenate([a, np.full((len(a), packs - a.shape[1], *a.shape[2:]), fill, a.dtype)], 1)
                for a in parts[key]
            ]
        self._set({k: np.concatenate(v) for k, v in parts.items()})

    def agnostic(self) -> DetectorData:
        """The same frames with every pack of one class (0): labels for a class-agnostic detector."""
        self.drugs = torch.where(self.drugs >= 0, torch.zeros_like(self.drugs), self.drugs)
        return self

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], meta: dict | None = None) -> DetectorData:
        """A data set from in-memory arrays (``render_scene``'s), e.g. for a test."""
        data = cls.__new__(cls)
        data.meta = [meta or {}]
        data._set(arrays)
        return data

    def _set(self, arrays: dict[str, np.ndarray]) -> None:
        self.x = torch.from_numpy(arrays["x"])
        self.cells = torch.from_numpy(arrays["cells"]).long()
        self.boxes = torch.from_numpy(arrays["boxes"])
        self.drugs = torch.from_numpy(arrays["drugs"].astype(np.int64))
        self.visible_px = arrays["visible_px"]
        self.target = arrays["target"].astype(np.int64)

    def __len__(self) -> int:
        return len(self.x)

    @property
    def input_downsample(self) -> int:
        """Camera pixels per network input pixel of these frames (2: 128 x 128 inputs, 1: the full picture)."""
        return IMAGE_SIDE // int(self.x.shape[-1])


def _transform(x, cells, boxes, k: int):
    """The k-th of the 8 symmetries of the square (bit 0: flip u, bit 1: flip v, bit 2: transpose)."""
    boxes = boxes.clone()
    last = IMAGE_SIDE - 1.0
    if k & 4:
        x, cells = x.transpose(-1, -2), cells.transpose(-1, -2)
        boxes[..., [0, 1]] = boxes[..., [1, 0]]
        boxes[..., 4] = math.pi / 2 - boxes[..., 4]
    if k & 1:
        x, cells = x.flip(-1), cells.flip(-1)
        boxes[..., 0] = last - boxes[..., 0]
        boxes[..., 4] = -boxes[..., 4]
    if k & 2:
        x, cells = x.flip(-2), cells.flip(-2)
        boxes[..., 1] = last - boxes[..., 1]
        boxes[..., 4] = -boxes[..., 4]
    return x.contiguous(), cells.contiguous(), boxes


PHOTOMETRIC = {"gain": (0.55, 1.6), "channel": 0.1, "noise": 4.0}
"""``--photometric``: each image's RGB times a gain drawn in ``gain`` and per channel within +-``channel``, plus
Gaussian noise of ``noise`` levels: brightness, white balance and sensor noise wider than any randomization preset,
as augmentation (the renders themselves stay as rendered)."""


def _photometric(x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """The batch ``x`` (uint8 [B, 4, H, W]) with :data:`PHOTOMETRIC` applied to its RGB channels."""
    b = x.shape[0]
    lo, hi = PHOTOMETRIC["gain"]
    gain = lo + (hi - lo) * torch.rand(b, 1, 1, 1, generator=gen)
    gain = gain * (1 + PHOTOMETRIC["channel"] * (2 * torch.rand(b, 3, 1, 1, generator=gen) - 1))
    rgb = x[:, :3].float() * gain + PHOTOMETRIC["noise"] * torch.randn(x[:, :3].shape, generator=gen)
    out = x.clone()
    out[:, :3] = rgb.round().clamp(0, 255).to(torch.uint8)
    return out


def batch_targets(cells: torch.Tensor, boxes: torch.Tensor, drugs: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-cell targets from the cell map [B, h, w] (slot + 1), boxes [B, M, 5] and drugs [B, M]."""
    B, h, w = cells.shape
    stride = IMAGE_SIDE // w  # camera pixels per cell
    fg = cells > 0
    slot = (cells - 1).clamp(min=0)
    b_idx = torch.arange(B).view(B, 1, 1).expand_as(cells)
    cls = torch.where(fg, drugs[b_idx, slot] + 1, torch.zeros_like(cells))
    box = boxes[b_idx, slot]  # [B, h, w, 5]
    centres = torch.from_numpy(cell_centres(h, w, stride).copy())  # the cached array is read-only
    offset = (box[..., :2] - centres) / OFFSET_SCALE_PX
    log_size = torch.log(box[..., 2:4].clamp(min=1.0) / SIZE_SCALE_PX)
    angle = torch.stack([torch.cos(2 * box[..., 4]), torch.sin(2 * box[..., 4])], -1)
    return {"cls": cls, "fg": fg, "reg": torch.cat([offset, log_size, angle], -1)}


def detector_loss(net: DrugSegNet, out: torch.Tensor, targets: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Class cross-entropy over all cells plus box regression over visible top-face cells."""
    logits, offset, log_size, angle = net.split(out)
    ce = F.cross_entropy(logits, targets["cls"])
    fg = targets["fg"]
    pred = torch.cat([offset, log_size, angle], 1).permute(0, 2, 3, 1)[fg]
    reg = F.smooth_l1_loss(pred, targets["reg"][fg], beta=0.1) if fg.any() else out.sum() * 0
    return {"loss": ce + reg, "ce": ce, "reg": reg}


def agnostic_net(net: DrugSegNet) -> DrugSegNet:
    """A one-class copy of a per-drug network: the same layers, its class head's background logit kept and its drug
    logits averaged into the one pack logit (a start for fine-tuning a class-agnostic detector)."""
    out = DrugSegNet(DetectorNetConfig(n_drugs=1, widths=net.cfg.widths, input_downsample=net.cfg.input_downsample))
    state = {k: v for k, v in net.state_dict().items() if not k.startswith("head.")}
    n = 1 + net.cfg.n_drugs
    w, b = net.head.weight.data, net.head.bias.data
    out.load_state_dict(state, strict=False)
    out.head.weight.data = torch.cat([w[:1], w[1:n].mean(0, keepdim=True), w[n:]])
    out.head.bias.data = torch.cat([b[:1], b[1:n].mean(0, keepdim=True) + math.log(net.cfg.n_drugs), b[n:]])
    return out.train()


def evaluate(net: DrugSegNet, data: DetectorData, limit: int | None = None) -> dict:
    """The detection figures (:class:`DetectionScore`) of ``net`` on a data set's frames."""
    det = LearnedDetector(net.eval(), fast=False)  # the net is trained further: no frozen copy
    score = DetectionScore()
    for i in range(min(len(data), limit or len(data))):
        dets = det.detect_input(data.x[i].numpy())
        score.add(
            match_frame(dets, data.boxes[i].numpy(), data.drugs[i].numpy(), data.visible_px[i], int(data.target[i]))
        )
    return score.summary()


def train(
    net: DrugSegNet,
    data: DetectorData,
    *,
    epochs: int,
    batch_size: int = 16,
    lr: float = 3e-3,
    seed: int = 0,
    work: Path | None = None,
    resume: bool = False,
    progress: bool = True,
    photometric: bool = False,
) -> list[dict]:
    """Train ``net`` in place; returns per-epoch mean losses. Checkpoints to ``work/checkpoint.pt`` each epoch.
    ``photometric``: augment each batch's colours (:data:`PHOTOMETRIC`)."""
    from tqdm import tqdm

    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    steps_per_epoch = max(1, len(data) // batch_size)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=epochs * steps_per_epoch, pct_start=0.15)
    start, history = 0, []
    ckpt = work / "checkpoint.pt" if work is not None else None
    if resume and ckpt is not None and ckpt.is_file():
        state = torch.load(ckpt, map_location="cpu", weights_only=True)
        net.load_state_dict(state["net"])
        opt.load_state_dict(state["opt"])
        sched.load_state_dict(state["sched"])
        gen.set_state(state["rng"])
        start, history = int(state["epoch"]), json.loads(state["history"])
    for epoch in range(start, epochs):
        net.train()
        order = torch.randperm(len(data), generator=gen)
        sums = {"loss": 0.0, "ce": 0.0, "reg": 0.0}
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch + 1}/{epochs}", disable=not progress, leave=False)
        for step in bar:
            idx = order[step * batch_size : (step + 1) * batch_size]
            k = int(torch.randint(8, (1,), generator=gen))
            x, cells, boxes = _transform(data.x[idx], data.cells[idx], data.boxes[idx], k)
            if photometric:
                x = _photometric(x, gen)
            losses = detector_loss(net, net(x), batch_targets(cells, boxes, data.drugs[idx]))
            opt.zero_grad(set_to_none=True)
            losses["loss"].backward()
            opt.step()
            sched.step()
            for key in sums:
                sums[key] += losses[key].item()
            bar.set_postfix(loss=f"{sums['loss'] / (step + 1):.3f}")
        history.append({k: round(v / steps_per_epoch, 5) for k, v in sums.items()})
        if progress:
            print(f"epoch {epoch + 1}/{epochs}: {history[-1]}", file=sys.stderr)
        if ckpt is not None:
            ckpt.parent.mkdir(parents=True, exist_ok=True)
            state = {
                "net": net.state_dict(),
                "opt": opt.state_dict(),
                "sched": sched.state_dict(),
                "rng": gen.get_state(),
                "epoch": epoch + 1,
                "history": json.dumps(history),
            }
            torch.save(state, ckpt.with_suffix(".tmp"))
            ckpt.with_suffix(".tmp").replace(ckpt)  # a kill mid-write leaves the previous checkpoint
    return history


def main(argv: list[str] | None = None) -> int:
    """Parse the command line and train; one line and exit status 2 on a bad argument."""
    parser = OneLineParser(prog="python -m pharmapick.perception.detector.train", description=__doc__)
    parser.add_argument("data", nargs="+", help="data folders (python -m pharmapick.detector_data)")
    parser.add_argument("--val", default=None, help="a held-out data folder scored at the end")
    parser.add_argument("--epochs", type=checked(int, Allowed(ge=1)), default=12)
    parser.add_argument("--batch-size", type=checked(int, Allowed(ge=1)), default=16)
    parser.add_argument("--lr", type=checked(float, Allowed(gt=0)), default=3e-3)
    parser.add_argument("--widths", type=checked(int, Allowed(ge=1)), nargs=3, default=[16, 32, 64])
    parser.add_argument("--limit", type=checked(int, Allowed(ge=1)), default=None, help="images per scene file")
    parser.add_argument("--seed", type=checked(int, Allowed(ge=0)), default=0)
    parser.add_argument("--work", default="outputs/train_detector", help="checkpoint folder")
    parser.add_argument("--weights", default="outputs/train_detector/learned_detector.pt", help="final weights")
    parser.add_argument("--resume", action="store_true", help="continue WORK/checkpoint.pt")
    parser.add_argument(
        "--init", default=None, help="start from these weights (fine-tuning; their widths replace --widths)"
    )
    parser.add_argument(
        "--photometric", action="store_true", help="augment brightness, white balance and noise (PHOTOMETRIC)"
    )
    parser.add_argument(
        "--agnostic",
        action="store_true",
        help="one class for every pack (a class-agnostic detector: identity from the pack's code); with --init of "
        "per-drug weights the class head starts from their background and mean drug logits",
    )
    parser.add_progress_option()
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    try:
        data = DetectorData(args.data, args.limit)
        val = DetectorData([args.val]) if args.val else None
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.init is not None:
        try:
            net = load_detector_net(args.init).train()
        except (FileNotFoundError, OSError, RuntimeError, KeyError, ValueError) as err:  # missing, unreadable, corrupt
            print(f"error: --init: {' '.join(str(err).split()) or type(err).__name__}", file=sys.stderr)
            return 2
    else:
        n_drugs = 1 if args.agnostic else len(Catalogue())
        net = DrugSegNet(DetectorNetConfig(n_drugs=n_drugs, widths=tuple(args.widths)))
    if val is not None and val.input_downsample != data.input_downsample:
        print("error: --val: its frames are at another network input resolution than the data's", file=sys.stderr)
        return 2
    # The layers do not depend on the input's resolution: weights of one resolution start a training at another.
    net.cfg.input_downsample = data.input_downsample
    if args.agnostic:
        data.agnostic()
        if val is not None:
            val.agnostic()
        if net.cfg.n_drugs != 1:
            net = agnostic_net(net)
    t0 = time.perf_counter()
    history = train(
        net,
        data,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        work=Path(args.work),
        resume=args.resume,
        progress=not args.quiet,
        photometric=args.photometric,
    )
    seconds = time.perf_counter() - t0
    provenance = {
        "command": "python -m pharmapick.perception.detector.train " + " ".join(sys.argv[1:] if argv is None else argv),
        "agnostic": bool(args.agnostic),
        "init": args.init,
        "photometric": PHOTOMETRIC if args.photometric else None,
        "train_data": data.meta,
        "val_data": val.meta if val is not None else None,
        "images": len(data),
        "epochs": args.epochs,
        "train_seconds": round(seconds, 1),
        "threads": torch.get_num_threads(),
        "history": history,
    }
    if val is not None:
        provenance["val"] = evaluate(net, val)
    save_detector_net(net, args.weights, provenance)
    keys = ("images", "epochs", "train_seconds", "val")
    print(json.dumps({k: provenance.get(k) for k in keys}))
    # A stale export beside the weights is ignored (its sha256 no longer matches): the detector runs on torch.
    print(f"for onnxruntime: python -m pharmapick.perception.detector.export {args.weights}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
