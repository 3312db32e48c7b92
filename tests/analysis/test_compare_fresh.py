"""compare: the fresh-evaluation table (per-seed rates, pooled Wilson, per-drug and per-reason counts), the plot."""

import numpy as np

from pharmapick.analysis.compare import _fresh_summary
from pharmapick.stats import wilson_interval


def _fresh(successes: int, episodes: int, drugs: dict, reasons: dict, mispicks: int = 0) -> dict:
    per_drug = {name: {"episodes": n, "successes": k, "mispicks": 0} for name, (k, n) in drugs.items()}
    return {
        "episodes": episodes,
        "success_rate": successes / episodes,
        "ci95": list(wilson_interval(successes, episodes)),
        "mispicks": mispicks,
        "reasons": reasons,
        "per_drug": per_drug,
    }


def test_fresh_summary_pools_seeds_and_drugs():
    runs = [
        {"fresh": _fresh(198, 200, {"a": (99, 100), "b": (99, 100)}, {"success": 198, "tilted": 2})},
        {"fresh": _fresh(190, 200, {"a": (100, 100), "b": (90, 100)}, {"success": 190, "not_lifted": 10}, 1)},
        {"fresh": None},  # a run without a fresh evaluation is left out
    ]
    f = _fresh_summary(runs)
    assert f["runs"] == 2 and f["per_seed"] == [0.99, 0.95]
    assert abs(f["mean"] - 0.97) < 1e-12 and abs(f["iqm"] - 0.97) < 1e-12  # 2 runs: the IQM weights both by 1/4
    assert f["pooled_wilson"] == list(wilson_interval(388, 400))
    assert f["min_seed_wilson_low"] == wilson_interval(190, 200)[0]
    assert f["per_drug"] == {"a": 199 / 200, "b": 189 / 200}
    assert f["reasons"] == {"success": 388, "not_lifted": 10, "tilted": 2} and f["mispicks"] == 1
    assert _fresh_summary([{"fresh": None}]) is None


def test_plot_writes_the_success_curve_png(tmp_path):
    import cv2

    from pharmapick.analysis.compare import plot

    curve = [{"attempts": s, "mean": m, "low": m - 0.05, "high": min(1.0, m + 0.05)} for s, m in ((0, 0.2), (500, 0.9))]
    path = plot({"ddpg/multi_drug": {"curve": curve, "seeds": [0, 1, 2]}}, tmp_path / "success_vs_attempts.png")
    image = cv2.imread(str(path))
    assert image.shape == (504, 840, 3)  # 7 x 4.2 in at 120 dpi
    blue = np.all(np.abs(image.astype(int) - (180, 119, 31)) < 30, axis=-1).sum()  # the mean line (#1f77b4)
    assert blue > 300
