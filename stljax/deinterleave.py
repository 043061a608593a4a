"""The channel copy of 4-channel float32 trajectories as explicit vector shuffles.

LLVM does not vectorise ``plane[t] = x[t, c]`` on an interleaved ``(T, 4)`` trajectory (about
one cycle per sample). `copy_four` loads eight steps as four 8-lane vectors, transposes them
with in-lane unpacks and one lane permutation per channel (the 4x4 transpose of SSE, twice),
and on the same vectors runs the fused engine's range check (the largest magnitude bit
pattern), so that the pass that brings the trajectory from memory does both. Four float32
channels are the common case (the 2D double integrator's ``[x, y, vx, vy]``); other layouts
take the scalar loops of `stljax.native.copy_checked`.
"""

from __future__ import annotations

from llvmlite import ir
from numba.core import cgutils
from numba.core import types
from numba.extending import intrinsic
from numba.extending import overload

_LANES = 8
# unpcklps / unpckhps of two 8-lane vectors (within each 128-bit half)
_LOW = [0, 8, 1, 9, 4, 12, 5, 13]
_HIGH = [2, 10, 3, 11, 6, 14, 7, 15]
# unpcklpd / unpckhpd, as float lanes
_LOW_PAIRS = [0, 1, 8, 9, 4, 5, 12, 13]
_HIGH_PAIRS = [2, 3, 10, 11, 6, 7, 14, 15]
# the transposed lanes hold steps 0 2 4 6 1 3 5 7: back in order
_ORDER = [0, 4, 1, 5, 2, 6, 3, 7]


@intrinsic
def copy_four_blocks(typingctx, flat, planes, rows, limit_bits):  # noqa: ANN001, ANN202
    """``planes[rows[c], s] = flat[4 s + c]`` for the steps ``s`` of whole blocks of eight,
    for each channel ``c`` with ``rows[c] >= 0`` (``rows``: a 4-tuple of ints); ``flat`` is a
    float32 trajectory of 4 channels, C-contiguous. Returns whether every sample read has a
    magnitude bit pattern ``<= limit_bits`` (`stljax.native.within`, on the loaded vectors)."""
    if not (isinstance(flat, types.Array) and flat.dtype == types.float32
            and isinstance(rows, types.UniTuple) and rows.count == 4
            and isinstance(limit_bits, types.Integer)):
        return None
    signature = types.boolean(flat, planes, rows, limit_bits)

    def codegen(context, builder, sig, args):
        src = context.make_array(sig.args[0])(context, builder, args[0])
        dst = context.make_array(sig.args[1])(context, builder, args[1])
        targets = cgutils.unpack_tuple(builder, args[2], 4)
        vector = ir.VectorType(ir.FloatType(), _LANES)
        (length,) = cgutils.unpack_tuple(builder, src.shape, 1)
        _, row_length = cgutils.unpack_tuple(builder, dst.shape, 2)
        blocks = builder.udiv(length, ir.Constant(length.type, 4 * _LANES))
        int32 = ir.IntType(32)
        bits = ir.VectorType(int32, _LANES)
        smax = cgutils.get_or_insert_function(builder.module, ir.FunctionType(bits, [bits, bits]),
                                              "llvm.smax.v8i32")
        largest = cgutils.alloca_once_value(builder, ir.Constant(bits, [0] * _LANES))
        magnitude = ir.Constant(bits, [0x7FFFFFFF] * _LANES)

        def shuffle(a, b, mask):
            return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(ir.IntType(32),
                                                                          _LANES), mask))

        with cgutils.for_range(builder, blocks) as loop:
            block = loop.index
            base = builder.mul(block, ir.Constant(block.type, 4 * _LANES))
            v = []
            for j in range(4):
                at = builder.add(base, ir.Constant(base.type, j * _LANES))
                pointer = builder.bitcast(builder.gep(src.data, [at]), vector.as_pointer())
                v.append(builder.load(pointer, align=4))
                size = builder.and_(builder.bitcast(v[-1], bits), magnitude)
                builder.store(builder.call(smax, [builder.load(largest), size]), largest)
            t0, t1 = shuffle(v[0], v[1], _LOW), shuffle(v[0], v[1], _HIGH)
            t2, t3 = shuffle(v[2], v[3], _LOW), shuffle(v[2], v[3], _HIGH)
            channels = [shuffle(t0, t2, _LOW_PAIRS), shuffle(t0, t2, _HIGH_PAIRS),
                        shuffle(t1, t3, _LOW_PAIRS), shuffle(t1, t3, _HIGH_PAIRS)]
            first = builder.mul(block, ir.Constant(block.type, _LANES))
            undefined = ir.Constant(vector, None)
            for c in range(4):
                target = targets[c]
                wanted = builder.icmp_signed(">=", target, ir.Constant(target.type, 0))
                with builder.if_then(wanted, likely=True):
                    offset = builder.add(builder.mul(target, row_length), first)
                    pointer = builder.bitcast(builder.gep(dst.data, [offset]),
                                              vector.as_pointer())
                    builder.store(shuffle(channels[c], undefined, _ORDER), pointer, align=4)
        reduce = cgutils.get_or_insert_function(builder.module, ir.FunctionType(int32, [bits]),
                                                "llvm.vector.reduce.smax.v8i32")
        top = builder.call(reduce, [builder.load(largest)])
        limit = builder.trunc(args[3], int32) if args[3].type.width > 32 else args[3]
        return builder.icmp_signed("<=", top, limit)

    return signature, codegen


def copy_four(x, planes, rows, limit_bits):  # noqa: ANN001, ANN201 (numba only: overload)
    """``planes[rows[c], :S] = x[:S, c]`` for the whole blocks of eight steps ``S`` of a
    ``(T, 4)`` C-contiguous trajectory, each channel with ``rows[c] >= 0``, and whether those
    samples pass the range check; returns ``(S, ok)``: ``S = 0`` for float64 (the caller does
    the rest)."""
    raise NotImplementedError("numba only")


@overload(copy_four, jit_options={"cache": True, "nogil": True})
def _copy_four(x, planes, rows, limit_bits):  # noqa: ANN001, ANN202 (numba typing)
    if x.dtype == types.float32:
        def impl(x, planes, rows, limit_bits):
            ok = copy_four_blocks(x.reshape(-1), planes, rows, limit_bits)
            return x.shape[0] // _LANES * _LANES, ok
    else:
        def impl(x, planes, rows, limit_bits):
            return 0, True
    return impl
