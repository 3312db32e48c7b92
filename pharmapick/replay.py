"""``python -m pharmapick.replay``: see :mod:`pharmapick.analysis.replay` (console script: ``pharmapick-replay``).

A shim kept only so the README's short ``-m`` path works; the command itself lives in the analysis package.
"""

import sys

from pharmapick.analysis.replay import main

if __name__ == "__main__":
    sys.exit(main())
