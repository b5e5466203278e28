"""``python -m flight_state_estimator.params FILE.yaml ...``: regenerate the comments of parameters files
from the schema (``render.annotate``), keeping their values, header comments and notes."""

import sys

from .render import main

sys.exit(main())
