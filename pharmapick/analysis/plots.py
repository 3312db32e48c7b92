"""Learning-curve PNGs and annotated frames from an episode log.

The learning curve uses matplotlib when it is installed and falls back to OpenCV drawing otherwise (the
project's pinned environment has OpenCV but not matplotlib). Frames are always drawn with OpenCV, from the
``foxglove.ImageAnnotations`` message stored with each episode, with the colours a Foxglove viewer shows.
"""

from __future__ import annotations

import importlib.util
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from pharmapick.analysis.summary import rolling_success
from pharmapick.recording.reader import EpisodeRecord

_BLUE, _ORANGE, _GREY, _BLACK = (180, 119, 31), (14, 127, 255), (220, 220, 220), (30, 30, 30)
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _curves(episodes: Sequence[EpisodeRecord], window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(train steps, rolling train success, eval steps, eval success per evaluation step)."""
    train = [ep for ep in episodes if ep.phase != "eval"]
    x = np.array([ep.step for ep in train], dtype=np.float64)
    y = rolling_success([ep.success for ep in train], window)
    by_step: dict[int, list[bool]] = {}
    for ep in episodes:
        if ep.phase == "eval":
            by_step.setdefault(ep.step, []).append(ep.success)
    ex = np.array(sorted(by_step), dtype=np.float64)
    ey = np.array([np.mean(by_step[int(s)]) for s in ex], dtype=np.float64)
    return x, y, ex, ey


def _nice_ticks(hi: float, count: int = 5) -> list[float]:
    if hi <= 0:
        return [0.0]
    raw = hi / count
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    return [i * step for i in range(int(hi // step) + 1)]


def _plot_opencv(x: np.ndarray, y: np.ndarray, ex: np.ndarray, ey: np.ndarray, title: str, path: Path) -> None:
    w, h, left, right, top, bottom = 960, 540, 80, 30, 50, 60
    img = np.full((h, w, 3), 255, np.uint8)
    x_hi = float(max(x.max() if x.size else 0, ex.max() if ex.size else 0, 1))

    def px(xv: np.ndarray, yv: np.ndarray) -> np.ndarray:
        u = left + (xv / x_hi) * (w - left - right)
        v = h - bottom - yv * (h - top - bottom)
        return np.stack([u, v], axis=-1).round().astype(np.int32)

    for yt in np.linspace(0, 1, 6):
        (u0, v), (u1, _) = px(np.array([0.0, x_hi]), np.array([yt, yt]))
        cv2.line(img, (u0, v), (u1, v), _GREY, 1)
        cv2.putText(img, f"{yt:.1f}", (left - 45, v + 5), _FONT, 0.5, _BLACK, 1, cv2.LINE_AA)
    for xt in _nice_ticks(x_hi):
        u, v = px(np.array([xt]), np.array([0.0]))[0]
        cv2.line(img, (u, v), (u, v + 5), _BLACK, 1)
        label = f"{xt:g}"
        cv2.putText(img, label, (u - 4 * len(label), v + 22), _FONT, 0.5, _BLACK, 1, cv2.LINE_AA)
    cv2.rectangle(img, (left, top), (w - right, h - bottom), _BLACK, 1)
    if x.size:
        cv2.polylines(img, [px(x, y)], False, _BLUE, 2, cv2.LINE_AA)
    for u, v in px(ex, ey) if ex.size else []:
        cv2.circle(img, (int(u), int(v)), 5, _ORANGE, -1, cv2.LINE_AA)
    cv2.putText(img, title, (left + 90, 32), _FONT, 0.7, _BLACK, 1, cv2.LINE_AA)
    cv2.putText(img, "grasp attempts", (w // 2 - 60, h - 15), _FONT, 0.55, _BLACK, 1, cv2.LINE_AA)
    cv2.putText(img, "success", (8, top - 12), _FONT, 0.55, _BLACK, 1, cv2.LINE_AA)
    for i, (name, color) in enumerate((("train (rolling)", _BLUE), ("eval", _ORANGE))):
        v = top + 22 + 22 * i
        cv2.line(img, (w - right - 170, v - 5), (w - right - 140, v - 5), color, 3)
        cv2.putText(img, name, (w - right - 132, v), _FONT, 0.5, _BLACK, 1, cv2.LINE_AA)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")


def _plot_matplotlib(x: np.ndarray, y: np.ndarray, ex: np.ndarray, ey: np.ndarray, title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.6, 5.4), dpi=100)
    ax.plot(x, y, label="train (rolling)")
    if ex.size:
        ax.plot(ex, ey, "o", label="eval")
    ax.set(xlabel="grasp attempts", ylabel="success", ylim=(0, 1.02), title=title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_learning_curve(
    episodes: Sequence[EpisodeRecord],
    path: str | os.PathLike[str],
    *,
    window: int = 50,
    backend: Literal["auto", "matplotlib", "opencv"] = "auto",
) -> Path:
    """Write rolling training success (and evaluation success) vs grasp attempts as a PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    x, y, ex, ey = _curves(episodes, window)
    title = f"success rate ({len(episodes)} episodes, rolling window {window})"
    if backend == "auto":
        backend = "matplotlib" if importlib.util.find_spec("matplotlib") else "opencv"
    (_plot_matplotlib if backend == "matplotlib" else _plot_opencv)(x, y, ex, ey, title, path)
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
    verdict = "SUCCESS" if ep.success else ("MIS-PICK" if ep.mispick else "FAIL")
    banner = f"ep {ep.episode} {ep.phase} {out.get('drug', '')}: {verdict} ({out.get('reason', '')})"
    if out.get("force") is not None:
        banner += f" F={float(out['force']):.1f}N"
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
