"""``python -m pharmapick.bench env|perception|learner|disk [--json] ...``: the project's speed and disk benchmarks."""

from __future__ import annotations

import argparse
import json
import sys

from pharmapick.bench import disk as disk_bench
from pharmapick.bench import env as env_bench
from pharmapick.bench import learner as learner_bench
from pharmapick.bench import perception as perception_bench

BENCHES = {"env": env_bench, "perception": perception_bench, "learner": learner_bench, "disk": disk_bench}


def main(argv: list[str] | None = None) -> int:
    """Parse the command line, run one benchmark, print its figures."""
    parser = argparse.ArgumentParser(prog="python -m pharmapick.bench", description=__doc__)
    sub = parser.add_subparsers(dest="bench", required=True, metavar="{" + ",".join(BENCHES) + "}")
    for name, mod in BENCHES.items():
        p = sub.add_parser(name, help=(mod.__doc__ or "").splitlines()[0])
        p.add_argument("--json", action="store_true", help="print one JSON object")
        mod.add_arguments(p)
    args = parser.parse_args(argv)
    result = BENCHES[args.bench].run(args)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>28}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
