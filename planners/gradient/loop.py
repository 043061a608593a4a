"""The jit-compiled optimisation loop of the gradient planner (`planners.gradient.planner`).

One compiled program runs every restart at once: the decision variables are unconstrained
parameters ``theta`` of shape ``(R, T_u, m)`` (R restarts), mapped to inputs within their
bounds by ``u = lo + (hi - lo) (tanh(theta) + 1) / 2`` (``u = theta`` where a bound is
infinite), rolled out through the linear model or the unicycle, and scored by

    loss_r = -min(rho_beta(y_r), cap) + lambda sum_t |u_rt|_eps + w sum (violation / width)^2

with ``rho_beta`` the smooth robustness (`stljax.smooth.robustness`), ``|u|_eps = sqrt(u^2 + eps^2)
- eps``
a smooth absolute value and the last term the state bounds as a smooth penalty (widths of
the finite bounds normalise it). Restarts that follow a tour (`planners.gradient.initial`) add
``g_k sum_t w_rt ||y_rt[guide channels] - r_rt||^2``, tracking the tour's path ``r_r``, with
``g_k`` decaying linearly from ``guide_scale`` to 0 over the first ``guide_fraction`` of the
iterations (a continuation from route following to the specification alone). The gradient
of the sum over restarts (each restart's loss depends only on its own parameters) drives Adam
(optax), elementwise, so the restarts stay independent. The temperature is annealed
geometrically from ``beta_start`` to ``beta_end``.

The iterations run as a `jax.lax.while_loop` over chunks of a `jax.lax.scan` of
``chunk_length`` Adam steps (faster than a Python loop around a jitted step,
docs/performance.md). After each chunk the *sound* smooth robustness of every restart, a lower
bound of the exact one at any temperature, evaluated at ``beta_end`` where it is the tightest,
rates the iterate: each restart keeps its best checkpoint, and with
``stop_when_certified`` the loop ends at the first chunk where some restart looks certified
(sound rho > 0 and >= target within the bounds). Only the caller certifies: it rates the
candidates (each restart's final iterate and best checkpoint) with the exact robustness, and
runs the whole schedule when that does not confirm the early stop (the sound value can exceed
the exact one by a rounding error).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import lax

from planners.models.dynamics import LinearSystem
from planners.models.dynamics import prediction_matrices
from planners.models.unicycle import Unicycle
from stljax.language.formula import Formula
from stljax.smooth.robustness import smooth_robustness_fn

#: Largest prediction matrix (entries) for which the linear rollout is one matrix product.
_DENSE_ROLLOUT_ENTRIES = 65_536


@dataclass(frozen=True)
class LoopConfig:
    """The static structure of a run (hashable: the compilation cache key).

    Attributes:
        formula: the specification (steps), evaluated at time 0.
        horizon: N, the index of the last state.
        input_steps: T_u, the number of inputs (N, or N + 1 when the signal reads u_N).
        model: ``"linear"`` or ``"unicycle"``.
        system: the linear model (``model="linear"``).
        unicycle: the unicycle (``model="unicycle"``).
        restarts: R.
        chunks: number of checkpoints; chunk_length: Adam steps between them.
        sound: the smooth variant of the loss.
        min_input: the min-input objective (candidates are rated by feasibility first).
        stop_when_certified: end at the first certified checkpoint.
        input_map: ``"tanh"`` (smooth reparametrisation) or ``"clip"`` (projected steps).
        dtype: ``"float32"`` or ``"float64"``.
        guide_channels: the signal channels the guide term reads (``()``: no guide term).
        tour_restarts: restarts ``1 .. tour_restarts`` follow tours (their own temperature).
    """

    formula: Formula
    horizon: int
    input_steps: int
    model: str
    system: LinearSystem | None
    unicycle: Unicycle | None
    restarts: int
    chunks: int
    chunk_length: int
    sound: bool
    min_input: bool
    stop_when_certified: bool
    input_map: str = "tanh"
    dtype: str = "float32"
    guide_channels: tuple[int, ...] = ()
    tour_restarts: int = 0

    @property
    def n_inputs(self) -> int:
        return self.system.n_inputs if self.model == "linear" else 2

    @property
    def iterations(self) -> int:
        return self.chunks * self.chunk_length


class LoopData(NamedTuple):
    """The numbers of a run (traced: changing them does not recompile).

    Attributes:
        x0: ``(n,)`` initial state (linear) or ``(3,)`` pose (unicycle).
        input_lower, input_upper: ``(m,)`` input bounds (``±inf`` allowed).
        bounded_lower, bounded_upper: ``(q,)`` bounds of the bounded quantity (the states for
            the linear model, the signal ``[x, y, vx, vy]`` for the unicycle).
        input_weight: lambda; rho_cap: cap of the robustness term; target: the robustness a
            certified plan needs (0, or rho_min).
        beta_start, beta_end: temperature schedule (1/unit of the signal).
        tour_beta_start: the first temperature of the tour restarts (``1 ..
            cfg.tour_restarts``); they anneal to ``beta_end`` as well.
        learning_rate, learning_rate_end: Adam's step size in parameter space: constant
            for the first ``1 - refine_fraction`` of the iterations (exploration), then
            decayed geometrically to ``learning_rate_end`` (refinement).
        refine_fraction: the share of the iterations spent refining.
        state_penalty: w, weight of the bounds penalty.
        violation_tol: largest normalised bound violation of an acceptable plan.
        initial: ``(R, T_u, m)`` initial parameters (`planners.gradient.initial`).
        guide: ``(R, N+1, c)`` reference signal on ``cfg.guide_channels`` (tours).
        guide_weight: ``(R, N+1)`` weights of the guide term (0 for a restart without one).
        guide_scale: its weight at the first iteration (1/unit of the signal); it decays
            linearly to 0 at the share ``guide_fraction`` of the iterations.
        guide_fraction: see guide_scale.
    """

    x0: jax.Array
    input_lower: jax.Array
    input_upper: jax.Array
    bounded_lower: jax.Array
    bounded_upper: jax.Array
    input_weight: jax.Array
    rho_cap: jax.Array
    target: jax.Array
    beta_start: jax.Array
    tour_beta_start: jax.Array
    beta_end: jax.Array
    learning_rate: jax.Array
    learning_rate_end: jax.Array
    refine_fraction: jax.Array
    state_penalty: jax.Array
    violation_tol: jax.Array
    initial: jax.Array
    guide: jax.Array
    guide_weight: jax.Array
    guide_scale: jax.Array
    guide_fraction: jax.Array


class LoopResult(NamedTuple):
    """Candidates of a run: each restart's final iterate and its best checkpoint.

    Attributes:
        final_inputs, best_inputs: ``(R, T_u, m)`` inputs.
        final_smooth, best_smooth: ``(R,)`` smooth robustness (the loss's variant) at
            ``beta_end``; final_sound, best_sound: the sound variant.
        chunks_run: how many chunks ran (``iterations = chunks_run * chunk_length``).
        beta_final: the temperature of the last iteration run.
    """

    final_inputs: jax.Array
    best_inputs: jax.Array
    final_smooth: jax.Array
    best_smooth: jax.Array
    final_sound: jax.Array
    best_sound: jax.Array
    chunks_run: jax.Array
    beta_final: jax.Array


def inputs_from_parameters(theta: jax.Array, lower: jax.Array, upper: jax.Array, *,
                           input_map: str = "tanh") -> jax.Array:
    """``(..., m)`` inputs within ``[lower, upper]`` from the parameters.

    ``"tanh"``: ``u = lo + (hi - lo) (tanh(theta) + 1) / 2`` (any real ``theta``);
    ``"clip"``: ``u = lo + (hi - lo) (theta + 1) / 2`` with ``theta`` kept in ``[-1, 1]`` by
    projection after each step. ``u = theta`` where a bound is infinite.
    """
    finite = jnp.isfinite(lower) & jnp.isfinite(upper)
    lo = jnp.where(finite, lower, 0.0)
    hi = jnp.where(finite, upper, 0.0)
    unit = jnp.tanh(theta) if input_map == "tanh" else theta
    bounded = lo + (hi - lo) * 0.5 * (unit + 1.0)
    return jnp.where(finite, bounded, theta)


def project(theta: jax.Array, lower: jax.Array, upper: jax.Array, input_map: str) -> jax.Array:
    """Keep ``"clip"`` parameters of bounded inputs in ``[-1, 1]`` (``"tanh"``: unchanged)."""
    if input_map == "tanh":
        return theta
    finite = jnp.isfinite(lower) & jnp.isfinite(upper)
    return jnp.where(finite, jnp.clip(theta, -1.0, 1.0), theta)


def trajectory(cfg: LoopConfig, u: jax.Array, x0: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(states (..., N+1, n), signal (..., N+1, p))`` of inputs ``(..., T_u, m)``."""
    N = cfg.horizon
    if cfg.model == "linear":
        sys = cfg.system
        n, m = sys.n_states, sys.n_inputs
        batch = u.shape[:-2]
        x_start = jnp.broadcast_to(x0, batch + x0.shape[-1:])
        if (N * m) * ((N + 1) * n) <= _DENSE_ROLLOUT_ENTRIES:
            # Short horizons: one matrix product (and one in the gradient) instead of a scan.
            phi, gamma = prediction_matrices(sys, N)
            flat = (x_start @ jnp.asarray(phi.T, u.dtype)
                    + u[..., :N, :].reshape(batch + (N * m,)) @ jnp.asarray(gamma.T, u.dtype))
            states = flat.reshape(batch + (N + 1, n))
        else:
            A = jnp.asarray(sys.A, u.dtype)
            B = jnp.asarray(sys.B, u.dtype)

            def advance(x, u_t):
                x_next = x @ A.T + u_t @ B.T
                return x_next, x_next

            _, xs = lax.scan(advance, x_start, jnp.moveaxis(u[..., :N, :], -2, 0))
            states = jnp.concatenate([x_start[..., None, :], jnp.moveaxis(xs, 0, -2)], axis=-2)
        signal = states @ jnp.asarray(sys.C, u.dtype).T
        if np.any(sys.D != 0.0):
            u_sig = u[..., : N + 1, :]
            signal = signal + u_sig @ jnp.asarray(sys.D, u.dtype).T
        return states, signal
    poses = cfg.unicycle.rollout(x0, u)  # (..., N+1, 3)
    speed = jnp.concatenate([u[..., :, 0], u[..., -1:, 0]], axis=-1)  # v held over each sample
    theta = poses[..., 2]
    signal = jnp.stack([poses[..., 0], poses[..., 1], speed * jnp.cos(theta),
                        speed * jnp.sin(theta)], axis=-1)
    return poses, signal


def _smooth_abs(u: jax.Array, eps: jax.Array) -> jax.Array:
    return jnp.sqrt(u * u + eps * eps) - eps


def _violation(q: jax.Array, lower: jax.Array, upper: jax.Array) -> jax.Array:
    """``(..., T, q)`` bound violations normalised by the finite widths."""
    width = jnp.where(jnp.isfinite(upper - lower), upper - lower, 1.0)
    width = jnp.where(width > 0, width, 1.0)
    over = jnp.maximum(q - jnp.where(jnp.isfinite(upper), upper, jnp.inf), 0.0)
    under = jnp.maximum(jnp.where(jnp.isfinite(lower), lower, -jnp.inf) - q, 0.0)
    return (over + under) / width


def _evaluate_fn(cfg: LoopConfig):
    """``evaluate(theta, beta, d) -> (u, signal, violation, input cost)``."""

    def evaluate(theta, beta, d: LoopData):
        u = inputs_from_parameters(theta, d.input_lower, d.input_upper,
                                   input_map=cfg.input_map)
        states, signal = trajectory(cfg, u, d.x0)
        bounded = states if cfg.model == "linear" else signal
        viol = _violation(bounded, d.bounded_lower, d.bounded_upper)
        scale = jnp.where(jnp.isfinite(d.input_upper - d.input_lower),
                          d.input_upper - d.input_lower, 1.0)
        cost = jnp.sum(_smooth_abs(u, 1e-3 * scale), axis=(-2, -1))
        return u, signal, viol, cost

    return evaluate


def _grouped(rho, signal: jax.Array, beta: jax.Array, cfg: LoopConfig) -> jax.Array:
    """``(R,)`` smooth robustness with temperature ``beta[1]`` for the tour restarts and
    ``beta[0]`` for the others (one kernel call per group: the kernel takes one scalar)."""
    k = cfg.tour_restarts
    if k == 0:
        return rho(signal, beta[0])
    tours = np.arange(1, 1 + k)
    rest = np.concatenate([[0], np.arange(1 + k, cfg.restarts)]).astype(int)
    value = jnp.zeros(signal.shape[:-2], signal.dtype)
    value = value.at[tours].set(rho(signal[tours], beta[1]))
    if rest.size:
        value = value.at[rest].set(rho(signal[rest], beta[0]))
    return value


def _loss_fn(cfg: LoopConfig, rho=None):
    """``loss(theta, beta, guide, d)``: the sum over restarts of the module docstring's loss
    plus ``guide`` times the guide term."""
    rho = smooth_robustness_fn(cfg.formula, sound=cfg.sound) if rho is None else rho
    evaluate = _evaluate_fn(cfg)
    channels = list(cfg.guide_channels)

    def loss(theta, beta, guide, d: LoopData):
        _, signal, viol, cost = evaluate(theta, beta, d)
        value = _grouped(rho, signal, beta, cfg)
        per_restart = (-jnp.minimum(value, d.rho_cap) + d.input_weight * cost
                       + d.state_penalty * jnp.sum(viol * viol, axis=(-2, -1)))
        if channels:
            error = signal[..., channels] - d.guide
            per_restart = per_restart + guide * jnp.sum(
                d.guide_weight * jnp.sum(error * error, axis=-1), axis=-1)
        return jnp.sum(per_restart)

    return loss


def build_runner(cfg: LoopConfig):
    """The jittable function ``run(data: LoopData) -> LoopResult`` of a configuration."""
    rho = smooth_robustness_fn(cfg.formula, sound=cfg.sound)
    rho_sound = smooth_robustness_fn(cfg.formula, sound=True)
    K, C = cfg.chunk_length, cfg.chunks
    evaluate, loss = _evaluate_fn(cfg), _loss_fn(cfg, rho)
    grad = jax.grad(loss)

    def rate(theta, beta, d: LoopData):
        """``(tier, value, smooth, sound)`` of each restart: larger is better."""
        u, signal, viol, _ = evaluate(theta, beta, d)
        smooth = rho(signal, beta)
        sound = smooth if cfg.sound else rho_sound(signal, beta)
        in_bounds = jnp.max(viol, axis=(-2, -1)) <= d.violation_tol
        l1 = jnp.sum(jnp.abs(u), axis=(-2, -1))
        worst = -jnp.max(viol, axis=(-2, -1))
        if cfg.min_input:
            meets = in_bounds & (sound >= d.target)
            tier = in_bounds.astype(jnp.int32) + meets.astype(jnp.int32)
            value = jnp.where(meets, -l1, jnp.where(in_bounds, sound, worst))
        else:
            tier = in_bounds.astype(jnp.int32)
            value = jnp.where(in_bounds, sound - d.input_weight * l1, worst)
        certified = in_bounds & (sound >= d.target) & (sound > 0)  # confirmed exactly later
        return tier, value, smooth, sound, certified

    def better(tier_a, value_a, tier_b, value_b):
        return (tier_a > tier_b) | ((tier_a == tier_b) & (value_a > value_b))

    def run(d: LoopData) -> LoopResult:
        theta0, opt, beta_at, step = _stepper(cfg, grad, d)
        tier0, value0, smooth0, sound0, _ = rate(theta0, d.beta_end, d)
        init = dict(
            chunk=jnp.asarray(0), theta=theta0, opt_state=opt.init(theta0),
            best_theta=theta0, best_tier=tier0, best_value=value0, best_smooth=smooth0,
            best_sound=sound0, smooth=smooth0, sound=sound0, done=jnp.asarray(False),
        )

        def cond(c):
            going = c["chunk"] < C
            if cfg.stop_when_certified:
                going = going & ~c["done"]
            return going

        def body(c):
            ks = c["chunk"] * K + jnp.arange(K)
            (theta, opt_state), _ = lax.scan(step, (c["theta"], c["opt_state"]), ks)
            # Rate at the final temperature: the sound value is a lower bound of the exact one
            # at any temperature, and the tightest at the largest.
            tier, value, smooth, sound, certified = rate(theta, d.beta_end, d)
            take = better(tier, value, c["best_tier"], c["best_value"])
            pick = functools.partial(jnp.where, take)
            return dict(
                chunk=c["chunk"] + 1, theta=theta, opt_state=opt_state,
                best_theta=jnp.where(take[:, None, None], theta, c["best_theta"]),
                best_tier=pick(tier, c["best_tier"]), best_value=pick(value, c["best_value"]),
                best_smooth=pick(smooth, c["best_smooth"]),
                best_sound=pick(sound, c["best_sound"]), smooth=smooth, sound=sound,
                done=jnp.any(certified),
            )

        out = lax.while_loop(cond, body, init)
        to_u = functools.partial(inputs_from_parameters, lower=d.input_lower,
                                 upper=d.input_upper, input_map=cfg.input_map)
        return LoopResult(
            final_inputs=to_u(out["theta"]), best_inputs=to_u(out["best_theta"]),
            final_smooth=out["smooth"], best_smooth=out["best_smooth"],
            final_sound=out["sound"], best_sound=out["best_sound"],
            chunks_run=out["chunk"], beta_final=beta_at(out["chunk"] * K - 1)[0],
        )

    return run


def _stepper(cfg: LoopConfig, grad, d: LoopData):
    """Initial parameters, the optimiser, the temperature schedule and one Adam step."""
    dtype = jnp.dtype(cfg.dtype)
    total = cfg.iterations
    theta0 = project(d.initial, d.input_lower, d.input_upper, cfg.input_map)
    opt = optax.scale_by_adam()
    log_ratio = jnp.log(d.beta_end / d.beta_start)
    log_tour_ratio = jnp.log(d.beta_end / d.tour_beta_start)
    log_lr_ratio = jnp.log(d.learning_rate_end / d.learning_rate)

    def fraction(k):
        return k.astype(dtype) / max(total - 1, 1)

    def beta_at(k):
        """``(2,)`` temperatures at step k: of the other restarts and of the tours."""
        return jnp.stack([d.beta_start * jnp.exp(log_ratio * fraction(k)),
                          d.tour_beta_start * jnp.exp(log_tour_ratio * fraction(k))])

    def step(carry, k):
        theta, opt_state = carry
        guide = d.guide_scale * jnp.clip(1.0 - fraction(k) / jnp.maximum(d.guide_fraction,
                                                                          1e-9), 0.0, 1.0)
        g = grad(theta, beta_at(k), guide, d)
        direction, opt_state = opt.update(g, opt_state, theta)
        refine = jnp.clip((fraction(k) - 1.0 + d.refine_fraction)
                          / jnp.maximum(d.refine_fraction, 1e-9), 0.0, 1.0)
        lr = d.learning_rate * jnp.exp(log_lr_ratio * refine)
        theta = project(theta - lr * direction, d.input_lower, d.input_upper, cfg.input_map)
        return (theta, opt_state), None

    return theta0, opt, beta_at, step


def build_python_loop(cfg: LoopConfig):
    """The same Adam iterations driven by a Python loop around one jitted step.

    Returns ``run(data) -> final inputs (R, T_u, m)``: the baseline the benchmark measures
    the compiled `lax.scan`/`while_loop` program against (no checkpoints, no early stop).
    """
    grad = jax.grad(_loss_fn(cfg))

    @jax.jit
    def init(d: LoopData):
        theta0, opt, _, _ = _stepper(cfg, grad, d)
        return theta0, opt.init(theta0)

    @jax.jit
    def one_step(theta, opt_state, k, d: LoopData):
        _, _, _, step = _stepper(cfg, grad, d)
        (theta, opt_state), _ = step((theta, opt_state), k)
        return theta, opt_state

    def run(d: LoopData) -> jax.Array:
        theta, opt_state = init(d)
        for k in range(cfg.iterations):
            theta, opt_state = one_step(theta, opt_state, jnp.asarray(k), d)
        return inputs_from_parameters(theta, d.input_lower, d.input_upper,
                                      input_map=cfg.input_map)

    return run


@dataclass
class CompiledRunner:
    """A compiled run and its compile time (seconds, tracing included)."""

    run: object
    compile_time: float


_CACHE: dict[LoopConfig, CompiledRunner] = {}


def compiled_runner(cfg: LoopConfig, data: LoopData) -> tuple[CompiledRunner, bool]:
    """The compiled program of ``cfg`` (from the cache when possible) and whether it was new.

    ``data`` gives the argument shapes and dtypes (the numbers do not matter).
    """
    hit = _CACHE.get(cfg)
    if hit is not None:
        return hit, False
    start = time.perf_counter()
    compiled = jax.jit(build_runner(cfg)).lower(data).compile()
    runner = CompiledRunner(compiled, time.perf_counter() - start)
    _CACHE[cfg] = runner
    return runner, True


def clear_cache() -> None:
    """Forget every compiled run (tests use it to measure compilation)."""
    _CACHE.clear()
