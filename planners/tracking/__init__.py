"""The linear-vs-nonlinear tracking study: linear and nonlinear tracking MPC of a unicycle.

May import: planners.models and the root helpers.
"""
