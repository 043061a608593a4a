"""Sub-commands of the ``planners`` CLI, one module each (discovered by `planners.cli.main`)."""
