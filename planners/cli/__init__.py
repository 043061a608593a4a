"""The ``planners`` command: the entry point and one module per sub-command.

May import: anything in planners and stljax.
"""
