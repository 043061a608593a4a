"""Figures (matplotlib): scenes, plans, MPC runs, comparisons and the tracking study.

May import: any planners subpackage and stljax; the only place with the CLIs that imports
matplotlib.
"""
