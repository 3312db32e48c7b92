"""The drug catalogue from the command line.

``python -m pharmapick.catalogue show [catalogue=generated catalogue.split=heldout ...] [png=PATH.png] [json=true]``
prints a summary of the catalogue a run with these overrides uses (SKUs per pack archetype, size, mass and lot
figures, expired lots) and with ``png=`` writes size and mass histograms. ``python -m pharmapick.catalogue check
FILE.yaml`` reads a catalogue YAML (a list of entries as in ``env.catalogue``: name, size_mm [x, y, z],
mass_g, color and label_color [r, g, b] in 0..1, optionally stripe_color, gtin and lots) and says "ok: N drugs"
or, in one line naming the entry, what is wrong with it (exit 1). Each field, its units and ranges: docs/stock.md, "A
catalogue file"; an example: docs/examples/catalogue.yaml.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from pharmapick.validation import asks_for_help


def summary(catalogue, today: str) -> dict:
    """Counts and quantiles of a catalogue: SKUs per archetype (the name's prefix), sizes, masses, lots."""
    sizes = np.array([d.size_mm for d in catalogue.drugs])
    mass = np.array([d.mass_g for d in catalogue.drugs])
    lots = [lot for d in catalogue.drugs for lot in d.lots]
    q = (0.0, 0.05, 0.5, 0.95, 1.0)
    return {
        "skus": len(catalogue),
        "kinds": dict(Counter(d.name.rsplit("_", 1)[0] for d in catalogue.drugs).most_common()),
        "length_mm": np.quantile(sizes[:, 0], q).round(1).tolist(),
        "width_mm": np.quantile(sizes[:, 1], q).round(1).tolist(),
        "height_mm": np.quantile(sizes[:, 2], q).round(1).tolist(),
        "mass_g": np.quantile(mass, q).round(1).tolist(),
        "quantiles": list(q),
        "with_gtin": sum(bool(d.gtin) for d in catalogue.drugs),
        "lots": len(lots),
        "expired_lots": sum(lot.expiry < today for lot in lots),
        "today": today,
    }


def _histograms(catalogue, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = np.array([d.size_mm for d in catalogue.drugs])
    mass = np.array([d.mass_g for d in catalogue.drugs])
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.2))
    for ax, values, label in zip(
        axes,
        (sizes[:, 0], sizes[:, 1], sizes[:, 2], mass),
        ("length (mm)", "width (mm)", "height (mm)", "mass (g)"),
        strict=True,
    ):
        ax.hist(values, bins=40, color="#4477aa")
        ax.set_xlabel(label)
    axes[0].set_ylabel("SKUs")
    fig.suptitle(f"{len(catalogue)} SKUs")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)


def _show(args: list[str]) -> int:
    own = {k: v for k, _, v in (a.partition("=") for a in args) if k in ("png", "json")}
    rest = [a for a in args if a.partition("=")[0] not in own]
    from pharmapick.training.config import compose_config, run_catalogue
    from pharmapick.validation import ConfigError, require_valid

    try:
        cfg = compose_config(rest)
        require_valid(cfg)
        catalogue = run_catalogue(cfg)
    except (ConfigError, ValueError) as err:
        print(f"error: {(str(err).splitlines() or [type(err).__name__])[0]}", file=sys.stderr)
        return 2
    info = summary(catalogue, cfg.catalogue.today)
    info.update(source=cfg.catalogue.source, split=cfg.catalogue.split if cfg.catalogue.source != "paper" else "all")
    if own.get("png"):
        _histograms(catalogue, Path(own["png"]))
        info["png"] = own["png"]
    if own.get("json", "false").lower() in ("1", "true", "yes"):
        print(json.dumps(info))
        return 0
    print(f"{info['skus']} SKUs ({info['source']}, split {info['split']}); {info['with_gtin']} with a GTIN")
    print("  kinds: " + ", ".join(f"{k} {n}" for k, n in info["kinds"].items()))
    for key in ("length_mm", "width_mm", "height_mm", "mass_g"):
        lo, p5, med, p95, hi = info[key]
        print(f"  {key:10s} min {lo:7.1f}  p5 {p5:7.1f}  median {med:7.1f}  p95 {p95:7.1f}  max {hi:7.1f}")
    print(f"  lots {info['lots']}, expired on {info['today']}: {info['expired_lots']}")
    if "png" in info:
        print(f"  histograms: {info['png']}")
    return 0


def _check(args: list[str]) -> int:
    import yaml

    from pharmapick.sim.catalogue import Catalogue

    if len(args) != 1:
        print("error: check takes one catalogue YAML file", file=sys.stderr)
        return 2
    path = Path(args[0])
    try:
        entries = yaml.safe_load(path.read_text())
    except OSError as err:
        print(f"error: {path}: {err.strerror or err}", file=sys.stderr)
        return 1
    except yaml.YAMLError as err:
        print(f"error: {path}: not YAML ({' '.join(str(err).split())[:160]})", file=sys.stderr)
        return 1
    if isinstance(entries, dict) and "catalogue" in entries:
        entries = entries["catalogue"]
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        print(f"error: {path}: must hold a list of drug entries (name, size_mm, mass_g, ...)", file=sys.stderr)
        return 1
    try:
        catalogue = Catalogue.from_config(entries)
    except ValueError as err:
        print(f"error: {path}: {err}", file=sys.stderr)
        return 1
    print(f"ok: {len(catalogue)} drugs, {sum(bool(d.gtin) for d in catalogue.drugs)} with a GTIN")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if args else 2
    command, rest = args[0], args[1:]
    if asks_for_help(rest, __doc__):  # `check --help`, `show --help`: the usage, not a file named --help
        return 0
    if command == "show":
        return _show(rest)
    if command == "check":
        return _check(rest)
    print(f"error: unknown command {command!r}; valid: show, check", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
