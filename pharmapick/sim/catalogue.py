"""The drug catalogue: boxed medicines with their size, mass and printed-label colours.

Sizes are given in millimetres and masses in grams, as on a pharmacy's master data sheet; the simulation
converts them to SI units. Every box has a base colour and a label colour: the label is a printed panel on the
top face (and a stripe along it), so the overhead RGB image has edges inside a box as real packs do.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

# Physical plausibility limits for a boxed medicine a suction picker handles (mm, g).
MIN_SIDE_MM = 10.0
MAX_SIDE_MM = 250.0
MAX_MASS_G = 5000.0


@dataclass(frozen=True)
class DrugSpec:
    """One boxed drug: name, box size (length >= width, height) in mm, mass in g, label colours (RGB 0-1)."""

    name: str
    size_mm: tuple[float, float, float]
    mass_g: float
    color: tuple[float, float, float]
    label_color: tuple[float, float, float]
    stripe_color: tuple[float, float, float] = (0.1, 0.1, 0.1)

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
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"duplicate drug names in the catalogue: {dupes}")
        for d in self.drugs:
            d.validate()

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
            return self.names.index(name)
        except ValueError:
            raise ValueError(f"unknown drug {name!r}; valid drugs: {', '.join(self.names)}") from None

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
            unknown = set(e) - {"name", "size_mm", "mass_g", "color", "label_color", "stripe_color"}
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
                    )
                )
            except KeyError as err:
                raise ValueError(f"drug entry {e.get('name')!r} is missing field {err}") from None
        return cls(tuple(drugs))
