"""Sub-commands of the ``stljax`` command line (one module each; see `stljax.cli.main`)."""
