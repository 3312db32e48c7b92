"""``python -m pharmapick.compare``: see :mod:`pharmapick.analysis.compare`."""

import sys

from pharmapick.analysis.compare import main

if __name__ == "__main__":
    sys.exit(main())
