"""Replay an episode log: ``python -m pharmapick.replay PATH [--json] [--plot FILE] [--frames DIR]``.

PATH is an ``episodes.mcap`` or a run directory (all its ``episodes*.mcap``, in name order). Files from killed
runs are read up to their last complete chunk. A missing path, a file that is not MCAP, or one cut inside its
header is a one-line error on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from pharmapick.analysis.plots import plot_learning_curve, write_frames
from pharmapick.analysis.summary import format_summary, summarize
from pharmapick.recording.reader import EpisodeRecord, McapReadError, read_episodes, read_log
from pharmapick.validation import Allowed, OneLineParser, checked, path_type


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
    return parser


def _selected(path: Path, count: int, max_frames: int) -> Iterator[EpisodeRecord]:
    """Evenly spaced episodes (first and last included), streamed with their images."""
    wanted = set(np.linspace(0, count - 1, min(max_frames, count)).round().astype(int).tolist()) if count else set()
    for i, ep in enumerate(read_episodes(path, images=True)):
        if i in wanted:
            yield ep


def run(args: argparse.Namespace) -> int:
    """Run the replay for parsed arguments; returns the exit status."""
    log = read_log(args.path, images=False)
    summary = summarize(log, window=args.window)
    outputs: dict[str, object] = {}
    if args.plot is not None:
        outputs["plot"] = str(plot_learning_curve(log.episodes, args.plot, window=args.window))
    if args.frames is not None:
        frames = write_frames(_selected(args.path, len(log.episodes), args.max_frames), args.frames)
        outputs["frames"] = [str(f) for f in frames]
    if args.json:
        print(json.dumps({**summary, **outputs}))
    else:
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
