"""The gradient planner: smooth robustness with optax, restarts, rating and routes.

May import: planners.scenarios, planners.models, the root helpers and stljax; never milp or mpc.
"""
