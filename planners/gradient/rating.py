"""Exact rating of the gradient planner's candidates: every restart's final and best iterate
rolled out in float64 and ranked by the exact robustness (`stljax.kernels.robustness`)."""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from planners.gradient.loop import LoopConfig
from planners.gradient.loop import trajectory
from planners.gradient.problem import Problem
from planners.models.dynamics import rollout
from stljax.kernels.robustness import robustness


def candidate_trajectories(cfg: LoopConfig, inputs: np.ndarray, x0: np.ndarray):
    """Float64 states and signals of ``(k, T_u, m)`` inputs."""
    if cfg.model == "linear":
        sys = cfg.system
        states = rollout(sys, np.broadcast_to(x0, (inputs.shape[0], x0.shape[0])),
                         inputs[:, : cfg.horizon])
        signal = states @ sys.C.T
        if np.any(sys.D != 0.0):
            signal = signal + inputs[:, : cfg.horizon + 1] @ sys.D.T
        return states, signal
    with jax.enable_x64(True):
        states, signal = trajectory(cfg, jnp.asarray(inputs, jnp.float64),
                                    jnp.asarray(x0, jnp.float64))
        return np.asarray(states), np.asarray(signal)


def bound_violation(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    width = np.where(np.isfinite(upper - lower) & (upper > lower), upper - lower, 1.0)
    with np.errstate(invalid="ignore"):
        over = np.maximum(q - upper, 0.0)
        under = np.maximum(lower - q, 0.0)
    return np.nan_to_num((over + under) / width).max(axis=(-2, -1))


def ranking(exact: np.ndarray, l1: np.ndarray, viol: np.ndarray, problem: Problem,
             tol: float) -> np.ndarray:
    """Indices of the candidates, best first, by the exact robustness (see the module)."""
    in_bounds = viol <= tol
    if problem.objective == "min-input":
        meets = in_bounds & (exact >= problem.rho_min)
        tier = in_bounds.astype(int) + meets.astype(int)
        value = np.where(meets, -l1, np.where(in_bounds, exact, -viol))
    else:
        tier = in_bounds.astype(int)
        value = np.where(in_bounds, exact - problem.input_weight * l1, -viol)
    value = np.where(np.isnan(value), -np.inf, value)
    return np.lexsort((-value, -tier))


@dataclass
class CandidatePool:
    """Every candidate so far (float64), with its exact rating."""

    inputs: np.ndarray
    smooth: np.ndarray
    sound: np.ndarray
    states: np.ndarray
    signal: np.ndarray
    exact: np.ndarray
    viol: np.ndarray
    l1: np.ndarray
    slot: np.ndarray  # the restart (0..R-1) each candidate came from


def rate_candidates(problem: Problem, result) -> CandidatePool:
    """The exact ratings of a run's candidates (each restart's final and best iterate)."""
    cfg = problem.cfg
    inputs = np.concatenate([np.asarray(result.final_inputs, float),
                             np.asarray(result.best_inputs, float)])
    smooth = np.concatenate([np.asarray(result.final_smooth, float),
                             np.asarray(result.best_smooth, float)])
    sound = np.concatenate([np.asarray(result.final_sound, float),
                            np.asarray(result.best_sound, float)])
    states, signal = candidate_trajectories(cfg, inputs, np.asarray(problem.data.x0, float))
    with jax.enable_x64(True):
        exact = np.asarray(robustness(cfg.formula, signal), float)
    bounded = states if cfg.model == "linear" else signal
    viol = bound_violation(bounded, problem.bounded_lower, problem.bounded_upper)
    l1 = np.abs(inputs).sum(axis=(-2, -1))
    slot = np.tile(np.arange(cfg.restarts), 2)
    return CandidatePool(inputs, smooth, sound, states, signal, exact, viol, l1, slot)


def merge_pools(a: CandidatePool, b: CandidatePool) -> CandidatePool:
    return CandidatePool(*(np.concatenate([getattr(a, f), getattr(b, f)])
                   for f in a.__dataclass_fields__))
