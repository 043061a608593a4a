"""NaN-propagating float min and max as LLVM intrinsics, for the compiled CPU engines.

``np.minimum`` on scalars compiles to a compare and select that LLVM does not vectorise as a
reduction (``acc = np.minimum(acc, x[k])`` runs one sample at a time). `minimum` and `maximum`
are ``llvm.minimum`` / ``llvm.maximum``: NaN if either operand is NaN, as the JAX kernels, and
LLVM vectorises both elementwise loops and reductions of them.
"""

from __future__ import annotations

from llvmlite import ir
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
