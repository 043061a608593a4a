"""The channel copy of 4-channel trajectories as explicit vector shuffles.

LLVM does not vectorise ``plane[t] = x[t, c]`` on an interleaved ``(T, 4)`` trajectory (about
one cycle per sample). `copy_four` loads a block of steps as four 32-byte vectors (eight
float32 steps or four float64), transposes them with in-lane unpacks and lane permutations
(the 4x4 transpose of SSE), and on the same vectors runs the fused engine's range check (the
largest magnitude bit pattern), so that the pass that brings the trajectory from memory does
both. Four channels are the common case (the 2D double integrator's ``[x, y, vx, vy]``);
other layouts take the scalar loops of `stljax.kernels.native.copy_checked`.
"""

from __future__ import annotations

from dataclasses import dataclass

from llvmlite import ir
from numba.core import cgutils
from numba.core import types
from numba.extending import intrinsic
from numba.extending import overload


@dataclass(frozen=True)
class _Layout:
    """The shuffles of one dtype: ``lanes`` per 32-byte vector; the first level pairs rows of
    two vectors (``low``/``high``), the second pairs those (``low2``/``high2``), and
    ``order`` (or None) puts the steps back in order."""

    lanes: int
    low: list[int]
    high: list[int]
    low2: list[int]
    high2: list[int]
    order: list[int] | None


_LAYOUTS = {
    # float32, 8 lanes (two steps per vector): unpcklps/unpckhps, then unpcklpd/unpckhpd as
    # float lanes; the lanes then hold steps 0 2 4 6 1 3 5 7
    32: _Layout(8, [0, 8, 1, 9, 4, 12, 5, 13], [2, 10, 3, 11, 6, 14, 7, 15],
                [0, 1, 8, 9, 4, 5, 12, 13], [2, 3, 10, 11, 6, 7, 14, 15],
                [0, 4, 1, 5, 2, 6, 3, 7]),
    # float64, 4 lanes (one step per vector): unpcklpd/unpckhpd, then vperm2f128
    64: _Layout(4, [0, 4, 2, 6], [1, 5, 3, 7], [0, 1, 4, 5], [2, 3, 6, 7], None),
}


@intrinsic
def copy_four_blocks(typingctx, flat, planes, rows, limit_bits):  # noqa: ANN001, ANN202
    """``planes[rows[c], s] = flat[4 s + c]`` for the steps ``s`` of whole blocks (8 steps in
    float32, 4 in float64), for each channel ``c`` with ``rows[c] >= 0`` (``rows``: a 4-tuple
    of ints); ``flat`` is a trajectory of 4 channels, C-contiguous. Returns whether every
    sample read has a magnitude bit pattern ``<= limit_bits`` (`stljax.kernels.native.within`, on
    the
    loaded vectors)."""
    if not (isinstance(flat, types.Array) and flat.dtype in (types.float32, types.float64)
            and isinstance(rows, types.UniTuple) and rows.count == 4
            and isinstance(limit_bits, types.Integer)):
        return None
    signature = types.boolean(flat, planes, rows, limit_bits)
    width = flat.dtype.bitwidth
    layout = _LAYOUTS[width]
    lanes = layout.lanes

    def codegen(context, builder, sig, args):
        src = context.make_array(sig.args[0])(context, builder, args[0])
        dst = context.make_array(sig.args[1])(context, builder, args[1])
        targets = cgutils.unpack_tuple(builder, args[2], 4)
        scalar = context.get_data_type(sig.args[0].dtype)
        vector = ir.VectorType(scalar, lanes)
        (length,) = cgutils.unpack_tuple(builder, src.shape, 1)
        _, row_length = cgutils.unpack_tuple(builder, dst.shape, 2)
        blocks = builder.udiv(length, ir.Constant(length.type, 4 * lanes))
        integer = ir.IntType(width)
        bits = ir.VectorType(integer, lanes)
        smax = cgutils.get_or_insert_function(builder.module, ir.FunctionType(bits, [bits, bits]),
                                              f"llvm.smax.v{lanes}i{width}")
        largest = cgutils.alloca_once_value(builder, ir.Constant(bits, [0] * lanes))
        magnitude = ir.Constant(bits, [2 ** (width - 1) - 1] * lanes)
        undefined = ir.Constant(vector, None)

        def shuffle(a, b, mask):
            return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(ir.IntType(32),
                                                                          lanes), mask))

        with cgutils.for_range(builder, blocks) as loop:
            block = loop.index
            base = builder.mul(block, ir.Constant(block.type, 4 * lanes))
            v = []
            for j in range(4):
                at = builder.add(base, ir.Constant(base.type, j * lanes))
                pointer = builder.bitcast(builder.gep(src.data, [at]), vector.as_pointer())
                v.append(builder.load(pointer, align=width // 8))
                size = builder.and_(builder.bitcast(v[-1], bits), magnitude)
                builder.store(builder.call(smax, [builder.load(largest), size]), largest)
            t0, t1 = shuffle(v[0], v[1], layout.low), shuffle(v[0], v[1], layout.high)
            t2, t3 = shuffle(v[2], v[3], layout.low), shuffle(v[2], v[3], layout.high)
            if width == 32:
                channels = [shuffle(t0, t2, layout.low2), shuffle(t0, t2, layout.high2),
                            shuffle(t1, t3, layout.low2), shuffle(t1, t3, layout.high2)]
            else:  # t0 holds channels 0 and 2 of steps 0, 1; t1 channels 1 and 3
                channels = [shuffle(t0, t2, layout.low2), shuffle(t1, t3, layout.low2),
                            shuffle(t0, t2, layout.high2), shuffle(t1, t3, layout.high2)]
            first = builder.mul(block, ir.Constant(block.type, lanes))
            for c in range(4):
                target = targets[c]
                wanted = builder.icmp_signed(">=", target, ir.Constant(target.type, 0))
                with builder.if_then(wanted, likely=True):
                    offset = builder.add(builder.mul(target, row_length), first)
                    pointer = builder.bitcast(builder.gep(dst.data, [offset]),
                                              vector.as_pointer())
                    value = channels[c] if layout.order is None else shuffle(
                        channels[c], undefined, layout.order)
                    builder.store(value, pointer, align=width // 8)
        reduce = cgutils.get_or_insert_function(builder.module, ir.FunctionType(integer, [bits]),
                                                f"llvm.vector.reduce.smax.v{lanes}i{width}")
        top = builder.call(reduce, [builder.load(largest)])
        limit = args[3]
        if limit.type.width > width:
            limit = builder.trunc(limit, integer)
        elif limit.type.width < width:
            limit = builder.sext(limit, integer)
        return builder.icmp_signed("<=", top, limit)

    return signature, codegen


def copy_four(x, planes, rows, limit_bits):  # noqa: ANN001, ANN201 (numba only: overload)
    """``planes[rows[c], :S] = x[:S, c]`` for the whole blocks of steps ``S`` of a ``(T, 4)``
    C-contiguous float32/float64 trajectory, each channel with ``rows[c] >= 0``, and whether
    those samples pass the range check; returns ``(S, ok)`` (the caller does the rest)."""
    raise NotImplementedError("numba only")


@overload(copy_four, jit_options={"cache": True, "nogil": True})
def _copy_four(x, planes, rows, limit_bits):  # noqa: ANN001, ANN202 (numba typing)
    lanes = _LAYOUTS[x.dtype.bitwidth].lanes

    def impl(x, planes, rows, limit_bits):
        ok = copy_four_blocks(x.reshape(-1), planes, rows, limit_bits)
        return x.shape[0] // lanes * lanes, ok

    return impl
