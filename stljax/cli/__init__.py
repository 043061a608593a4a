"""The ``stljax`` command: the entry point, sub-command discovery and one module per sub-command.

May import: anything in stljax; never planners.
"""
