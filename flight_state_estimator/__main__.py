"""`python -m flight_state_estimator` = the `fse` command line."""

import sys

from .cli import main

if __name__ == '__main__':
    sys.exit(main())
