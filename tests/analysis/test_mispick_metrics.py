"""Mis-pick figures: every wrong pack lifted (mispicks) splits into dispensed (wrong_drug) and caught
(mispick_caught); occluded targets are counted apart. Evaluation, replay summaries and compare agree."""

from pathlib import Path

import pytest

from pharmapick.analysis.compare import _fresh_summary
from pharmapick.analysis.summary import _counts
from pharmapick.recording.reader import EpisodeRecord
from pharmapick.sim.faults import FAULT_REASONS
from pharmapick.sim.outcomes import MISPICK_REASONS, REASON_CODE, REASONS
from pharmapick.stats import wilson_interval
from pharmapick.training.episode_records import TRAIN_REASONS
from pharmapick.training.evaluation import EvalResult

REASON_COUNTS = {"success": 90, "wrong_drug": 1, "mispick_caught": 4, "target_occluded": 5}


def test_new_reasons_are_appended_so_old_codes_keep_their_meaning():
    assert REASONS[:11][-1] == "perception_failed" and REASON_CODE["wrong_drug"] == 6
    assert REASONS[11:16] == (
        "mispick_caught",
        "interlock_rejected",
        "target_occluded",
        "expired_rejected",
        "code_unread",
    )
    assert REASONS[16:23] == FAULT_REASONS and REASON_CODE["vacuum_lost"] == 16
    assert REASONS[23:] == ("moved_aside",)
    assert set(MISPICK_REASONS) == {"wrong_drug", "mispick_caught"}
    assert set(REASONS[11:]) <= set(TRAIN_REASONS)  # logged as train/reason_...


def test_training_logs_every_failure_reason_as_evaluation_does():
    """train/reason_<r> for every reason but success (weak_force, out_of_workspace, unstable_physics and
    invalid_action were once missing), each the share of the batch, summing with the success rate to 1."""
    import torch
    from tensordict import TensorDict

    from pharmapick.training.episode_records import batch_stats

    codes = torch.tensor([REASON_CODE[r] for r in ("success", "weak_force", "unstable_physics", "invalid_action")])
    n = len(codes)
    outcome = {"reason": codes, "success": codes == 0, "mispick": torch.zeros(n, dtype=torch.bool)}
    outcome["lift_height"] = torch.zeros(n)
    td = TensorDict({"perception_ok": torch.ones(n, dtype=torch.bool)}, batch_size=[n])
    td["next"] = TensorDict({"outcome": TensorDict(outcome, [n]), "reward": torch.zeros(n)}, [n])
    stats = batch_stats(td)
    assert TRAIN_REASONS == REASONS[1:]
    assert {k for k in stats if k.startswith("train/reason_")} == {f"train/reason_{r}" for r in REASONS[1:]}
    assert stats["train/reason_weak_force"] == stats["train/reason_invalid_action"] == 0.25
    assert stats["train/reason_tilted"] == 0.0
    assert stats["train/success_rate"] + sum(v for k, v in stats.items() if k.startswith("train/reason_")) == 1.0


def test_eval_metrics_split_mispicks_and_count_occluded_targets():
    result = EvalResult(100, 90, 5, 88, 87, 10.0, dict(REASON_COUNTS))
    m = result.metrics()
    assert (result.dispensed_mispicks, result.caught_mispicks, result.target_occluded) == (1, 4, 5)
    assert m["eval/mispicks"] == 5.0 and m["eval/dispensed_mispicks"] == 1.0 and m["eval/caught_mispicks"] == 4.0
    assert m["eval/target_occluded"] == 5.0
    assert m["eval/success_rate"] == 0.9 and m["eval/success_rate_unoccluded"] == pytest.approx(90 / 95)
    assert m["eval/reason_mispick_caught"] == 0.04


def _episode(i: int, reason: str) -> EpisodeRecord:
    outcome = {"reason": reason, "success": reason == "success", "mispick": reason in MISPICK_REASONS, "drug": "a"}
    return EpisodeRecord(i, i, "eval", i, {}, outcome, Path("x.mcap"))


def test_replay_counts_match_the_reasons():
    eps = [_episode(i, r) for i, r in enumerate(r for r, n in REASON_COUNTS.items() for _ in range(n))]
    c = _counts(eps)
    assert (c["episodes"], c["successes"], c["mispicks"]) == (100, 90, 5)
    assert (c["dispensed_mispicks"], c["caught_mispicks"], c["target_occluded"]) == (1, 4, 5)


def test_compare_pools_dispensed_and_caught_and_reads_older_results():
    new = {
        "episodes": 100,
        "success_rate": 0.9,
        "ci95": list(wilson_interval(90, 100)),
        "mispicks": 5,
        "dispensed_mispicks": 1,
        "caught_mispicks": 4,
        "target_occluded": 5,
        "reasons": dict(REASON_COUNTS),
    }
    old = {"episodes": 100, "success_rate": 0.97, "ci95": [0.9, 1.0], "mispicks": 3, "reasons": {"wrong_drug": 3}}
    f = _fresh_summary([{"fresh": new}, {"fresh": old}])
    assert f["mispicks"] == 8 and f["dispensed_mispicks"] == 1 + 3 and f["caught_mispicks"] == 4
    assert f["target_occluded"] == 5


def test_the_diagnose_table_keeps_every_column_name_whole():
    from pharmapick.analysis.diagnose import format_table

    report = {
        "all": {"bound_success": 0.95, "success": 0.9, "n": 400},
        "insulin_pen_kit": {"bound_success": 0.5, "success": 0.25, "n": 40},
    }
    header, *rows = format_table(report).splitlines()
    assert header.split() == ["drug", "bound_success", "success", "n"]
    assert rows[1].split() == ["insulin_pen_kit", "0.5", "0.25", "40"]
    assert len({len(line) for line in (header, *rows)}) == 1  # aligned columns
