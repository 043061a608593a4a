"""Vehicle models: linear systems (the double integrator) and the unicycle with its feedback
linearisation.

May import: planners.errors and numpy/scipy/jax; nothing else in planners.
"""
