"""Online monitoring: robustness over streams of samples as they arrive, equal to the offline
truncated trace. May import language, kernels (the plan, intrinsics) and the root helpers."""

from stljax.monitoring.monitor import Monitor
from stljax.monitoring.monitor import Verdicts

__all__ = [
    "Monitor",
    "Verdicts",
]
