"""The compiler every formula of biotrack goes through, and the types of the model functions.

Each formula is written once, as a numba function over scalars or small arrays; the batch functions,
the objects, the online API and the tests all call that same compiled code, cached on disk between
processes (set ``NUMBA_DISABLE_JIT=1`` to run it as plain Python, e.g. under a debugger).

Model functions (a filter's f, h and their Jacobians) are passed to the kernels as first-class
functions of fixed signature, so one compiled, cached kernel serves every model, the user's included.
"""

import numba
from numba import types

jit = numba.njit(cache=True)
"""Compile a kernel (no Python objects inside, cached on disk between processes)."""

vec = types.float64[::1]
mat = types.float64[:, ::1]
mats = types.float64[:, :, ::1]
mask = types.boolean[::1]

PROCESS_FN = types.FunctionType(vec(vec, vec, types.float64, vec))
"""f(x, u, dt, params) -> x_next, or a Jacobian with ``PROCESS_JACOBIAN_FN``."""
PROCESS_JACOBIAN_FN = types.FunctionType(mat(vec, vec, types.float64, vec))
MEASUREMENT_FN = types.FunctionType(vec(vec, vec))
"""h(x, params) -> z, or its Jacobian with ``MEASUREMENT_JACOBIAN_FN``."""
MEASUREMENT_JACOBIAN_FN = types.FunctionType(mat(vec, vec))


def kernel(signature):
    """Compile with a fixed signature (needed where model functions are arguments), cached."""
    return numba.njit(signature, cache=True)
