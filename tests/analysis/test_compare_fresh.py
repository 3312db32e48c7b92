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
    assert abs(f["mean"] - 0.97) < 1e-12 and abs(f["iqm"] - 0.97) < 1e-12  # 2 runs: the IQM weights both by 1/4
    assert f["pooled_wilson"] == list(wilson_interval(388, 400))
    assert f["min_seed_wilson_low"] == wilson_interval(190, 200)[0]
    assert f["per_drug"] == {"a": 199 / 200, "b": 189 / 200}
    assert f["reasons"] == {"success": 388, "not_lifted": 10, "tilted": 2} and f["mispicks"] == 1
    assert _fresh_summary([{"fresh": None}]) is None
