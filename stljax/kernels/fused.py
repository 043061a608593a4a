"""The fused CPU engine: numba kernels generated per formula structure (`stljax.kernels.codegen`).

The native engine (`stljax.kernels.native`) interprets a program one pass per instruction, so the
obstacle of a navigation spec costs a pass per face and its windows a pass per level. Here the
program is compiled with ``fuse_pointwise`` (each sub-formula without a temporal operator is one
EXPR instruction) and code is generated for it:

* robustness at one time of a flat formula (every temporal operator, future or past, over
  pointwise operands, `stljax.kernels.codegen.is_flat`) runs a whole generated kernel: one loop
  per window that evaluates and reduces at once, no rows in between;
* anything else runs an interpreter (compiled once per dtype) that calls the generated
  ``expressions`` for the EXPR instructions and `stljax.kernels.native.execute` for the others
  (the native engine's loops: traces of past-time operators run there).

The generated source depends on the structure only, never on the coefficients, window bounds
or signal length, so changing a region's numbers does not compile again. It is written to a
file in `cache_directory` under the hash of its text and compiled by numba with
``cache=True``: a new structure compiles once, then loads from disk (docs/performance.md).

Exactness. The generated loops run with ``fastmath={"nnan", "nsz"}`` (LLVM's plain vector
min/max), which is exact where no NaN arises: before a trajectory is evaluated, one pass
checks that every sample has ``|x| <= limit`` (`fast_limit`: no predicate can overflow; the
check compares bit patterns, which no floating-point flag can fold away).
Trajectories that fail it (a NaN, an infinity, a huge value) are evaluated again by the native
engine, exactly. Every predicate is summed in the order of the other engines, with no fused
multiply-add and in XLA:CPU's floating-point mode (FTZ and DAZ,
`stljax.kernels.native.run_in_slices`),
so the engines agree to the bit (up to the sign of a zero, which ``nsz`` leaves free).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from types import ModuleType

import numba
import numpy as np
from numba import types

from stljax.kernels import codegen
from stljax.kernels import intrinsics
from stljax.kernels import native
from stljax.kernels import program as P
from stljax.kernels.evaluation import PlanNode
from stljax.language.formula import Predicate

#: Environment variable naming the directory of the generated kernels (and numba's cache of
#: them); default ``$XDG_CACHE_HOME/stlkit/fused`` or ``~/.cache/stlkit/fused``.
CACHE_ENV = "STLKIT_CACHE_DIR"


def cache_directory() -> Path:
    """Where the generated kernels are written (`CACHE_ENV`, else the user cache)."""
    explicit = os.environ.get(CACHE_ENV)
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "stlkit" / "fused"


def fast_limit(tables: P.PredicateTables, dtype: np.dtype) -> np.generic:
    """The largest ``|x|`` for which no predicate ``a . x - b`` (nor a partial sum) can
    overflow: ``sum |a| * limit + |b| <= max / 2`` for every predicate, in ``dtype``
    (-1 when none is, so that every trajectory takes the exact path)."""
    top = float(np.finfo(dtype).max) / 2
    scale = np.abs(tables.weights.astype(np.float64)).sum(axis=1)
    room = top - np.abs(tables.bounds.astype(np.float64))
    with np.errstate(over="ignore"):  # top * s may overflow to inf: then room / s is finite
        limits = [top if r >= top * s else r / s for r, s in zip(room, scale, strict=True)
                  if s > 0]
    limit = min(limits, default=top)
    if not limit > 0:
        return dtype.type(-1)
    typed = dtype.type(limit)
    return typed if float(typed) <= limit else np.nextafter(typed, dtype.type(0))


def run(
    plan: PlanNode,
    predicates: tuple[Predicate, ...],
    signal: np.ndarray,
    lo: int,
    hi: int,
    *,
    strict: bool,
    truncate: bool,
    nan_anywhere: bool,
) -> np.ndarray:
    """``(B, hi - lo + 1)`` robustness (64-byte aligned) of ``plan`` at the times ``lo..hi`` of
    a ``(B, T, n)`` float32/float64 batch, as `stljax.kernels.native.run` gives it."""
    B, T, _ = signal.shape
    dtype = signal.dtype
    prog, flat, expressions = _compiled(plan, tuple(p.channels for p in predicates), T, lo, hi,
                                        strict, truncate, dtype.name)
    tab = native.tables(predicates, dtype)
    limit = _limit(predicates, dtype)
    out = native.aligned_empty((B, prog.n_out), dtype)
    bad = np.zeros(B, np.bool_)
    signal = np.ascontiguousarray(signal).view()
    signal.flags.writeable = False  # one compiled signature for JAX's read-only buffers too
    fill = native.nan_fill()
    if flat is not None:
        def piece(start: int, stop: int) -> None:
            flat(signal[start:stop], prog.ops, tab.weights, tab.bounds, tab.used, strict, limit,
                 fill, out[start:stop], bad[start:stop])
    else:
        interpreter = _interpreter(dtype.name)

        def piece(start: int, stop: int) -> None:
            interpreter(signal[start:stop], prog.ops, prog.args, tab.rows, tab.weights,
                        tab.counts, tab.bounds, tab.used, prog.row_length, prog.out_lo, strict,
                        limit, fill, expressions, out[start:stop], bad[start:stop])

    native.run_in_slices(B, T, piece)
    exact = np.flatnonzero(bad)
    if exact.size:
        out[exact] = native.run(plan, predicates, signal[exact], lo, hi, strict=strict,
                                truncate=truncate, nan_anywhere=nan_anywhere)
    return out


@functools.lru_cache(maxsize=256)
def _compiled(plan: PlanNode, channels: tuple[tuple[int, ...], ...], T: int, lo: int, hi: int,
              strict: bool, truncate: bool, dtype: str):  # noqa: ANN202 (numba dispatchers)
    """The fused program and its generated code: the flat kernel (or None) and the
    interpreter's ``expressions`` (or None)."""
    prog = P.compile_program(plan, T, lo, hi, strict=strict, truncate=truncate,
                             fuse_pointwise=True)
    if codegen.is_flat(prog):
        return prog, _module(codegen.flat_source(codegen.structure(prog), channels,
                                                 dtype)).kernel, None
    source = codegen.expressions_source(prog.expressions, channels, dtype)
    return prog, None, _module(source).expressions


@functools.lru_cache(maxsize=256)
def _limit(predicates: tuple[Predicate, ...], dtype: np.dtype) -> int:
    """`fast_limit` as `stljax.kernels.native.within` compares it (its bit pattern)."""
    return native.limit_bits(fast_limit(native.tables(predicates, dtype), dtype))


# ---------------------------------------------------------------------------------------------
# The interpreter (compiled once per dtype)


@functools.cache
def _interpreter(dtype: str):  # noqa: ANN202 (a numba dispatcher)
    """`stljax.kernels.native.evaluate_fused_batch` compiled for one dtype (cached on disk
    by numba): the expressions are a first-class function argument, so one compiled
    interpreter serves every formula."""
    f = getattr(types, dtype)
    row, matrix, ints = f[::1], f[:, ::1], types.int64[::1]
    signature = types.void(
        types.Array(f, 3, "C", readonly=True), types.int64[:, ::1], ints, types.int64[:, ::1],
        matrix, ints, row, ints,
        types.int64, types.int64, types.boolean, types.int64, types.boolean,
        types.FunctionType(_expression_type(f)),
        matrix, types.boolean[::1],
    )
    jit = numba.njit(signature, cache=True, nogil=True, error_model="numpy")
    return jit(native.evaluate_fused_batch)


def _expression_type(f: types.Float) -> types.Signature:
    """``expressions(k, planes, lo, hi, row, weights, bounds)``: EXPR ``k`` into ``row``."""
    return types.void(types.int64, f[:, ::1], types.int64, types.int64, f[::1], f[:, ::1],
                      f[::1])


# ---------------------------------------------------------------------------------------------
# Loading


@functools.lru_cache(maxsize=256)
def _module(source: str) -> ModuleType:
    """The generated module of ``source`` (written once, under its hash), imported: numba
    compiles its functions, or loads them from its cache."""
    source = f"# stljax engine {_engine_stamp()}\n{source}"
    digest = hashlib.sha256(source.encode()).hexdigest()[:20]
    name = f"stljax_fused_{digest}"
    path = _write(f"{name}.py", source)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's cache finds the function's module by name
    spec.loader.exec_module(module)
    return module


@functools.cache
def _engine_stamp() -> str:
    """A hash of the modules that generated code calls or is generated by: numba's cache of a
    generated file does not see a change in a function it calls, so a new engine writes new
    files instead."""
    digest = hashlib.sha256()
    for module in (native, codegen, P, intrinsics):
        digest.update(Path(module.__file__).read_bytes())
    return digest.hexdigest()[:16]


def _write(filename: str, source: str) -> Path:
    """The file holding ``source``: in `cache_directory` (left alone when it exists, so that
    numba's cache of it stays valid), or in a private temporary directory when that cannot
    be written."""
    for directory in (cache_directory(), None):
        try:
            if directory is None:
                directory = Path(tempfile.mkdtemp(prefix="stlkit-fused-"))
            path = directory / filename
            if path.exists() and path.read_text() == source:
                return path
            directory.mkdir(parents=True, exist_ok=True)
            partial = directory / f".{filename}.{os.getpid()}"
            partial.write_text(source)
            os.replace(partial, path)
            return path
        except OSError:
            continue
    raise OSError("cannot write the fused kernel's source anywhere")  # pragma: no cover
