"""``python -m pharmapick.compare``: see :mod:`pharmapick.analysis.compare` (console script: ``pharmapick-compare``).

A shim kept only so the README's short ``-m`` path works; the command itself lives in the analysis package.
"""

import sys

from pharmapick.analysis.compare import main

if __name__ == "__main__":
    sys.exit(main())
