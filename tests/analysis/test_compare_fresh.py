"""compare's fresh-evaluation table: per-seed rates, pooled Wilson interval, per-drug and per-reason counts."""

from pharmapick.analysis.compare import _fresh_summary
from pharmapick.training.evaluation import wilson_interval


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
    assert abs(f["mean"] - 0.97) < 1e-12 and f["iqm"] == f["mean"]  # 2 runs: the 25% trim removes nothing
    assert f["pooled_wilson"] == list(wilson_interval(388, 400))
    assert f["min_seed_wilson_low"] == wilson_interval(190, 200)[0]
    assert f["per_drug"] == {"a": 199 / 200, "b": 189 / 200}
    assert f["reasons"] == {"success": 388, "not_lifted": 10, "tilted": 2} and f["mispicks"] == 1
    assert _fresh_summary([{"fresh": None}]) is None


def test_wilson_interval_hand_computed_and_exact_at_the_ends():
    # 8 of 10, z = 1.96: centre (0.8 + 0.19208) / 1.38416 = 0.716788, half 0.225472 (hand-computed).
    lo, hi = wilson_interval(8, 10)
    assert abs(lo - 0.490156) < 1e-5 and abs(hi - 0.943319) < 1e-5
    assert wilson_interval(0, 3)[0] == 0.0 and wilson_interval(3, 3)[1] == 1.0
    assert abs(wilson_interval(400, 400)[0] - 0.990488) < 1e-5  # the figure docs/results.md quotes
