"""``njit`` for the compiled hot-path pieces that allocate nothing.

numba counts references to every array a compiled function receives: an atomic increment
on entry and a decrement on each exit, unless LLVM inlines the call and prunes the pair,
which it does not for functions with loops such as the table lookups. Called millions of
times per second from the batch kernels, that bookkeeping cost more than the work: a
41-entry gravity lookup took 41 ns per call with it and 14 ns without, with bit-identical
results. A function compiled without numba's runtime (``_nrt=False``) does no reference
counting; it must not allocate arrays (numba refuses to compile one that does), which is
what this decorator asserts about the function. The arrays it receives are owned by the
caller for the whole call, so nothing can free them meanwhile.

``_nrt`` is a numba target option (``numba.core.options.DefaultOptions``); where a numba
version lacks it, this is plain ``njit``.
"""

from __future__ import annotations

from numba import njit
from numba.core.options import DefaultOptions

__all__ = ["njit_noalloc", "NO_RUNTIME"]

#: whether functions decorated here are compiled without numba's runtime
NO_RUNTIME = hasattr(DefaultOptions, "_nrt")
_OPTS = {"_nrt": False} if NO_RUNTIME else {}


def njit_noalloc(**options):
    """``numba.njit(**options)`` without numba's runtime (no reference counting).

    ``fastmath`` defaults to ``False`` explicitly: numba lets a function whose options do
    not set it inherit the *caller's* fastmath flags when the caller's compilation is what
    compiles it first, so a table lookup first reached from a kernel with FMA contraction
    would round differently from one first called from Python (seen in the tests: 1 ulp),
    depending on the order of compilation."""
    options.setdefault("fastmath", False)
    return njit(**_OPTS, **options)
