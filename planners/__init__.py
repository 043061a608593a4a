"""planners: STL planning for linear and unicycle vehicle models (MILP, MPC, gradient)."""

from planners.compare import Comparison
from planners.compare import compare_planners
from planners.dynamics import LinearSystem
from planners.dynamics import double_integrator_2d
from planners.dynamics import prediction_matrices
from planners.dynamics import rollout
from planners.dynamics import rollout_jax
from planners.errors import InfeasibleSpecError
from planners.errors import ModelError
from planners.gradient import GradientOptions
from planners.gradient import plan_gradient
from planners.milp import plan_milp
from planners.mpc import run_mpc
from planners.mpc_result import MpcResult
from planners.mpc_result import MpcStatus
from planners.mpc_result import StepFailure
from planners.mpc_spec import MpcSpecError
from planners.plan import Plan
from planners.plan import PlanStatus
from planners.plot_mpc import plot_mpc
from planners.plot_tracking import plot_linear_vs_nonlinear
from planners.scenario import Scenario
from planners.tracking import LinearVsNonlinearResult
from planners.tracking import PathDeviation
from planners.tracking import TrackingSetup
from planners.tracking import compare_linear_nonlinear
from planners.tracking_mpc import LinearTrackingMPC
from planners.tracking_mpc import NonlinearTrackingMPC
from planners.tracking_mpc import TrackingError
from planners.unicycle import Unicycle
from planners.unicycle import feedback_linearization
from planners.unicycle import linearization_rates
from planners.unicycle import unicycle_step
from planners.unicycle import unicycle_to_double_integrator
from planners.warmstart import warm_start_solution

__all__ = [
    "Comparison",
    "GradientOptions",
    "InfeasibleSpecError",
    "LinearSystem",
    "LinearTrackingMPC",
    "LinearVsNonlinearResult",
    "ModelError",
    "MpcResult",
    "MpcSpecError",
    "MpcStatus",
    "NonlinearTrackingMPC",
    "PathDeviation",
    "Plan",
    "PlanStatus",
    "Scenario",
    "StepFailure",
    "TrackingError",
    "TrackingSetup",
    "Unicycle",
    "compare_linear_nonlinear",
    "compare_planners",
    "double_integrator_2d",
    "feedback_linearization",
    "linearization_rates",
    "plan_gradient",
    "plan_milp",
    "plot_linear_vs_nonlinear",
    "plot_mpc",
    "prediction_matrices",
    "rollout",
    "rollout_jax",
    "run_mpc",
    "unicycle_step",
    "unicycle_to_double_integrator",
    "warm_start_solution",
]
