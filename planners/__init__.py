"""planners: STL planning for linear and unicycle vehicle models (MILP, MPC, gradient)."""

__all__: list[str] = []
