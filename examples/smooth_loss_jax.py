"""Use smooth robustness as a JAX loss: bend a 2-D path until it meets an STL spec.

What it shows:

* `stljax.smooth_robustness`, the log-sum-exp robustness, is an ordinary differentiable JAX
  function of the signal: `jax.grad` and `jax.jit` go through it, and ``beta`` (the
  temperature, 1/metre here) is data, so changing it does not recompile;
* its sound variant (``sound=True``) is never above the exact robustness, so once the sound
  value is positive the spec provably holds; `stljax.smooth_error_bound` says how far below
  the exact value it can be;
* a plain optimisation loop with `optax.adam` on the waypoints of a path (the start is fixed),
  stopped as soon as the sound robustness exceeds a small margin, then the check with the
  exact robustness, `stljax.robustness`.

Run it (writes only into DIR, default a fresh temporary directory)::

    python examples/smooth_loss_jax.py [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

import stljax

DT = 0.2  # seconds per sample: the spec's [4,5] is steps 20..25
T = 26  # samples
SPEC = "G !((x, y) in obstacle) & F[4,5] ((x, y) in goal)"
REGIONS = {
    # Off-centre on purpose: a straight path through a symmetric obstacle is a saddle point.
    "obstacle": stljax.Polytope.from_box([1.5, -0.7], [2.5, 0.4], name="obstacle"),
    "goal": stljax.Polytope.from_box([3.5, -0.5], [4.5, 0.5], name="goal"),
}
BETA = 50.0  # 1/metre: larger is closer to the exact robustness, with steeper gradients
MARGIN = 0.05  # metres: stop once the sound smooth robustness is above this
START = jnp.array([0.0, 0.0])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="output directory (default: a new temporary directory)")
    parser.add_argument("--steps", type=int, default=500, help="most gradient steps")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="stlkit-smooth-loss-"))
    out.mkdir(parents=True, exist_ok=True)

    spec = stljax.parse(SPEC, signals=["x", "y"], regions=REGIONS, dt=DT)
    bound = stljax.smooth_error_bound(spec, BETA, T)
    print(f"spec {SPEC} (dt = {DT} s, {T} samples)")
    print(f"beta = {BETA:g} /m: the sound smooth value is within {bound:.3f} m below the exact")

    def path(waypoints: jax.Array) -> jax.Array:
        """(T, 2) signal: the fixed start, then the T - 1 free waypoints, metres."""
        return jnp.concatenate([START[None, :], waypoints], axis=0)

    def loss(waypoints: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The loss to minimise, and the sound robustness it was computed from."""
        rho = stljax.smooth_robustness(spec, path(waypoints), beta=BETA, sound=True)
        # Hinge on the margin (nothing to gain beyond it) plus a small length penalty that
        # keeps the path short and its steps even.
        length = jnp.sum(jnp.diff(path(waypoints), axis=0) ** 2)
        return jax.nn.relu(MARGIN - rho) + 0.01 * length, rho

    # The initial guess goes straight through the obstacle to the goal's centre.
    waypoints = jnp.linspace(START, jnp.array([4.0, 0.0]), T)[1:]
    optimiser = optax.adam(0.05)
    state = optimiser.init(waypoints)

    @jax.jit
    def step(waypoints, state):
        """One Adam step; also returns the sound robustness of the waypoints it started from."""
        (_, rho), grads = jax.value_and_grad(loss, has_aux=True)(waypoints)
        updates, state = optimiser.update(grads, state)
        return optax.apply_updates(waypoints, updates), state, rho

    print(f"start: exact robustness {float(stljax.robustness(spec, path(waypoints))):+.4f}")
    for k in range(args.steps + 1):
        updated, state, rho = step(waypoints, state)
        smooth = float(rho)
        if k % 50 == 0 or smooth > MARGIN:
            print(f"  step {k:4d}: sound smooth robustness {smooth:+.4f}")
        if smooth > MARGIN:
            break  # keep the waypoints that reached the margin, not the update after them
        waypoints = updated
    else:
        print(f"not met after {args.steps} steps", file=sys.stderr)
        return 1

    signal = np.asarray(path(waypoints))
    exact = float(stljax.robustness(spec, signal))
    print(f"met after {k} steps: sound smooth robustness {smooth:+.4f} <= exact robustness "
          f"{exact:+.4f}")
    if not (exact > 0 and smooth <= exact):
        print("the exact robustness contradicts the sound bound", file=sys.stderr)
        return 1
    np.savetxt(out / "path.csv", signal, delimiter=",", header="x,y", comments="", fmt="%.6f")
    print(f"path written to {out / 'path.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
