"""Benchmarks: ``python -m pharmapick.bench NAME`` (:mod:`pharmapick.bench.__main__`)."""

from __future__ import annotations

import sys
import time

__all__ = ["stage"]

_START = time.perf_counter()


def stage(message: str) -> None:
    """One progress line on stderr for a long benchmark's next stage (the figures go to stdout)."""
    print(f"[bench {time.perf_counter() - _START:6.1f} s] {message}", file=sys.stderr, flush=True)
