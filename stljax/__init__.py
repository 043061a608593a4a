"""stljax: Signal Temporal Logic formulas, parsing, regions and fast robustness kernels (JAX, and
two compiled CPU engines: an interpreter and code generated per formula)."""

from stljax.diagnostics import critical
from stljax.errors import FormulaError
from stljax.errors import ParseError
from stljax.errors import RegionError
from stljax.errors import SignalError
from stljax.errors import TrajectoryFileError
from stljax.formula import Always
from stljax.formula import And
from stljax.formula import Eventually
from stljax.formula import FalseF
from stljax.formula import Formula
from stljax.formula import Implies
from stljax.formula import Not
from stljax.formula import Or
from stljax.formula import Predicate
from stljax.formula import Release
from stljax.formula import TrueF
from stljax.formula import Until
from stljax.formula import always
from stljax.formula import conj
from stljax.formula import disj
from stljax.formula import eventually
from stljax.formula import linear_predicate
from stljax.formula import nnf
from stljax.formula import predicates
from stljax.formula import until
from stljax.horizon import horizon
from stljax.parser import parse
from stljax.printing import to_string
from stljax.regions import Polytope
from stljax.regions import inside
from stljax.regions import outside
from stljax.results import Status
from stljax.results import Summary
from stljax.results import VerificationResult
from stljax.robustness import ENGINES
from stljax.robustness import UNTIL_CONVENTIONS
from stljax.robustness import robustness
from stljax.robustness import robustness_fn
from stljax.robustness import robustness_trace
from stljax.smooth import smooth_robustness
from stljax.smooth import smooth_robustness_trace
from stljax.smooth_bound import smooth_error_bound
from stljax.trajectory_files import open_trajectories
from stljax.verify import verify

__all__ = [
    "Always",
    "And",
    "ENGINES",
    "Eventually",
    "FalseF",
    "Formula",
    "FormulaError",
    "Implies",
    "Not",
    "Or",
    "ParseError",
    "Polytope",
    "Predicate",
    "RegionError",
    "Release",
    "SignalError",
    "Status",
    "Summary",
    "TrajectoryFileError",
    "TrueF",
    "UNTIL_CONVENTIONS",
    "Until",
    "VerificationResult",
    "always",
    "conj",
    "critical",
    "disj",
    "eventually",
    "horizon",
    "inside",
    "linear_predicate",
    "nnf",
    "open_trajectories",
    "outside",
    "parse",
    "predicates",
    "robustness",
    "robustness_fn",
    "robustness_trace",
    "smooth_error_bound",
    "smooth_robustness",
    "smooth_robustness_trace",
    "to_string",
    "until",
    "verify",
]
