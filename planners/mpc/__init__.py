"""The paper's receding-horizon STL MPC: the shared MILP per step, strategies, plant and re-checks.

May import: planners.milp, planners.scenarios, planners.models, the root helpers and stljax; never
gradient.
"""
