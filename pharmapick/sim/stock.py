"""A pharmacy's stock: a generated catalogue of SKUs with GTINs and lots, and its fixed train / held-out split.

``catalogue=generated`` (Hydra group; ``catalogue=paper`` is the 10 hand-written drugs) draws ``n_skus`` packs from
:data:`ARCHETYPES`, the kinds of pack a pharmacy stocks, each a range of box sizes (mm, lying flat: length >= width,
height the smallest side) and a range of densities (kg/m^3: cartons are mostly air around blisters, bottles or
tubes). Every SKU gets its own label art, a GTIN-13 and 1-4 stock lots (batch, expiry); a few lots are past their
expiry on :attr:`CatalogueConfig.today`. Everything is fixed by ``seed``: the same catalogue on every machine.

The split is fixed by ``seed`` too: a seeded permutation puts ``heldout_fraction`` of the SKUs in ``heldout`` and
the rest in ``train``. Detectors and policies are trained on ``train`` only; ``heldout`` SKUs are for evaluation.

Sizes: eye-drop cartons ~15 x 30 x 60 mm up to multipacks ~80 x 120 x 200 mm; blister cartons are the most common
and under 25 mm high (as in e.g. the German market, where most prescription packs are blister cartons of N1-N3 size).
"""

from __future__ import annotations

import datetime as _dt
import functools
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from pharmapick.gs1 import make_gtin
from pharmapick.sim.catalogue import DEFAULT_CATALOGUE, Catalogue, DrugSpec, Lot
from pharmapick.validation import Violation, setting

CATALOGUE_SOURCES = ("paper", "generated")
SPLITS = ("all", "train", "heldout")


@dataclass(frozen=True)
class Archetype:
    """One kind of pack: its share of the SKUs, size ranges (mm) and density range (kg/m^3)."""

    name: str
    share: float
    length_mm: tuple[float, float]
    width_mm: tuple[float, float]
    height_mm: tuple[float, float]
    density: tuple[float, float]


ARCHETYPES: tuple[Archetype, ...] = (
    Archetype("blister", 0.50, (85, 140), (45, 80), (12, 25), (180, 420)),
    Archetype("bottle", 0.14, (60, 110), (40, 65), (35, 60), (300, 700)),
    Archetype("small", 0.14, (50, 75), (25, 40), (15, 25), (150, 400)),
    Archetype("tube", 0.10, (120, 190), (30, 48), (25, 40), (200, 450)),
    Archetype("multipack", 0.06, (130, 200), (80, 120), (50, 80), (120, 300)),
    Archetype("sachet", 0.06, (90, 130), (60, 90), (30, 55), (150, 350)),
)
"""The kinds of pack, their shares and ranges (a pack's mass is its volume x a density from the range, then kept in
5-500 g)."""
MASS_RANGE_G = (5.0, 500.0)
GTIN_PREFIX = "40"
"""A GS1 company prefix for generated GTINs (40-44: GS1 Germany); the item numbers follow the SKU index."""


@dataclass
class CatalogueConfig:
    """Which drugs exist (group ``catalogue``): the paper's 10, or a generated stock and which part of it is used."""

    source: str = setting("paper", choices=CATALOGUE_SOURCES)
    """paper: the 10 hand-written drugs (an ``env.catalogue`` list, when a scene gives one, replaces them);
    generated: ``n_skus`` SKUs drawn from the pack archetypes (pharmapick/sim/stock.py)."""
    n_skus: int = setting(2000, ge=5, le=100_000)
    """generated: SKUs in the whole catalogue (train and held-out together)."""
    seed: int = setting(0, ge=0)
    """generated: fixes the SKUs, their art, GTINs, lots and the split."""
    split: str = setting("train", choices=SPLITS)
    """generated: train (1 - heldout_fraction of the SKUs: what training sees), heldout (the rest: evaluation only)
    or all."""
    heldout_fraction: float = setting(0.2, gt=0, lt=1)
    """generated: the share of SKUs held out."""
    today: str = "2026-12-18"
    """The dispensing date (ISO): a lot expiring before it is expired and is never dispensed."""
    expired_fraction: float = setting(0.05, ge=0, le=1)
    """generated: the share of lots that expired before ``today``."""

    def constraints(self) -> Iterator[Violation]:
        """``today`` is an ISO date."""
        try:
            _dt.date.fromisoformat(str(self.today))
        except ValueError:
            yield Violation("today", self.today, "must be an ISO date, YYYY-MM-DD")


def _art(rng: np.random.Generator) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """A SKU's base, label and stripe colours: most pharmacy cartons are white or pale with a coloured panel."""
    if rng.random() < 0.6:
        base = 0.82 + 0.16 * rng.random(3)
    else:
        base = rng.uniform(0.15, 0.95, 3)
    hue = rng.uniform(0.0, 1.0, 3)
    label = np.clip(hue / max(hue.max(), 1e-6) * rng.uniform(0.45, 0.95), 0.03, 0.97)
    stripe = rng.uniform(0.05, 0.9, 3) if rng.random() < 0.5 else np.full(3, rng.uniform(0.05, 0.25))
    return tuple(map(float, base.round(3))), tuple(map(float, label.round(3))), tuple(map(float, stripe.round(3)))


def _lots(rng: np.random.Generator, today: _dt.date, expired_fraction: float, sku: int) -> tuple[Lot, ...]:
    """1-4 lots, each with its batch code and expiry: a share of them expired, the rest 1-36 months ahead."""
    lots = []
    for k in range(int(rng.integers(1, 5))):
        if rng.random() < expired_fraction:
            days = -int(rng.integers(1, 240))
        else:
            days = int(rng.integers(30, 1100))
        expiry = (today + _dt.timedelta(days=days)).isoformat()
        letters = "".join(chr(65 + int(c)) for c in rng.integers(0, 26, 2))
        lots.append(Lot(batch=f"{letters}{sku % 10000:04d}{k}", expiry=expiry))
    return tuple(lots)


def generate(n_skus: int, seed: int = 0, today: str = "2026-12-18", expired_fraction: float = 0.05) -> Catalogue:
    """The whole generated catalogue: ``n_skus`` SKUs fixed by ``seed`` (see :data:`ARCHETYPES`)."""
    rng = np.random.default_rng([seed, 0x570C])
    day = _dt.date.fromisoformat(today)
    shares = np.array([a.share for a in ARCHETYPES])
    kinds = rng.choice(len(ARCHETYPES), size=n_skus, p=shares / shares.sum())
    drugs = []
    for i, k in enumerate(kinds):
        a = ARCHETYPES[int(k)]
        dims = [rng.uniform(*a.length_mm), rng.uniform(*a.width_mm), rng.uniform(*a.height_mm)]
        dims = sorted(dims[:2], reverse=True) + [min(dims[2], min(dims[:2]))]
        size = tuple(float(round(v, 1)) for v in dims)
        volume_m3 = size[0] * size[1] * size[2] * 1e-9
        mass = float(np.clip(volume_m3 * rng.uniform(*a.density) * 1000.0, *MASS_RANGE_G))
        base, label, stripe = _art(rng)
        drugs.append(
            DrugSpec(
                name=f"{a.name}_{i:05d}",
                size_mm=size,
                mass_g=round(mass, 1),
                color=base,
                label_color=label,
                stripe_color=stripe,
                gtin=make_gtin(GTIN_PREFIX, 10_000_000 * (seed % 1000) + i + 1),
                lots=_lots(rng, day, expired_fraction, i),
            )
        )
    return Catalogue(tuple(drugs))


def split_indices(n_skus: int, seed: int, heldout_fraction: float) -> dict[str, np.ndarray]:
    """Catalogue indices of each split (sorted): a seeded permutation, the first ``heldout_fraction`` held out."""
    order = np.random.default_rng([seed, 0x5B17]).permutation(n_skus)
    n_held = max(1, int(round(heldout_fraction * n_skus)))
    return {"heldout": np.sort(order[:n_held]), "train": np.sort(order[n_held:]), "all": np.arange(n_skus)}


@functools.lru_cache(maxsize=16)
def _generated(n_skus: int, seed: int, split: str, heldout_fraction: float, today: str, expired: float) -> Catalogue:
    whole = generate(n_skus, seed, today, expired)
    keep = split_indices(n_skus, seed, heldout_fraction)[split]
    return Catalogue(tuple(whole.drugs[i] for i in keep))


def make_catalogue(cfg: CatalogueConfig | dict | None, entries: list | None = None) -> Catalogue:
    """The catalogue a run uses: ``entries`` (a scene's explicit list) when given, else ``cfg``'s source."""
    if entries is not None:
        return Catalogue.from_config(entries)
    if cfg is None:
        return Catalogue()
    if isinstance(cfg, dict):
        cfg = CatalogueConfig(**cfg)
    if cfg.source == "paper":
        return Catalogue(DEFAULT_CATALOGUE)
    return _generated(
        int(cfg.n_skus),
        int(cfg.seed),
        cfg.split,
        float(cfg.heldout_fraction),
        str(cfg.today),
        float(cfg.expired_fraction),
    )
