"""The project's Numba settings: one ``jit`` for every compiled kernel, and its array types.

Kernels are compiled with an explicit signature, so each is compiled — or loaded from the
cache in ``__pycache__`` — when its module is imported, never on a first call inside a
timed loop, and a new array layout never triggers a compilation (the types below accept
any layout). Inputs are typed read-only, which also accepts writeable arrays; division
follows numpy (``error_model="numpy"``: inf or nan, no exception). Not imported by
:mod:`rbc`'s package: processes that compile nothing do not load Numba.
"""

from __future__ import annotations

import numba

#: A float64 scalar.
F8 = numba.float64
#: Arrays written to (outputs, scratch), any layout.
VECTOR = numba.float64[:]
MATRIX = numba.float64[:, :]
STACK = numba.float64[:, :, :]
#: Arrays only read, any layout.
IN_VECTOR = numba.types.Array(numba.float64, 1, "A", readonly=True)
IN_MATRIX = numba.types.Array(numba.float64, 2, "A", readonly=True)
IN_STACK = numba.types.Array(numba.float64, 3, "A", readonly=True)
IN_INDEX = numba.types.Array(numba.intp, 1, "A", readonly=True)
IN_INDEX_MATRIX = numba.types.Array(numba.intp, 2, "A", readonly=True)


def jit(signature):
    """``numba.njit`` with the project's settings and an explicit (eager) ``signature``."""
    return numba.njit(signature, cache=True, nogil=True, error_model="numpy")
