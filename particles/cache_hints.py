"""A hint to the processor's caches from compiled code: ``prefetch(array, index)``.

numba has no prefetch of its own; this one emits LLVM's ``llvm.prefetch`` (a read, kept
in every cache level), which changes no value and cannot fault: a kernel may hint an
address it may never read.
"""
from __future__ import annotations

from llvmlite import ir
from llvmlite.binding import llvm_version_info
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

# the intrinsic's name carries its pointer type: opaque ("p0") from LLVM 16 on, i8* in
# the typed pointers of LLVM 14 and 15 (llvmlite before 0.45)
_PREFETCH = "llvm.prefetch.p0" if llvm_version_info[0] >= 16 else "llvm.prefetch.p0i8"


@intrinsic
def prefetch(typingctx, array, index):
    """Ask the caches for the line holding ``array[index]`` (a 1-d array, an unsigned
    index: no wraparound, no bounds check)."""
    if not (isinstance(array, types.Array) and array.ndim == 1 and isinstance(index, types.Integer)):
        return None
    signature = types.void(array, index)

    def codegen(context, builder, sig, args):
        array_type = sig.args[0]
        view = context.make_array(array_type)(context, builder, args[0])
        pointer = cgutils.get_item_pointer(context, builder, array_type, view, [args[1]], wraparound=False,
                                           boundscheck=False)
        byte_pointer = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        hint_type = ir.FunctionType(ir.VoidType(), [byte_pointer, i32, i32, i32])
        hint = cgutils.get_or_insert_function(builder.module, hint_type, _PREFETCH)
        # (address, 0: a read, 3: keep in every level, 1: data)
        builder.call(hint, [builder.bitcast(pointer, byte_pointer), i32(0), i32(3), i32(1)])
        return context.get_dummy_value()

    return signature, codegen
