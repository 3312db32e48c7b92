"""``python -m pharmapick.evaluate``: see :mod:`pharmapick.analysis.evaluate` (console script: ``pharmapick-evaluate``).

A shim kept only so the README's short ``-m`` path works; the command itself lives in the analysis package.
"""

import sys

from pharmapick.analysis.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
