"""stljax: Signal Temporal Logic formulas, parsing, regions and fast robustness kernels (JAX, and
two compiled CPU engines: an interpreter and code generated per formula)."""

from stljax.errors import FormulaError
from stljax.errors import ParseError
from stljax.errors import RegionError
from stljax.errors import SignalError
from stljax.errors import TrajectoryFileError
from stljax.fleet.run import verify
from stljax.fleet.tables import TableLayout
from stljax.kernels.robustness import ENGINES
from stljax.kernels.robustness import UNTIL_CONVENTIONS
from stljax.kernels.robustness import robustness
from stljax.kernels.robustness import robustness_fn
from stljax.kernels.robustness import robustness_trace
from stljax.language.formula import Always
from stljax.language.formula import And
from stljax.language.formula import Eventually
from stljax.language.formula import FalseF
from stljax.language.formula import Formula
from stljax.language.formula import Historically
from stljax.language.formula import Implies
from stljax.language.formula import Not
from stljax.language.formula import Once
from stljax.language.formula import Or
from stljax.language.formula import Predicate
from stljax.language.formula import Release
from stljax.language.formula import Since
from stljax.language.formula import Trigger
from stljax.language.formula import TrueF
from stljax.language.formula import Until
from stljax.language.formula import always
from stljax.language.formula import conj
from stljax.language.formula import disj
from stljax.language.formula import eventually
from stljax.language.formula import historically
from stljax.language.formula import linear_predicate
from stljax.language.formula import nnf
from stljax.language.formula import once
from stljax.language.formula import predicates
from stljax.language.formula import prev
from stljax.language.formula import since
from stljax.language.formula import until
from stljax.language.horizon import history
from stljax.language.horizon import horizon
from stljax.language.parser import parse
from stljax.language.printing import to_string
from stljax.language.regions import Polytope
from stljax.language.regions import inside
from stljax.language.regions import outside
from stljax.monitoring.monitor import Monitor
from stljax.monitoring.monitor import Verdicts
from stljax.smooth.bound import smooth_error_bound
from stljax.smooth.robustness import smooth_robustness
from stljax.smooth.robustness import smooth_robustness_trace
from stljax.verification.diagnostics import critical
from stljax.verification.results import Status
from stljax.verification.results import Summary
from stljax.verification.results import VerificationResult
from stljax.verification.trajectory_files import open_trajectories

__all__ = [
    "Always",
    "And",
    "ENGINES",
    "Eventually",
    "FalseF",
    "Formula",
    "FormulaError",
    "Historically",
    "Implies",
    "Monitor",
    "Not",
    "Once",
    "Or",
    "ParseError",
    "Polytope",
    "Predicate",
    "RegionError",
    "Release",
    "SignalError",
    "Since",
    "Status",
    "Summary",
    "TableLayout",
    "TrajectoryFileError",
    "Trigger",
    "TrueF",
    "UNTIL_CONVENTIONS",
    "Until",
    "VerificationResult",
    "Verdicts",
    "always",
    "conj",
    "critical",
    "disj",
    "eventually",
    "historically",
    "history",
    "horizon",
    "inside",
    "linear_predicate",
    "nnf",
    "once",
    "open_trajectories",
    "outside",
    "parse",
    "predicates",
    "prev",
    "robustness",
    "robustness_fn",
    "robustness_trace",
    "since",
    "smooth_error_bound",
    "smooth_robustness",
    "smooth_robustness_trace",
    "to_string",
    "until",
    "verify",
]
