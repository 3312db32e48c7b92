"""Replay an episode log: ``python -m pharmapick.replay PATH [--json] [--plot FILE] [--frames DIR] [--where K=V]``.

PATH is an ``episodes.mcap`` or a run directory (all its ``episodes*.mcap``, in name order). Files from killed
runs are read up to their last complete chunk. ``--where FIELD=VALUE[,VALUE...]`` keeps only the episodes whose
FIELD is one of the values (``reason``, ``drug``, ``phase``, ``scene``, ``interlock``, ``success``, ``mispick``;
repeat it to require several), and ``--where FIELD<NUMBER`` (``<=``, ``>``, ``>=``, ``=``) compares a number: a
randomization draw (``light_scale<0.7``, ``camera_tilt_deg>1``; :data:`~pharmapick.sim.randomization.DRAW_FIELDS`)
or a measurement (``tilt_deg>5``). The summary, the plot and the frames are then of those episodes alone, e.g.
``--frames DIR --where reason=wrong_drug`` draws the dispensed mis-picks. A missing path, a file that is not MCAP,
one cut inside its header, or a ``--where`` that is not FIELD=VALUE or names an unknown field is a one-line error
on stderr and exit status 2; a filter that matches no episode is one line on stderr and exit status 1.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from pharmapick.analysis.plots import plot_learning_curve, write_frames
from pharmapick.analysis.summary import format_summary, summarize
from pharmapick.recording.reader import EpisodeRecord, McapReadError, read_episodes, read_log
from pharmapick.sim.randomization import DRAW_FIELDS
from pharmapick.validation import Allowed, OneLineParser, checked, path_type

WHERE_FIELDS: dict[str, Callable[[EpisodeRecord], str]] = {
    "reason": lambda ep: str(ep.outcome.get("reason", "")),
    "drug": lambda ep: str(ep.outcome.get("drug", "")),
    "phase": lambda ep: ep.phase,
    "scene": lambda ep: str(ep.outcome.get("scene", "")),
    "interlock": lambda ep: str(ep.outcome.get("interlock", "")),
    "success": lambda ep: str(ep.success).lower(),
    "mispick": lambda ep: str(ep.mispick).lower(),
}
"""What ``--where FIELD=VALUE`` can filter on: field name -> the episode's value as text."""
NUMERIC_FIELDS: dict[str, Callable[[EpisodeRecord], float | None]] = {
    **{name: (lambda ep, n=name: ep.randomization.get(n)) for name in DRAW_FIELDS},
    **{name: (lambda ep, n=name: ep.outcome.get(n)) for name in ("lift_height", "tilt_deg", "force", "held_mass_g")},
}
"""What ``--where FIELD<VALUE`` (and ``<=``, ``>``, ``>=``, ``=``) can compare: the attempt's randomization draws
(``/sim/randomization``) and its outcome's measurements; an episode without the value never matches."""
_COMPARE: dict[str, Callable[[float, float], bool]] = {
    "<=": lambda a, b: a <= b,
    ">=": lambda a, b: a >= b,
    "<": lambda a, b: a < b,
    ">": lambda a, b: a > b,
    "=": lambda a, b: a == b,
}


class Where(NamedTuple):
    """One ``--where`` filter: a field, an operator (``=`` for text fields) and the accepted values or the bound."""

    field: str
    op: str
    values: frozenset[str]
    bound: float = 0.0

    def __str__(self) -> str:
        return f"{self.field}{self.op}{','.join(sorted(self.values))}"

    def passes(self, ep: EpisodeRecord) -> bool:
        if self.field in WHERE_FIELDS:
            return WHERE_FIELDS[self.field](ep) in self.values
        value = NUMERIC_FIELDS[self.field](ep)
        return value is not None and _COMPARE[self.op](float(value), self.bound)


def where_filter(text: str) -> Where:
    """An argparse ``type``: ``FIELD=VALUE[,VALUE...]`` for a text field, ``FIELD<NUMBER`` (``<=``, ``>``, ``>=``,
    ``=``) for a numeric one."""
    match = re.fullmatch(r"\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=|<|>|=)(.*)", text)
    valid = ", ".join([*WHERE_FIELDS, *NUMERIC_FIELDS])
    if match is None or not match.group(3).strip():
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected FIELD=VALUE[,VALUE...] or FIELD<NUMBER, e.g. reason=wrong_drug or light_scale<0.7"
        )
    field, op, rest = match.group(1), match.group(2), match.group(3).strip()
    if field in WHERE_FIELDS:
        accepted = frozenset(v.strip() for v in rest.split(",") if v.strip())
        if op != "=" or not accepted:
            raise argparse.ArgumentTypeError(f"{text!r}: {field} is text: FIELD=VALUE[,VALUE...]")
        return Where(field, op, accepted)
    if field not in NUMERIC_FIELDS:
        raise argparse.ArgumentTypeError(f"{text!r}: unknown field {field!r}; valid: {valid}")
    try:
        bound = float(rest)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: {field} is a number: {field}{op}NUMBER") from None
    if not math.isfinite(bound):
        raise argparse.ArgumentTypeError(f"{text!r}: the bound must be a finite number")
    return Where(field, op, frozenset([rest]), bound)


def matches(ep: EpisodeRecord, filters: Iterable[Where]) -> bool:
    """Whether an episode passes every ``--where`` filter."""
    return all(f.passes(ep) for f in filters)


def _describe(filters: Sequence[Where]) -> str:
    return " ".join(str(f) for f in filters)


def _present(f: Where, episodes: Sequence[EpisodeRecord]) -> str:
    if f.field in WHERE_FIELDS:
        return ", ".join(sorted({WHERE_FIELDS[f.field](ep) for ep in episodes})) or "none"
    values = [v for ep in episodes if (v := NUMERIC_FIELDS[f.field](ep)) is not None]
    return f"{min(values):g} to {max(values):g}" if values else "none"


def _parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="python -m pharmapick.replay", description="Summarise, plot and draw a pharmapick episode log."
    )
    parser.add_argument("path", type=path_type("exists"), help="an episodes.mcap file or a run directory")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the report")
    parser.add_argument(
        "--plot", type=path_type("output_file", ".png"), metavar="FILE", help="write the learning curve PNG here"
    )
    parser.add_argument("--frames", type=path_type("output_dir"), metavar="DIR", help="write annotated frames here")
    count = checked(int, Allowed(ge=1))
    frames = "frames to draw, evenly spaced (default %(default)s)"
    parser.add_argument("--max-frames", type=count, default=20, metavar="N", help=frames)
    window = "rolling success window in episodes (default %(default)s)"
    parser.add_argument("--window", type=count, default=50, metavar="N", help=window)
    where = (
        f"keep only episodes whose FIELD is one of the VALUEs (repeatable; fields: {', '.join(WHERE_FIELDS)}), or "
        f"whose number FIELD<NUMBER (also <=, >, >=, =; fields: {', '.join(NUMERIC_FIELDS)})"
    )
    parser.add_argument(
        "--where", type=where_filter, action="append", default=[], metavar="FIELD=VALUE[,VALUE]", help=where
    )
    return parser


def _selected(path: Path, count: int, max_frames: int, filters=()) -> Iterator[EpisodeRecord]:
    """Evenly spaced episodes among the ``count`` that pass ``filters`` (first and last included), streamed with
    their images."""
    wanted = set(np.linspace(0, count - 1, min(max_frames, count)).round().astype(int).tolist()) if count else set()
    kept = (ep for ep in read_episodes(path, images=True) if matches(ep, filters))
    for i, ep in enumerate(kept):
        if i in wanted:
            yield ep


def run(args: argparse.Namespace) -> int:
    """Run the replay for parsed arguments; returns the exit status."""
    log = read_log(args.path, images=False)
    filters = list(getattr(args, "where", []))
    if filters:
        every = log.episodes
        log.episodes = [ep for ep in every if matches(ep, filters)]
        if not log.episodes:
            present = "; ".join(f"{f.field} values here: {_present(f, every)}" for f in filters)
            where = _describe(filters)
            print(f"no episode matches --where {where} ({len(every)} episodes read; {present})", file=sys.stderr)
            return 1
    summary = summarize(log, window=args.window)
    if filters:
        summary["where"] = _describe(filters)
    outputs: dict[str, object] = {}
    if args.plot is not None:
        outputs["plot"] = str(plot_learning_curve(log.episodes, args.plot, window=args.window))
    if args.frames is not None:
        frames = write_frames(_selected(args.path, len(log.episodes), args.max_frames, filters), args.frames)
        outputs["frames"] = [str(f) for f in frames]
    if args.json:
        print(json.dumps({**summary, **outputs}))
    else:
        if filters:
            print(f"where {summary['where']}: {len(log.episodes)} episodes")
        print(format_summary(summary))
        if "plot" in outputs:
            print(f"learning curve: {outputs['plot']}")
        if "frames" in outputs:
            print(f"frames: {len(outputs['frames'])} PNGs in {args.frames}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; bad input is a one-line message on stderr and exit status 2."""
    args = _parser().parse_or_status(argv)  # bad arguments: one line on stderr, exit status 2
    if isinstance(args, int):
        return args
    try:
        return run(args)
    except McapReadError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
