"""The drug catalogue: boxed medicines with their size, mass and printed-label colours.

Sizes are given in millimetres and masses in grams, as on a pharmacy's master data sheet; the simulation
converts them to SI units. Every box has a base colour and a label colour: the label is a printed panel on the
top face (and a stripe along it), so the overhead RGB image has edges inside a box as real packs do.
"""

from __future__ import annotations

import datetime as _dt
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from pharmapick.gs1 import gtin_problem

# Physical plausibility limits for a boxed medicine a suction picker handles (mm, g).
MIN_SIDE_MM = 10.0
MAX_SIDE_MM = 250.0
MAX_MASS_G = 5000.0
DRUG_FIELDS = ("name", "size_mm", "mass_g", "color", "label_color", "stripe_color", "gtin", "lots")
"""The keys of a catalogue entry (a scene's ``catalogue:`` list, a file for ``catalogue check``); docs/stock.md's
"A catalogue file" describes each, docs/examples/catalogue.yaml is one."""


@dataclass(frozen=True)
class Lot:
    """One stock lot of a SKU: its batch code and expiry date (ISO ``YYYY-MM-DD``), as printed in the pack's code."""

    batch: str
    expiry: str


@dataclass(frozen=True)
class DrugSpec:
    """One boxed drug (a SKU): name, box size (length >= width, height) in mm, mass in g, label colours (RGB 0-1),
    and where it carries a GS1 DataMatrix its GTIN and the lots in stock (``gtin`` empty: no code printed)."""

    name: str
    size_mm: tuple[float, float, float]
    mass_g: float
    color: tuple[float, float, float]
    label_color: tuple[float, float, float]
    stripe_color: tuple[float, float, float] = (0.1, 0.1, 0.1)
    gtin: str = ""
    lots: tuple[Lot, ...] = ()

    @property
    def size_m(self) -> tuple[float, float, float]:
        """Full box size (x length, y width, z height) in metres."""
        return tuple(s / 1000.0 for s in self.size_mm)  # type: ignore[return-value]

    @property
    def mass_kg(self) -> float:
        """Mass in kilograms."""
        return self.mass_g / 1000.0

    def validate(self) -> None:
        """Raise ValueError when the size, mass or colours are physically impossible."""
        if len(self.size_mm) != 3:
            raise ValueError(f"drug {self.name!r}: size_mm must have 3 entries (length, width, height)")
        for s in self.size_mm:
            if not (MIN_SIDE_MM <= float(s) <= MAX_SIDE_MM):
                raise ValueError(f"drug {self.name!r}: box side {s} mm outside [{MIN_SIDE_MM}, {MAX_SIDE_MM}] mm")
        if not (0.0 < float(self.mass_g) <= MAX_MASS_G):
            raise ValueError(f"drug {self.name!r}: mass {self.mass_g} g outside (0, {MAX_MASS_G}] g")
        density = self.mass_kg / (self.size_m[0] * self.size_m[1] * self.size_m[2])
        if density > 5000.0:
            raise ValueError(
                f"drug {self.name!r}: {self.mass_g} g in a {self.size_mm} mm box is {density:.0f} kg/m^3, "
                "denser than any boxed medicine (max 5000 kg/m^3)"
            )
        for c in (*self.color, *self.label_color, *self.stripe_color):
            if not 0.0 <= float(c) <= 1.0:
                raise ValueError(f"drug {self.name!r}: colour components must be in [0, 1]")
        if self.gtin:
            problem = gtin_problem(self.gtin)
            if problem:
                raise ValueError(f"drug {self.name!r}: {problem}")
            if not self.lots:
                raise ValueError(f"drug {self.name!r}: a drug with a GTIN needs at least one lot (batch, expiry)")
        elif self.lots:
            raise ValueError(f"drug {self.name!r}: lots need a GTIN to be printed with")
        batches = [lot.batch for lot in self.lots]
        if len(set(batches)) != len(batches):
            raise ValueError(
                f"drug {self.name!r}: duplicate batch codes {sorted({b for b in batches if batches.count(b) > 1})}"
            )
        for lot in self.lots:
            if (
                not (1 <= len(lot.batch) <= 20)
                or not lot.batch.isascii()
                or not lot.batch.isprintable()
                or " " in lot.batch
            ):
                raise ValueError(
                    f"drug {self.name!r}: batch {lot.batch!r} must be 1-20 printable characters, no spaces"
                )
            try:
                _dt.date.fromisoformat(lot.expiry)
            except (TypeError, ValueError):
                raise ValueError(
                    f"drug {self.name!r}: lot {lot.batch!r} expiry {lot.expiry!r} is not YYYY-MM-DD"
                ) from None


DEFAULT_CATALOGUE: tuple[DrugSpec, ...] = (
    DrugSpec("paracetamol_500", (95.0, 50.0, 20.0), 30.0, (0.92, 0.92, 0.95), (0.85, 0.10, 0.10)),
    DrugSpec("ibuprofen_400", (100.0, 55.0, 25.0), 40.0, (0.95, 0.75, 0.10), (0.10, 0.20, 0.70)),
    DrugSpec("amoxicillin_250", (110.0, 60.0, 30.0), 60.0, (0.20, 0.55, 0.85), (0.95, 0.95, 0.95)),
    DrugSpec("omeprazole_20", (80.0, 40.0, 20.0), 25.0, (0.55, 0.20, 0.60), (0.95, 0.85, 0.20)),
    DrugSpec("metformin_850", (120.0, 65.0, 35.0), 110.0, (0.15, 0.60, 0.30), (0.85, 0.45, 0.65)),
    DrugSpec("atorvastatin_10", (70.0, 35.0, 18.0), 20.0, (0.95, 0.55, 0.20), (0.20, 0.20, 0.25)),
    DrugSpec("insulin_pen_kit", (130.0, 70.0, 40.0), 150.0, (0.85, 0.85, 0.90), (0.10, 0.50, 0.45)),
    DrugSpec("eye_drops_5ml", (50.0, 30.0, 15.0), 15.0, (0.90, 0.35, 0.55), (0.45, 0.80, 0.45)),
    DrugSpec("salbutamol_inhaler", (90.0, 45.0, 38.0), 45.0, (0.35, 0.35, 0.40), (0.30, 0.75, 0.95)),
    DrugSpec("vitamin_d3", (60.0, 40.0, 25.0), 30.0, (0.98, 0.90, 0.60), (0.80, 0.40, 0.05)),
)


@dataclass
class Catalogue:
    """An ordered collection of drugs; a drug's index here is its id in observations and logs."""

    drugs: tuple[DrugSpec, ...] = field(default_factory=lambda: DEFAULT_CATALOGUE)

    def __post_init__(self) -> None:
        names = [d.name for d in self.drugs]
        if not names:
            raise ValueError("the drug catalogue is empty")
        dupes = sorted(n for n, k in Counter(names).items() if k > 1)
        if dupes:
            raise ValueError(f"duplicate drug names in the catalogue: {dupes}")
        owner: dict[str, str] = {}
        for d in self.drugs:
            d.validate()
            if d.gtin:
                first = owner.setdefault(d.gtin.zfill(14), d.name)
                if first != d.name:
                    raise ValueError(
                        f"drug {d.name!r}: GTIN {d.gtin} already belongs to drug {first!r} (a GTIN names one SKU)"
                    )
        self._index = {n: i for i, n in enumerate(names)}
        self._by_gtin = {d.gtin.zfill(14): i for i, d in enumerate(self.drugs) if d.gtin}

    def __len__(self) -> int:
        return len(self.drugs)

    def __getitem__(self, i: int) -> DrugSpec:
        return self.drugs[i]

    @property
    def names(self) -> list[str]:
        """Drug names in catalogue order."""
        return [d.name for d in self.drugs]

    def index(self, name: str) -> int:
        """Catalogue index of `name`; an unknown name is a ValueError listing the valid names."""
        try:
            return self._index[name]
        except KeyError:
            shown = self.names if len(self) <= 30 else [*self.names[:30], f"... ({len(self)} in all)"]
            raise ValueError(f"unknown drug {name!r}; valid drugs: {', '.join(shown)}") from None

    def by_gtin(self, gtin: str) -> int | None:
        """Catalogue index of the drug with this GTIN (any of its 8-14 digit forms), or None."""
        return self._by_gtin.get(str(gtin).zfill(14))

    @property
    def coded(self) -> bool:
        """Every drug carries a GTIN and lots: packs can be printed with, and identified by, their DataMatrix."""
        return all(d.gtin for d in self.drugs)

    def indices(self, names: Iterable[str] | None) -> list[int]:
        """Indices for `names` (all drugs when None)."""
        if names is None:
            return list(range(len(self.drugs)))
        return [self.index(n) for n in names]

    @classmethod
    def from_config(cls, entries: Sequence[dict] | None) -> Catalogue:
        """Build from a list of dicts (Hydra config); None gives the default catalogue."""
        if entries is None:
            return cls()
        drugs = []
        for e in entries:
            e = dict(e)
            unknown = set(e) - set(DRUG_FIELDS)
            if unknown:
                raise ValueError(f"drug entry {e.get('name')!r}: unknown fields {sorted(unknown)}")
            try:
                drugs.append(
                    DrugSpec(
                        name=str(e["name"]),
                        size_mm=tuple(float(s) for s in e["size_mm"]),
                        mass_g=float(e["mass_g"]),
                        color=tuple(float(c) for c in e["color"]),
                        label_color=tuple(float(c) for c in e["label_color"]),
                        stripe_color=tuple(float(c) for c in e.get("stripe_color", (0.1, 0.1, 0.1))),
                        gtin=str(e.get("gtin") or ""),
                        lots=tuple(Lot(str(lot["batch"]), str(lot["expiry"])) for lot in e.get("lots") or ()),
                    )
                )
            except KeyError as err:
                raise ValueError(f"drug entry {e.get('name')!r} is missing field {err}") from None
            except (TypeError, ValueError) as err:
                raise ValueError(f"drug entry {e.get('name')!r}: {err}") from None
        return cls(tuple(drugs))
