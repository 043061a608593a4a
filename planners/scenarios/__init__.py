"""Planning scenarios: the TOML schema, its loader and the built-in scenario files.

May import: planners.models, planners.errors and stljax.
"""
