"""Views of the kernels' flat arrays by section (:mod:`.layout`), as numba intrinsics/kernels.

``vec(work, spec, S.tau)`` is the section ``tau`` of ``work`` (all its entries, flat),
``mat`` its 2-D and ``ten`` its 3-D shape as the layout declares it, ``head`` and
``head_rows`` its first entries or rows. Each reads the section's offset and shape from
``spec``'s section table, so no kernel repeats a size. The views are carrays over a
workspace array: like :func:`borrowed` arrays they carry no reference count (the
workspace outlives every kernel call).
"""

from __future__ import annotations

from numba import carray, types
from numba.core import cgutils
from numba.extending import intrinsic

from safe_invariance_env._jit import kernel
from safe_invariance_env.shield.compiled.layout import TABLE_COLUMNS, TABLE_START


@intrinsic
def _pointer_at(typingctx, array, offset):
    """The address of ``array[offset]`` as a typed pointer (for :func:`numba.carray`)."""
    signature = types.CPointer(array.dtype)(array, offset)

    def codegen(context, builder, sig, args):
        data = context.make_array(sig.args[0])(context, builder, args[0]).data
        return builder.gep(data, [args[1]])

    return signature, codegen


@intrinsic
def borrowed(typingctx, value):
    """``value`` (an array, or a tuple whose arrays are replaced) without its reference
    count: numba then skips the atomic increments and decrements it makes each time an
    array is bound, passed or dropped (measured: ≈ 14 % of a shielded physics step in
    NRT_incref/NRT_decref). Only for arrays that outlive the kernel call: the caller's."""

    def strip(context, builder, array_type, array):
        view = context.make_array(array_type)(context, builder, array)
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        view.parent = cgutils.get_null_value(view.parent.type)
        return view._getvalue()

    def codegen(context, builder, sig, args):
        kind, value = sig.args[0], args[0]
        if isinstance(kind, types.Array):
            return strip(context, builder, kind, value)
        for i, item in enumerate(kind):
            if isinstance(item, types.Array):
                item_value = builder.extract_value(value, i)
                value = builder.insert_value(value, strip(context, builder, item, item_value), i)
        return value

    if isinstance(value, types.Array | types.BaseTuple):
        return value(value), codegen
    return None


@kernel
def vec(array, spec, section):
    """Section ``section`` of ``array``, flat (all its entries)."""
    at = TABLE_START + TABLE_COLUMNS * section
    return carray(_pointer_at(array, spec[at]), spec[at + 1] * spec[at + 2] * spec[at + 3])


@kernel
def mat(array, spec, section):
    """Section ``section`` of ``array`` as its declared (rows, columns)."""
    at = TABLE_START + TABLE_COLUMNS * section
    return carray(_pointer_at(array, spec[at]), (spec[at + 1], spec[at + 2] * spec[at + 3]))


@kernel
def ten(array, spec, section):
    """Section ``section`` of ``array`` in its declared three dimensions."""
    at = TABLE_START + TABLE_COLUMNS * section
    return carray(_pointer_at(array, spec[at]), (spec[at + 1], spec[at + 2], spec[at + 3]))


@kernel
def head(array, spec, section, count):
    """The first ``count`` entries of section ``section`` of ``array``."""
    return carray(_pointer_at(array, spec[TABLE_START + TABLE_COLUMNS * section]), count)


@kernel
def head_rows(array, spec, section, count):
    """The first ``count`` rows of the 2-D section ``section`` of ``array``."""
    at = TABLE_START + TABLE_COLUMNS * section
    return carray(_pointer_at(array, spec[at]), (count, spec[at + 2] * spec[at + 3]))


@kernel
def shaped(flat, rows, cols):
    """The first rows × cols entries of the contiguous ``flat`` as a C-ordered matrix view."""
    return carray(_pointer_at(flat, 0), (rows, cols))
