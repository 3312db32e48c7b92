"""``python -m pharmapick.replay``: see :mod:`pharmapick.analysis.replay`."""

import sys

from pharmapick.analysis.replay import main

if __name__ == "__main__":
    sys.exit(main())
