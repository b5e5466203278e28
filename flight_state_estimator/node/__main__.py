"""`python -m flight_state_estimator.node` = the ``estimator`` executable."""

import sys

from .main import main

if __name__ == '__main__':
    sys.exit(main())
