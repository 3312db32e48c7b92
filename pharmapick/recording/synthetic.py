"""Synthetic grasp attempts for tests and for measuring the recording cost.

``python -m pharmapick.recording.synthetic [--size 256] [--episodes 200] [--attempt-ms 10]`` prints the
caller-side time of one ``EpisodeRecorder.record_episode`` call (ms), with and without the background writer.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pharmapick.recording.writer import EpisodeRecorder
from pharmapick.sim.randomization import neutral_summary

DRUGS = ("aspirin", "ibuprofen", "paracetamol")
SCENES = ("multi_drug", "single_drug")
REASONS = ("lifted", "no_seal", "dropped", "tilted", "wrong_drug")


def synthetic_episode(
    episode: int, rng: np.random.Generator, size: int = 256, n_candidates: int = 32
) -> dict[str, Any]:
    """Keyword arguments for ``record_episode``: a rendered-looking RGB-D frame with boxes and an outcome."""
    rgb = np.full((size, size, 3), 90, np.uint8)
    rgb += rng.integers(0, 4, (size, size, 3), dtype=np.uint8)
    # A tilted tray seen from above: smooth like a rendered depth map (sensor noise would defeat compression).
    depth = np.linspace(0.78, 0.82, size, dtype=np.float32)[:, None].repeat(size, axis=1)
    detections = []
    for k in range(3):
        cx, cy = rng.uniform(0.25, 0.75, 2) * size
        w, h, theta = size * 0.2, size * 0.1, float(rng.uniform(-np.pi / 2, np.pi / 2))
        corners = cv2.boxPoints(((cx, cy), (w, h), np.degrees(theta))).astype(np.int32)
        cv2.fillConvexPoly(rgb, corners, (200, 60 + 60 * k, 40))
        cv2.fillConvexPoly(depth, corners, 0.75)
        detections.append(
            {
                "cx": cx,
                "cy": cy,
                "w": w,
                "h": h,
                "theta": theta,
                "drug": DRUGS[k],
                "confidence": rng.uniform(0.5, 1),
            }
        )
    target = detections[0]
    angles = np.linspace(0, 2 * np.pi, n_candidates, endpoint=False)
    candidates = np.stack(
        [
            target["cx"] + 0.5 * target["w"] * np.cos(angles),
            target["cy"] + 0.5 * target["h"] * np.sin(angles),
            np.full(n_candidates, 16.0),
            np.full(n_candidates, 16.0),
            angles,
        ],
        axis=1,
    )
    chosen = int(rng.integers(n_candidates))
    success = bool(rng.random() < 0.3 + 0.6 * min(episode / 100, 1.0))
    mispick = (not success) and bool(rng.random() < 0.2)
    reason = "lifted" if success else ("wrong_drug" if mispick else str(rng.choice(REASONS[1:4])))
    action = rng.uniform(-1, 1, 6)
    return {
        "episode": episode,
        "step": episode + 1,
        "phase": "eval" if episode % 10 == 9 else "train",
        "rgb": rgb,
        "depth": depth,
        "detections": detections,
        "candidates": candidates,
        "chosen": chosen,
        "grasp": {
            "action": action,
            "pose": [0.1, 0.2, 0.8, 0.0, 0.0, float(candidates[chosen, 4])],
            "candidate_index": chosen,
            "q_value": float(rng.normal()),
        },
        "outcome": {
            "reward": 1.0 if success else -1.0 if mispick else 0.0,
            "success": success,
            "mispick": mispick,
            "force": float(rng.uniform(20, 40)) if success else float(rng.uniform(0, 10)),
            "lift_height": 0.05 if success else 0.0,
            "reason": reason,
            "drug": DRUGS[episode % 2],
            "scene": SCENES[episode % len(SCENES)],
        },
        # No draw from rng: the episodes' other values stay what they were before this topic existed.
        "randomization": {**neutral_summary(), "light_scale": 0.5 + (episode % 10) / 10, "exposure": 1.0},
    }


def measure_record_cost(
    size: int = 256, episodes: int = 200, attempt_ms: float = 10.0, **recorder_kwargs: Any
) -> dict[str, float]:
    """Caller-side time (ms) of one ``record_episode`` call, with ``attempt_ms`` of other work between calls.

    The other work sleeps (like a simulator or torch releasing the GIL), so a background writer gets to run;
    ``close_ms`` is the time left to drain the queue and finish the file at the end.
    """
    rng = np.random.default_rng(0)
    frames = [synthetic_episode(i, rng, size) for i in range(20)]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "episodes.mcap"
        times = []
        rec = EpisodeRecorder(path, metadata={"seed": 0}, **recorder_kwargs)
        for i in range(episodes):
            time.sleep(attempt_ms / 1e3)
            kwargs = {**frames[i % len(frames)], "episode": i, "step": i + 1}
            t0 = time.perf_counter()
            rec.record_episode(**kwargs)
            times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        rec.close()
        close_ms = (time.perf_counter() - t0) * 1e3
        file_bytes = os.path.getsize(path)
    ms = np.array(times) * 1e3
    return {
        "size": size,
        "episodes": episodes,
        "attempt_ms": attempt_ms,
        "mean_ms": round(float(ms.mean()), 3),
        "median_ms": round(float(np.median(ms)), 3),
        "p95_ms": round(float(np.percentile(ms, 95)), 3),
        "close_ms": round(close_ms, 3),
        "bytes_per_episode": round(file_bytes / episodes),
    }


def main(argv: list[str] | None = None) -> None:
    """Print the measured recording cost (background writer, then synchronous) as JSON lines."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--attempt-ms", type=float, default=10.0, help="other work per attempt (sleep)")
    args = parser.parse_args(argv)
    for background in (True, False):
        cost = measure_record_cost(args.size, args.episodes, args.attempt_ms, background=background)
        print(json.dumps({"background": background, **cost}))


if __name__ == "__main__":
    main()
