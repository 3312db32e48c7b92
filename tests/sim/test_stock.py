"""The generated catalogue, GS1 codes and the tote scene: numbers, splits and one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

from pharmapick.gs1 import PackCode, check_digit, datamatrix, gtin_problem, make_gtin, read_codes
from pharmapick.sim.catalogue import Catalogue
from pharmapick.sim.scenes import make_scene, sample_placement, uncovered_slots
from pharmapick.sim.stock import ARCHETYPES, CatalogueConfig, generate, make_catalogue, split_indices


def test_gtin_check_digits_follow_gs1():
    # GS1's own worked example: 629104150021 -> check digit 3.
    assert check_digit("629104150021") == 3
    assert gtin_problem("6291041500213") is None
    assert "check digit" in gtin_problem("6291041500214")
    assert "digits" in gtin_problem("62910415002")
    assert gtin_problem(make_gtin("40", 17)) is None


def test_a_pack_code_round_trips_through_a_real_datamatrix():
    code = PackCode(make_gtin("40", 17).zfill(14), "2027-05-31", "AB12345", "123456789012")
    symbol = datamatrix(code)
    assert symbol.shape == (24, 24)  # 22 x 22 modules and a one-module quiet zone
    big = np.kron(np.pad(symbol, 4, constant_values=255), np.ones((3, 3), np.uint8))
    assert read_codes(big) == [code]
    assert code.element_string() == f"(01){code.gtin}(17)270531(10)AB12345(21)123456789012"
    assert code.expired("2027-06-01") and not code.expired("2027-05-31")
    assert read_codes(np.full((60, 60), 255, np.uint8)) == []


def test_the_generated_catalogue_is_fixed_by_its_seed_and_plausible():
    a, b = generate(400, seed=3), generate(400, seed=3)
    assert a.drugs == b.drugs
    assert generate(400, seed=4).drugs != a.drugs
    sizes = np.array([d.size_mm for d in a.drugs])
    assert (sizes[:, 0] >= sizes[:, 1]).all() and (sizes[:, 2] <= sizes[:, 1]).all()
    assert 12.0 <= sizes[:, 2].min() and sizes[:, 0].max() <= 200.0
    mass = np.array([d.mass_g for d in a.drugs])
    assert 5.0 <= mass.min() and mass.max() <= 500.0
    kinds = {d.name.rsplit("_", 1)[0] for d in a.drugs}
    assert kinds == {k.name for k in ARCHETYPES}
    assert a.coded and len({d.gtin for d in a.drugs}) == 400
    lots = [lot for d in a.drugs for lot in d.lots]
    expired = sum(lot.expiry < "2026-12-18" for lot in lots) / len(lots)
    assert 0.02 < expired < 0.09  # expired_fraction 0.05


def test_the_split_is_disjoint_and_fixed():
    split = split_indices(2000, seed=0, heldout_fraction=0.2)
    assert len(split["heldout"]) == 400 and len(split["train"]) == 1600
    assert not set(split["heldout"]) & set(split["train"])
    train = make_catalogue(CatalogueConfig(source="generated", split="train"))
    held = make_catalogue(CatalogueConfig(source="generated", split="heldout"))
    assert not set(train.names) & set(held.names)
    assert held.by_gtin(held[5].gtin) == 5 and train.by_gtin(held[5].gtin) is None
    assert len(make_catalogue(CatalogueConfig())) == 10  # paper


ENTRY = {"name": "a", "size_mm": [85, 45, 22], "mass_g": 35, "color": [0.8, 0.9, 0.9], "label_color": [0.6, 0.1, 0.5]}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"gtin": "4000000000014", "lots": [{"batch": "A1", "expiry": "2027-01-01"}]}, "check digit 4, expected 3"),
        ({"gtin": "4000000000013"}, "needs at least one lot"),
        ({"gtin": "4000000000013", "lots": [{"batch": "A 1", "expiry": "2027-01-01"}]}, "no spaces"),
        ({"gtin": "4000000000013", "lots": [{"batch": "A1", "expiry": "2027-13-01"}]}, "is not YYYY-MM-DD"),
        ({"size_mm": [85, 45, 2]}, "outside [10.0, 250.0] mm"),
        ({"mass_g": 4000}, "denser than any boxed medicine"),
    ],
)
def test_a_bad_catalogue_entry_is_one_line_naming_it(change, message):
    with pytest.raises(ValueError, match=r"drug (entry )?'a'") as err:
        Catalogue.from_config([{**ENTRY, **change}])
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_duplicate_gtin_names_both_drugs():
    lots = [{"batch": "A1", "expiry": "2027-01-01"}]
    entries = [
        {**ENTRY, "gtin": "4000000000013", "lots": lots},
        {**ENTRY, "name": "b", "gtin": "04000000000013", "lots": lots},
    ]
    with pytest.raises(ValueError, match="drug 'b': GTIN 04000000000013 already belongs to drug 'a'"):
        Catalogue.from_config(entries)


def test_tote_layouts_fill_the_tote_in_layers():
    catalogue = make_catalogue(CatalogueConfig(source="generated"))
    cfg = make_scene("tote")
    inner = np.array(cfg.tote_size) / 2
    stacked, skus = [], []
    for episode in range(40):
        p = sample_placement(cfg, catalogue, np.random.default_rng([0, episode]), table_z=0.8)
        sizes = np.array([catalogue[d].size_m for d in p.drugs])
        assert (np.abs(p.positions[:, :2]) < inner).all()
        assert p.target_slot in uncovered_slots(p.positions, sizes, p.yaws)
        stacked.append(sum(p.stacked))
        skus.append(len(set(p.drugs)))
    assert 4 <= np.mean(stacked) <= 20  # packs on packs, not a single layer nor a heap
    assert max(skus) <= cfg.skus_per_tote and np.mean(skus) > 5  # several packs per SKU


def test_the_catalogue_command_shows_and_checks(capsys, tmp_path):
    from pharmapick.catalogue import main

    assert main(["show", "catalogue=generated", "catalogue.split=heldout", "json=true"]) == 0
    info = __import__("json").loads(capsys.readouterr().out)
    assert info["skus"] == 400 and info["with_gtin"] == 400 and info["split"] == "heldout"
    bad = tmp_path / "bad.yaml"
    entry = "{name: a, size_mm: [85, 45, 22], mass_g: 35, color: [0.8, 0.9, 0.9], label_color: [0.6, 0.1, 0.5], "
    bad.write_text("- " + entry + 'gtin: "4000000000014", lots: [{batch: A1, expiry: 2027-01-01}]}\n')
    assert main(["check", str(bad)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.endswith("drug 'a': GTIN '4000000000014' has check digit 4, expected 3") and "\n" not in err
    assert main(["check", str(tmp_path / "missing.yaml")]) == 1
    assert main(["show", "catalogue.split=nope"]) == 2


def test_the_shipped_catalogue_file_checks_and_its_page_names_every_key(capsys):
    """docs/examples/catalogue.yaml is a valid catalogue that uses every key, and docs/stock.md's table of keys is
    exactly the keys an entry may have (:data:`DRUG_FIELDS`)."""
    import re
    from pathlib import Path

    import yaml

    from pharmapick.catalogue import main
    from pharmapick.sim.catalogue import DRUG_FIELDS

    docs = Path(__file__).resolve().parents[2] / "docs"
    example = docs / "examples" / "catalogue.yaml"
    assert main(["check", str(example)]) == 0
    assert capsys.readouterr().out.strip() == "ok: 2 drugs, 1 with a GTIN"
    entries = yaml.safe_load(example.read_text())["catalogue"]
    assert set().union(*entries) == set(DRUG_FIELDS)
    catalogue = Catalogue.from_config(entries)
    assert catalogue.drugs[1].lots[0].expiry == "2027-06-30" and catalogue.drugs[1].gtin == "4000000000013"
    page = (docs / "stock.md").read_text()
    section = page.split("### A catalogue file", 1)[1].split("\n#", 1)[0]
    assert re.findall(r"^\| `(\w+)` \|", section, re.M) == list(DRUG_FIELDS)
