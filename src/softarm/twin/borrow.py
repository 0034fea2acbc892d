"""Borrowed array views for the twin's hot loops (compiled).

numba counts references to every array it passes to a compiled function or slices into a view:
an atomic increment of the array's memory-info block at the callee's entry and an atomic
decrement at its exit. The single-arm tick (:func:`softarm.twin.core.advance`) passes its state,
parameters and scratch views to the physics (four right-hand sides per RK4 step), the PID loops
and the gripper logic, about a hundred such atomic operations per 1 kHz tick; each is a locked
read-modify-write on the same cache line, a full memory barrier that stalls the out-of-order
core, and together they took about half the tick's time (``perf record`` on the bench schedule).

:func:`borrow` returns the same array (same data, shape, strides, dtype) without its
memory-info block, so that numba's reference counts on it and on every view sliced from it are
no-ops (a null check). The arithmetic is untouched: results are bit for bit those of the
original arrays. The owner must outlive the view: a borrowed view is only used inside the
compiled call that made it, while the caller's reference keeps the memory alive, and is never
returned or stored.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

if TYPE_CHECKING:
    from collections.abc import Callable


def _define(typingctx, arr):  # type: ignore[no-untyped-def]
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        # the array struct is (meminfo, parent, nitems, itemsize, data, shape, strides): drop
        # the meminfo (reference counting) and the parent (the Python object)
        val = builder.insert_value(args[0], ir.Constant(args[0].type.elements[0], None), 0)
        return builder.insert_value(val, ir.Constant(args[0].type.elements[1], None), 1)

    return arr(arr), codegen


#: ``borrow(a)``: the array ``a`` without reference counting (compiled code only; see the
#: module docstring for when that is safe).
borrow = cast("Callable[[Any], Any]", intrinsic(_define))
