"""Sharding the batch across several devices gives the same results as one device."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

_SCRIPT = textwrap.dedent(
    """
    import json
    import jax
    import numpy as np
    from stljax.language.formula import Predicate, always, eventually, until
    from stljax.verification.trajectories import ArraySource
    from stljax.verification.pipeline import _Plan, _chunk_kernel, verify

    assert jax.device_count() == 2, jax.devices()
    x, y = Predicate((0,), (1.0,), 0.2), Predicate((1,), (-1.0,), 0.1)
    spec = always(x | ~y) & eventually(until(x, y, 0, 3), 1, 4)
    rng = np.random.default_rng(0)
    signals = rng.normal(size=(37, 12, 2))
    signals[5, 3, 0] = np.nan
    ragged = [rng.normal(size=(int(rng.choice([6, 9, 14])), 2)) for _ in range(29)]

    report = {}
    for name, data in (("batch", signals), ("ragged", ragged)):
        for chunk in ((5,) if name == "batch" else (None,)):
            sharded = verify(spec, data, chunk=chunk)
            single = verify(spec, data, chunk=chunk, devices=jax.devices()[:1])
            assert sharded.devices == 2 and single.devices == 1
            for field in ("robustness", "status", "critical_time", "critical_predicate",
                          "invalid", "invalid_step"):
                a, b = getattr(sharded, field), getattr(single, field)
                assert np.array_equal(a, b, equal_nan=True), (name, chunk, field, a, b)
            report[f"{name}-{chunk}"] = int(sharded.satisfied.sum())

    plan = _Plan.build(spec, ArraySource(signals), t=0, chunk=None, n_channels=None,
                       until="inclusive", devices=None)
    placement = plan.placement
    weights, bounds = placement.replicate(plan.weights, plan.bounds)
    block = placement.put(np.zeros((placement.bucket(3, 8, 3), 12, 2)))
    outputs = _chunk_kernel(block, weights, bounds, plan=plan.structure, t=0, strict=False,
                            diagnostics=True)
    report["input_devices"] = len(block.sharding.device_set)
    report["output_devices"] = len(outputs[0].sharding.device_set)
    report["rows"] = block.shape[0]
    print(json.dumps(report))
    """
)


@pytest.mark.slow
def test_sharded_and_unsharded_results_are_identical():
    env = dict(
        os.environ,
        XLA_FLAGS="--xla_force_host_platform_device_count=2",
        JAX_PLATFORMS="cpu",
    )
    run = subprocess.run(
        [sys.executable, "-c", _SCRIPT], capture_output=True, text=True, env=env, timeout=300
    )
    assert run.returncode == 0, run.stderr[-3000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report["input_devices"] == 2 and report["output_devices"] == 2
    assert report["rows"] == 4  # 3 rows padded to a power of two, a multiple of 2 devices
