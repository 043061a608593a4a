"""The exact planner: big-M MILP encodings of STL, the HiGHS model, lazy rows, tightening, waiting
reduction, diagnosis.

May import: planners.scenarios, planners.models, the root helpers and stljax; never gradient or mpc.
"""
