"""Learning-curve PNGs and annotated frames from an episode log.

The learning curve is drawn with matplotlib (its Agg canvas, no pyplot state). Frames are drawn with OpenCV on the
recorded image, from the ``foxglove.ImageAnnotations`` message stored with each episode, with the colours a Foxglove
viewer shows.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pharmapick.analysis.summary import learning_curves
from pharmapick.recording.reader import EpisodeRecord

_FONT = cv2.FONT_HERSHEY_SIMPLEX


def plot_learning_curve(
    episodes: Sequence[EpisodeRecord],
    path: str | os.PathLike[str],
    *,
    window: int = 50,
) -> Path:
    """Write rolling training success (and evaluation success) vs grasp attempts as a PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    x, y, ex, ey = learning_curves(episodes, window)
    fig = Figure(figsize=(9.6, 5.4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.plot(x, y, label="train (rolling)")
    if ex.size:
        ax.plot(ex, ey, "o", label="eval")
    title = f"success rate ({len(episodes)} episodes, rolling window {window})"
    ax.set(xlabel="grasp attempts", ylabel="success", ylim=(0, 1.02), title=title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    return path


def _bgr(color: Any) -> tuple[int, int, int]:
    return (int(255 * color.b), int(255 * color.g), int(255 * color.r))


def draw_frame(ep: EpisodeRecord, *, min_size: int = 512) -> np.ndarray:
    """The RGB image (as BGR, upscaled to ``min_size``) with its annotations and outcome drawn on it."""
    rgb = ep.rgb()
    if rgb is None:
        raise ValueError(f"episode {ep.episode} has no RGB image")
    scale = max(1, min_size // max(rgb.shape[:2]))
    img = cv2.resize(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    ann = ep.annotations
    if ann is not None:
        for pts in ann.points:
            xy = (np.array([[p.x, p.y] for p in pts.points], dtype=np.float64) * scale).round().astype(np.int32)
            color, thick = _bgr(pts.outline_color), max(1, round(pts.thickness))
            if pts.type in (2, 3):  # LINE_LOOP, LINE_STRIP
                cv2.polylines(img, [xy], pts.type == 2, color, thick, cv2.LINE_AA)
            elif pts.type == 4:  # LINE_LIST
                for a, b in xy.reshape(-1, 2, 2):
                    cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), color, thick, cv2.LINE_AA)
            else:
                for u, v in xy:
                    cv2.circle(img, (int(u), int(v)), thick + 1, color, -1)
        for c in ann.circles:
            centre = (round(c.position.x * scale), round(c.position.y * scale))
            cv2.circle(img, centre, max(2, round(c.diameter * scale / 2)), _bgr(c.fill_color), -1, cv2.LINE_AA)
        for t in ann.texts:
            org = (round(t.position.x * scale), round(t.position.y * scale))
            cv2.putText(img, t.text, org, _FONT, 0.45, _bgr(t.text_color), 1, cv2.LINE_AA)
    out = ep.outcome
    caught = out.get("reason") == "mispick_caught"
    verdict = "SUCCESS" if ep.success else ("MIS-PICK CAUGHT" if caught else "MIS-PICK" if ep.mispick else "FAIL")
    banner = f"ep {ep.episode} {ep.phase} {out.get('drug', '')}: {verdict} ({out.get('reason', '')})"
    if out.get("force") is not None:
        banner += f" F={float(out['force']):.1f}N"
    if out.get("interlock"):
        banner += f" {float(out.get('held_mass_g') or 0):.0f}g {out['interlock']}"
    cv2.rectangle(img, (0, 0), (img.shape[1], 24), (0, 0, 0), -1)
    cv2.putText(img, banner, (6, 17), _FONT, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def write_frames(episodes: Iterable[EpisodeRecord], directory: str | os.PathLike[str]) -> list[Path]:
    """Write one annotated PNG per episode (``0003_ep000012_train.png``); returns the paths written."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for i, ep in enumerate(episodes):
        path = directory / f"{i:04d}_ep{ep.episode:06d}_{ep.phase}.png"
        if not cv2.imwrite(str(path), draw_frame(ep)):
            raise OSError(f"could not write {path}")
        written.append(path)
    return written
