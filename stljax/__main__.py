"""``python -m stljax``: the ``stljax`` command (`stljax.cli.main`)."""

import sys

from stljax.cli.main import main

sys.exit(main())
