"""Compiled kernels for the control cycle's small numeric bodies: numba, or the same Python without it.

A control cycle works on 3-, 6- and 7-vectors. A numpy call on such an array costs 3,500–5,000
machine instructions of dispatch whatever it computes, so a cycle written as numpy calls is mostly
dispatch (measured under callgrind: 810,000 instructions a cycle, where pink's whole solve_ik takes
620,000). A numba kernel costs about 1,500 instructions plus 1,000 per array it is handed, then runs
its loops at the speed of C: the few places where many small numpy calls sit together are one kernel
each (:func:`kernel`), written as plain loops over floats.

The kernels are ordinary Python functions too: without numba (or with ``HISAR_NO_JIT=1``) they run
as they are, slower and with the same results, so the library never depends on the compiler to be
right. Compiled kernels are cached next to their modules (numba's ``cache=True``), so only the first
process after a change compiles them.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

try:
    if os.environ.get("HISAR_NO_JIT"):
        raise ImportError("HISAR_NO_JIT is set")
    import numba

    COMPILED = True
except ImportError:  # the kernels run as plain Python
    numba = None
    COMPILED = False


def kernel(function: F) -> F:
    """Compile ``function`` with numba (nopython, cached; division by zero gives inf or NaN as numpy
    does, never an exception), or return it as it is when numba is not there."""
    if numba is None:
        return function
    return numba.njit(cache=True, nogil=True, error_model="numpy")(function)  # type: ignore[no-any-return]
