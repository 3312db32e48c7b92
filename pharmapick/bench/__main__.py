"""``python -m pharmapick.bench env|physics|perception|detector|learner|collect|disk|codes|identity|appearance|deploy|
calibration|serve [--json] ...``: speed, accuracy, disk, printed-code reads, the pack identity chooses, identity by
appearance, the planner's latency, the camera calibration's error, the server under load.

Each benchmark module has ``add_arguments`` (options whose defaults and ranges are the config fields'), ``check``
(rules between options, the same as train.py's; one line and exit status 2 before any work) and ``run``.
"""

from __future__ import annotations

import json
import sys

from pharmapick.bench import appearance as appearance_bench
from pharmapick.bench import calibration as calibration_bench
from pharmapick.bench import codes as codes_bench
from pharmapick.bench import collect as collect_bench
from pharmapick.bench import deploy as deploy_bench
from pharmapick.bench import detector as detector_bench
from pharmapick.bench import disk as disk_bench
from pharmapick.bench import env as env_bench
from pharmapick.bench import identity as identity_bench
from pharmapick.bench import learner as learner_bench
from pharmapick.bench import perception as perception_bench
from pharmapick.bench import physics as physics_bench
from pharmapick.bench import serve as serve_bench
from pharmapick.validation import OneLineParser

BENCHES = {
    "env": env_bench,
    "physics": physics_bench,
    "perception": perception_bench,
    "detector": detector_bench,
    "learner": learner_bench,
    "collect": collect_bench,
    "disk": disk_bench,
    "codes": codes_bench,
    "identity": identity_bench,
    "appearance": appearance_bench,
    "deploy": deploy_bench,
    "calibration": calibration_bench,
    "serve": serve_bench,
}


def main(argv: list[str] | None = None) -> int:
    """Parse the command line, run one benchmark, print its figures; bad arguments are one line, exit status 2."""
    parser = OneLineParser(prog="python -m pharmapick.bench", description=__doc__)
    sub = parser.add_subparsers(dest="bench", required=True, metavar="{" + ",".join(BENCHES) + "}")
    for name, mod in BENCHES.items():
        p = sub.add_parser(name, help=(mod.__doc__ or "").splitlines()[0])
        p.add_argument("--json", action="store_true", help="print one JSON object")
        mod.add_arguments(p)
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    problem = BENCHES[args.bench].check(args)  # rules between options, before any work
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    import torchrl  # noqa: F401  (its console handler exists from its import on)

    from pharmapick.training.run_outputs import plain_library_logs

    plain_library_logs()  # TorchRL's INFO lines without colour codes where stdout is not a terminal, as in train
    result = BENCHES[args.bench].run(args)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>28}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
