"""``python -m planners``: the ``planners`` command (`planners.cli.main`)."""

import sys

from planners.cli.main import main

sys.exit(main())
