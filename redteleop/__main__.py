"""``python -m redteleop``: the command line (``redteleop``)."""

import sys

from .cli import main

sys.exit(main())
