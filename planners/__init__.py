"""planners: STL planning for linear and unicycle vehicle models (MILP, MPC, gradient)."""

from planners.compare import Comparison
from planners.compare import compare_planners
from planners.errors import InfeasibleSpecError
from planners.errors import ModelError
from planners.errors import SolverError
from planners.errors import SolverUnavailableError
from planners.gradient.planner import GradientOptions
from planners.gradient.planner import plan_gradient
from planners.milp.lazy import LazyOptions
from planners.milp.options import MilpOptions
from planners.milp.planner import plan_milp
from planners.milp.solvers import SOLVERS
from planners.milp.warmstart import warm_start_solution
from planners.models.dynamics import LinearSystem
from planners.models.dynamics import double_integrator_2d
from planners.models.dynamics import prediction_matrices
from planners.models.dynamics import rollout
from planners.models.dynamics import rollout_jax
from planners.models.unicycle import Unicycle
from planners.models.unicycle import feedback_linearization
from planners.models.unicycle import linearization_rates
from planners.models.unicycle import unicycle_step
from planners.models.unicycle import unicycle_to_double_integrator
from planners.mpc.loop import run_mpc
from planners.mpc.options import MpcOptions
from planners.mpc.result import MpcResult
from planners.mpc.result import MpcStatus
from planners.mpc.result import StepFailure
from planners.mpc.spec import MpcSpecError
from planners.plan import Plan
from planners.plan import PlanStatus
from planners.plots.compare import plot_comparison
from planners.plots.mpc import plot_mpc
from planners.plots.scene import plot_plan
from planners.plots.tracking import plot_linear_vs_nonlinear
from planners.scenarios.scenario import PlannerOptions
from planners.scenarios.scenario import Scenario
from planners.scenarios.scenario import builtin_scenarios
from planners.scenarios.scenario import load_scenario
from planners.seeds import GRADIENT_WARM_START  # noqa: F401 (registers the warm-start sources)
from planners.tracking.controllers import LinearTrackingMPC
from planners.tracking.controllers import NonlinearTrackingMPC
from planners.tracking.controllers import TrackingError
from planners.tracking.study import LinearVsNonlinearResult
from planners.tracking.study import PathDeviation
from planners.tracking.study import TrackingSetup
from planners.tracking.study import compare_linear_nonlinear

__all__ = [
    "SOLVERS",
    "Comparison",
    "GradientOptions",
    "InfeasibleSpecError",
    "LazyOptions",
    "LinearSystem",
    "LinearTrackingMPC",
    "LinearVsNonlinearResult",
    "MilpOptions",
    "ModelError",
    "MpcOptions",
    "MpcResult",
    "MpcSpecError",
    "MpcStatus",
    "NonlinearTrackingMPC",
    "PathDeviation",
    "Plan",
    "PlanStatus",
    "PlannerOptions",
    "Scenario",
    "SolverError",
    "SolverUnavailableError",
    "StepFailure",
    "TrackingError",
    "TrackingSetup",
    "Unicycle",
    "builtin_scenarios",
    "compare_linear_nonlinear",
    "compare_planners",
    "double_integrator_2d",
    "feedback_linearization",
    "linearization_rates",
    "load_scenario",
    "plan_gradient",
    "plan_milp",
    "plot_comparison",
    "plot_linear_vs_nonlinear",
    "plot_mpc",
    "plot_plan",
    "prediction_matrices",
    "rollout",
    "rollout_jax",
    "run_mpc",
    "unicycle_step",
    "unicycle_to_double_integrator",
    "warm_start_solution",
]
