"""``python -m pharmapick.evaluate``: see :mod:`pharmapick.analysis.evaluate`."""

import sys

from pharmapick.analysis.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
