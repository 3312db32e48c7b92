"""A training run on the generated stock: codes read, dispenses audited once, a resumed run's audit not doubled."""

from __future__ import annotations

import json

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
