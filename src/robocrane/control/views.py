"""A 2-D view of a run of a 1-D buffer, for compiled code, without ``reshape``'s cost.

Inside numba, ``buf[off:off + r * c].reshape((r, c))`` goes through numba's
general reshape (a shape normalisation with its error checks, compiled as a
separate function): about 70 ns on the target machine, and the control cycle
carves some thirty matrices per cycle out of its packed buffers and
workspaces. :func:`view2d` builds the same C-contiguous view directly (a few
nanoseconds): same data pointer, shape ``(rows, cols)``, strides
``(cols·itemsize, itemsize)``, sharing the buffer's memory (and keeping it
alive, as a slice does). Like indexing with bounds checks off, it does not
check that ``off + rows·cols`` fits in the buffer: its callers use fixed
layouts (:mod:`robocrane.control.cycle`) and sized workspaces.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

from numba import types
from numba.core import cgutils
from numba.core.imputils import impl_ret_borrowed
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array


@intrinsic
def _view2d(typingctx: Any, buf: Any, off: Any, rows: Any, cols: Any) -> Any:
    """``buf[off:off + rows * cols].reshape((rows, cols))`` for a C-contiguous 1-D
    ``buf`` (compiled code only)."""
    if not (isinstance(buf, types.Array) and buf.ndim == 1 and buf.layout == "C"
            and all(isinstance(t, types.Integer) for t in (off, rows, cols))):
        return None
    sig = types.Array(buf.dtype, 2, "C")(buf, off, rows, cols)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        src = make_array(sig.args[0])(context, builder, value=args[0])
        out = make_array(sig.return_type)(context, builder)
        off_v, rows_v, cols_v = (context.cast(builder, v, t, types.intp)
                                 for v, t in zip(args[1:], sig.args[1:], strict=True))
        itemsize = context.get_constant(
            types.intp, context.get_abi_sizeof(context.get_data_type(sig.args[0].dtype)))
        populate_array(out, data=builder.gep(src.data, [off_v], inbounds=True),
                       shape=cgutils.pack_array(builder, [rows_v, cols_v]),
                       strides=cgutils.pack_array(builder, [builder.mul(cols_v, itemsize),
                                                            itemsize]),
                       itemsize=itemsize, meminfo=src.meminfo, parent=src.parent)
        return impl_ret_borrowed(context, builder, sig.return_type, out._getvalue())

    return sig, codegen


view2d = cast("Callable[[Any, int, int, int], Any]", _view2d)
"""``view2d(buf, off, rows, cols)`` (the intrinsic, typed as its compiled callers see it)."""
