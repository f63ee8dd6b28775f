"""What the batch loop's kernel asks of code generation beyond numba's defaults (``biotrack._jit``): 512-bit
vectors, and array views that numba does not reference-count, each checked on code compiled here; and
the plain-Python twins of the hand-written LLVM pieces, which let the loop run under NUMBA_DISABLE_JIT."""

import json
import os
import platform
import subprocess
import sys

import numba
import numpy as np
import pytest
from llvmlite import binding as llvm

import biotrack
from biotrack._jit import borrowed, jit_piece, keep_alive, prefer_wide_vectors


@numba.njit(error_model="numpy")
def _scaled_wide(a, out):
    prefer_wide_vectors()
    for j in range(a.size):
        out[j] = a[j] * 3.0 + 1.0


@numba.njit(error_model="numpy")
def _scaled_default(a, out):
    for j in range(a.size):
        out[j] = a[j] * 3.0 + 1.0


def _compiled(f):
    a, out = np.linspace(0.0, 1.0, 64), np.empty(64)
    f(a, out)
    np.testing.assert_array_equal(out, a * 3.0 + 1.0)
    sig = f.signatures[0]
    return f.inspect_llvm(sig), f.inspect_asm(sig)


def test_prefer_wide_vectors_marks_its_function_and_changes_nothing_else():
    ir, _ = _compiled(_scaled_wide)
    ir_default, _ = _compiled(_scaled_default)
    assert '"prefer-vector-width"="512"' in ir
    assert '"prefer-vector-width"' not in ir_default


@pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64") or "+avx512f" not in llvm.get_host_cpu_features().flatten(),
                    reason="512-bit registers need AVX-512")
def test_on_an_avx512_cpu_the_marked_loop_runs_on_512_bit_registers():
    _, asm = _compiled(_scaled_wide)
    assert "zmm" in asm  # (LLVM's own choice on Intel's AVX-512 CPUs is 256 bits: _scaled_default's ymm)


@jit_piece
def _add_into(a, b, j):
    a[j] += b[j]


@numba.njit(error_model="numpy")
def _through_views(n):
    owner, ones = np.zeros(n), np.ones(n)
    owners = (owner, ones)
    a, b = borrowed(owner), borrowed(ones)
    for _ in range(3):
        for j in range(n):
            _add_into(a, b, j)
    keep_alive(owners)
    return owner


def test_a_borrowed_view_is_its_owners_memory_through_a_piece():
    np.testing.assert_array_equal(_through_views(16), np.full(16, 3.0))  # the owner holds what the views wrote


def test_under_numba_disable_jit_the_loop_runs_as_plain_python_and_gives_the_compiled_numbers():
    """``NUMBA_DISABLE_JIT=1`` (to step through the kernels in a debugger): the hand-written LLVM pieces have
    plain-Python twins, so the whole loop runs, UKF and noise included, to the same bits."""
    code = ("import json, biotrack\n"
            "r = biotrack.simulate(biotrack.load_scenario('circle-noise', {'T': 1.0}), runs=2)\n"
            "print(json.dumps({k: [float(x) for x in v] for k, v in r.metrics().per_run.items()}))")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONWARNINGS="ignore")
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    python = json.loads(done.stdout.strip().splitlines()[-1])
    compiled = biotrack.simulate(biotrack.load_scenario("circle-noise", {"T": 1.0}), runs=2).metrics().per_run
    for name, values in python.items():
        np.testing.assert_array_equal(values, compiled[name], err_msg=name)
