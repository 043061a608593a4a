"""NaN-propagating float min and max as LLVM intrinsics, for the compiled CPU engines.

``np.minimum`` on scalars compiles to a compare and select that LLVM does not vectorise as a
reduction (``acc = np.minimum(acc, x[k])`` runs one sample at a time). `minimum` and `maximum`
are ``llvm.minimum`` / ``llvm.maximum``: NaN if either operand is NaN, as the JAX kernels, and
LLVM vectorises both elementwise loops and reductions of them.

`flush_denormals` and `restore_float_mode` set and restore XLA:CPU's floating-point mode
(FTZ and DAZ in the MXCSR) in the calling thread, so that the CPU engines round as the JAX
kernels do (`stljax.kernels.evaluation`, module doc).
"""

from __future__ import annotations

import platform

import numpy as np
from llvmlite import ir
from numba import njit
from numba.core import cgutils
from numba.core import types
from numba.extending import intrinsic


def _binary(name: str):  # noqa: ANN202 (a numba intrinsic)
    @intrinsic
    def op(typingctx, a, b):  # noqa: ANN001, ANN202 (numba typing)
        if not (isinstance(a, types.Float) and a == b):
            return None

        def codegen(context, builder, sig, args):
            value_type = args[0].type
            suffix = "f32" if value_type == ir.FloatType() else "f64"
            function = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(value_type, [value_type, value_type]),
                f"llvm.{name}.{suffix}")
            return builder.call(function, args)

        return a(a, b), codegen

    op.__name__ = op.__qualname__ = name
    return op


#: ``minimum(a, b)``: the smaller float, NaN if either is NaN (same-dtype operands).
minimum = _binary("minimum")
#: ``maximum(a, b)``: the larger float, NaN if either is NaN (same-dtype operands).
maximum = _binary("maximum")


# ---------------------------------------------------------------------------------------------
# The floating-point environment of XLA:CPU

#: MXCSR bits: flush results below the smallest normal to zero (FTZ), and read such inputs as
#: zero (DAZ); XLA:CPU runs its kernels with both set.
_FTZ_DAZ = 0x8040

_X86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")


def _csr_call(builder, name: str, pointer):  # noqa: ANN001, ANN202 (llvmlite)
    function = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(ir.VoidType(), [pointer.type]), f"llvm.x86.sse.{name}")
    builder.call(function, [pointer])


@intrinsic
def _set_ftz_daz(typingctx):  # noqa: ANN001, ANN202 (numba typing)
    def codegen(context, builder, sig, args):
        if not _X86:
            return ir.Constant(ir.IntType(32), 0)
        slot = cgutils.alloca_once(builder, ir.IntType(32))
        _csr_call(builder, "stmxcsr", slot)
        before = builder.load(slot)
        builder.store(builder.or_(before, ir.Constant(ir.IntType(32), _FTZ_DAZ)), slot)
        _csr_call(builder, "ldmxcsr", slot)
        return before

    return types.int32(), codegen


@intrinsic
def _set_csr(typingctx, before):  # noqa: ANN001, ANN202 (numba typing)
    if before != types.int32:
        return None

    def codegen(context, builder, sig, args):
        if _X86:
            slot = cgutils.alloca_once(builder, ir.IntType(32))
            builder.store(args[0], slot)
            _csr_call(builder, "ldmxcsr", slot)
        return context.get_dummy_value()

    return types.void(types.int32), codegen


@njit(cache=True, nogil=True)
def flush_denormals() -> int:
    """Set FTZ and DAZ in the calling thread's MXCSR, as XLA:CPU runs its kernels, and return
    the previous MXCSR for `restore_float_mode` (0 and nothing done off x86). Called from
    Python around a kernel, never inside one: LLVM does not order floating-point arithmetic
    against a change of the mode within a function."""
    return _set_ftz_daz()


@njit(cache=True, nogil=True)
def restore_float_mode(before: int) -> None:
    """Put back the MXCSR that `flush_denormals` returned."""
    _set_csr(np.int32(before))
