"""``python -m planners``: the ``planners`` command (`planners.cli`)."""

import sys

from planners.cli import main

sys.exit(main())
