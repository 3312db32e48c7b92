"""Numbers behind ``python -m pharmapick.replay``: success rates, mis-picks (lifted, of them dispensed and caught by
the interlock), occluded targets, forces, failure reasons."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from pharmapick.recording.reader import EpisodeRecord, McapLog, run_metadata


def rolling_success(successes: Sequence[bool], window: int = 50) -> np.ndarray:
    """Success rate over the last ``window`` episodes (fewer at the start), one value per episode."""
    s = np.asarray(successes, dtype=np.float64)
    if s.size == 0:
        return s
    csum = np.concatenate([[0.0], np.cumsum(s)])
    idx = np.arange(1, s.size + 1)
    lo = np.maximum(idx - window, 0)
    return (csum[idx] - csum[lo]) / (idx - lo)


def learning_curves(
    episodes: Sequence[EpisodeRecord], window: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(training steps, rolling training success, evaluation steps, success of each evaluation): evaluation episodes
    are their own series, never part of the training curve (the summary and the plot both read this)."""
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


def _stats(values: Iterable[Any]) -> dict[str, float | int | None]:
    v = np.array([x for x in values if x is not None], dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"count": 0, "mean": None, "std": None, "min": None, "median": None, "max": None}
    return {
        "count": int(v.size),
        "mean": float(v.mean()),
        "std": float(v.std()),
        "min": float(v.min()),
        "median": float(np.median(v)),
        "max": float(v.max()),
    }


def _grouped(episodes: Sequence[EpisodeRecord], key: Callable[[EpisodeRecord], Any]) -> dict[str, dict[str, Any]]:
    groups: dict[str, list[EpisodeRecord]] = {}
    for ep in episodes:
        groups.setdefault(str(key(ep)), []).append(ep)
    return {name: _counts(group) for name, group in sorted(groups.items())}


def _counts(episodes: Sequence[EpisodeRecord]) -> dict[str, Any]:
    n = len(episodes)
    successes = sum(ep.success for ep in episodes)
    mispicks = sum(ep.mispick for ep in episodes)
    reasons = Counter(ep.outcome.get("reason", "") for ep in episodes)
    return {
        "episodes": n,
        "successes": successes,
        "success_rate": successes / n if n else None,
        "mispicks": mispicks,
        "dispensed_mispicks": reasons["wrong_drug"],  # logs from before the interlock: every mis-pick was dispensed
        "caught_mispicks": reasons["mispick_caught"],
        "target_occluded": reasons["target_occluded"],
    }


def _subsample(x: np.ndarray, y: np.ndarray, points: int) -> tuple[list[float], list[float]]:
    if x.size > points:
        keep = np.unique(np.linspace(0, x.size - 1, points).round().astype(int))
        x, y = x[keep], y[keep]
    return x.tolist(), np.round(y, 4).tolist()


def summarize(log: McapLog, *, window: int = 50, curve_points: int = 200) -> dict[str, Any]:
    """One JSON-ready summary of a log: overall and per drug/scene/phase rates, forces, reasons, curve."""
    episodes = log.episodes
    overall = _counts(episodes)
    failures = [ep for ep in episodes if not ep.success]
    steps, curve, eval_steps, eval_success = learning_curves(episodes, window)
    curve_x, curve_y = _subsample(steps.astype(np.int64), curve, curve_points)
    meta = run_metadata(log)
    return {
        "files": [str(f) for f in log.files],
        "truncated_files": [str(f) for f in log.truncated],
        "incomplete_episodes": log.incomplete_episodes,
        "seed": meta.get("seed"),
        "episodes": overall["episodes"],
        "successes": overall["successes"],
        "success_rate": overall["success_rate"],
        "mispicks": overall["mispicks"],
        "mispick_rate": overall["mispicks"] / len(episodes) if episodes else None,
        "dispensed_mispicks": overall["dispensed_mispicks"],
        "caught_mispicks": overall["caught_mispicks"],
        "target_occluded": overall["target_occluded"],
        "phases": dict(sorted(Counter(ep.phase for ep in episodes).items())),
        "by_phase": _grouped(episodes, lambda ep: ep.phase),
        "by_drug": _grouped(episodes, lambda ep: ep.outcome.get("drug", "")),
        "by_scene": _grouped(episodes, lambda ep: ep.outcome.get("scene", "")),
        "reasons": dict(Counter(str(ep.outcome.get("reason", "")) for ep in failures).most_common()),
        "force": _stats(ep.outcome.get("force") for ep in episodes),
        "force_success": _stats(ep.outcome.get("force") for ep in episodes if ep.success),
        "lift_height": _stats(ep.outcome.get("lift_height") for ep in episodes),
        "rolling_success": {"window": window, "step": curve_x, "success_rate": curve_y},
        "evaluations": {"step": eval_steps.astype(int).tolist(), "success_rate": np.round(eval_success, 4).tolist()},
        "metrics_messages": len(log.metrics),
    }


def _pct(rate: float | None) -> str:
    return "-" if rate is None else f"{100 * rate:5.1f}%"


def format_summary(summary: dict[str, Any]) -> str:
    """The summary as a short human-readable report."""
    lines = [
        f"files: {', '.join(summary['files'])}",
        f"episodes: {summary['episodes']}  success: {_pct(summary['success_rate'])}  "
        f"mis-picks: {summary['mispicks']} (dispensed {summary['dispensed_mispicks']}, caught "
        f"{summary['caught_mispicks']})  target occluded: {summary['target_occluded']}  phases: {summary['phases']}",
    ]
    if summary["truncated_files"]:
        lines.append(
            f"truncated (killed run?): {', '.join(summary['truncated_files'])}; "
            f"read up to the last complete chunk, {summary['incomplete_episodes']} partial episode(s) skipped"
        )
    for title, key in (("by phase", "by_phase"), ("by drug", "by_drug"), ("by scene", "by_scene")):
        lines.append(f"{title}:")
        for name, row in summary[key].items():
            lines.append(
                f"  {name or '?':<20} {row['episodes']:>6} episodes  {_pct(row['success_rate'])}  "
                f"mis-picks {row['mispicks']} (dispensed {row['dispensed_mispicks']}, caught {row['caught_mispicks']})"
            )
    for title, key, unit in (("force", "force", "N"), ("lift height", "lift_height", "m")):
        s = summary[key]
        if s["count"]:
            lines.append(
                f"{title}: mean {s['mean']:.3g} {unit}  std {s['std']:.3g}  "
                f"min {s['min']:.3g}  median {s['median']:.3g}  max {s['max']:.3g}"
            )
    if summary["reasons"]:
        lines.append("failure reasons: " + ", ".join(f"{k or '?'} {v}" for k, v in summary["reasons"].items()))
    curve = summary["rolling_success"]
    if curve["success_rate"]:
        marks = np.linspace(0, len(curve["step"]) - 1, min(6, len(curve["step"]))).round().astype(int)
        points = ", ".join(f"{curve['step'][i]}: {_pct(curve['success_rate'][i]).strip()}" for i in marks)
        lines.append(f"rolling training success (window {curve['window']}, by grasp attempt): {points}")
    evals = summary["evaluations"]
    if evals["step"]:
        points = ", ".join(f"{s}: {_pct(r).strip()}" for s, r in zip(evals["step"], evals["success_rate"], strict=True))
        lines.append(f"evaluations (success by grasp attempt): {points}")
    return "\n".join(lines)
