"""A training run on the generated stock: codes read, dispenses audited once, a resumed run's audit not doubled."""

from __future__ import annotations

import json

import pytest
from train_helpers import TINY, train_in_process

STOCK = [*TINY, "catalogue=generated", "env=identical_pair", "detector=oracle", "trainer.warmup_attempts=32"]


def test_a_run_on_the_generated_stock_audits_every_dispense_once(tmp_path):
    result = train_in_process(tmp_path / "run", STOCK)
    assert result.attempts == 32
    lines = (tmp_path / "run" / "audit.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines]
    assert records, "random grasps on two packs dispense some"
    for r in records:
        assert len(r["gtin"]) == 14 and len(r["serial"]) == 12 and r["batch"] and r["expiry"] >= "2026-12-18"
        assert r["expired"] is False and r["fefo"] in (-1, 0, 1, 2)
    assert len({r["serial"] for r in records}) == len(records)  # a serial is dispensed once
    episodes = [r["episode"] for r in records]
    assert episodes == sorted(episodes) and max(episodes) < 32
    # Resuming from the checkpoint at 16 attempts drops the audit's later records before writing them again.
    from pharmapick.training.episode_records import AuditLog

    AuditLog(tmp_path / "run", resume_attempts=16)
    kept = [json.loads(line) for line in (tmp_path / "run" / "audit.jsonl").read_text().splitlines()]
    assert kept == [r for r in records if r["episode"] < 16]


def test_a_lifted_wrong_pack_is_recorded_with_its_own_identity():
    """A caught mis-pick lifts a pack of another SKU: its lot indexes that SKU's lots, not the requested one's (an
    evaluation crashed on exactly this in a tote)."""
    import torch
    from tensordict import TensorDict

    from pharmapick.sim.catalogue import Catalogue, DrugSpec, Lot
    from pharmapick.training.episode_records import dispense_records, lifted_pack

    one = DrugSpec(
        "one", (90, 50, 20), 30, (0.9,) * 3, (0.2,) * 3, gtin="4000000000013", lots=(Lot("A1", "2027-01-01"),)
    )
    lots = (Lot("B1", "2027-01-01"), Lot("B2", "2027-06-01"), Lot("B3", "2028-01-01"))
    two = DrugSpec("two", (90, 50, 20), 60, (0.9,) * 3, (0.2,) * 3, gtin="4000000000020", lots=lots)
    outcome = TensorDict(
        success=torch.tensor([False]),
        serial=torch.tensor([123]),
        lifted_slot=torch.tensor([1]),
        lot=torch.tensor([2]),
        fefo=torch.tensor([-1]),
        expired=torch.tensor([False]),
    )
    td = TensorDict({"target_drug": torch.tensor([0]), "box_drug": torch.tensor([0, 1]), "next": {"outcome": outcome}})
    pack = lifted_pack(td, Catalogue((one, two)))
    assert pack["drug"] == "two" and pack["batch"] == "B3" and pack["gtin"] == "04000000000020"
    assert pack["serial"] == "000000000123"
    assert dispense_records(td.unsqueeze(0), Catalogue((one, two)), phase="eval", first_episode=0, step=0) == []


@pytest.mark.slow
def test_a_tote_run_records_every_attempt(tmp_path):
    """A tiny run in the tote with every attempt recorded (codes read, packs scanned, identities in the MCAP)."""
    from pharmapick.recording.reader import read_episodes

    args = [*TINY, "catalogue=generated", "env=tote", "detector=oracle", "env.scene.n_boxes=12"]
    result = train_in_process(tmp_path / "run", args)
    assert result.attempts == 32
    episodes = list(read_episodes(tmp_path / "run" / "episodes.mcap"))
    assert len(episodes) >= 32
    for e in episodes:
        pack = e.outcome.get("pack")
        if pack is not None:
            assert len(pack["gtin"]) == 14 and len(pack["serial"]) == 12
