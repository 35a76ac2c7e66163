"""Batched evaluation of a CasADi ``Function`` row by row, compiled to C and cached.

A ``BatchFunction`` evaluates a dense SX ``casadi.Function`` over B rows of
inputs. The first time a function is used, its CasADi-generated C code plus a
small driver loop (OpenMP over rows) is compiled with the system C compiler into
``$DCBF_CACHE_DIR`` (default ``~/.cache/dcbf``), keyed by the SHA-256 of the
source, so later processes load the shared object directly. Where no C compiler
works, evaluation falls back to CasADi's own virtual machine, mapped over
threads (``Function.map(..., 'thread', n)``), which gives the same numbers more
slowly.

Inputs may be one row (broadcast to every row at no cost) or B rows; outputs are
dense float64 arrays of shape (B, size).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

_log = logging.getLogger(__name__)

_DRIVER = r"""

/* Batch driver: row i reads input k at in[k] + i * in_stride[k] (stride 0 = broadcast). */
CASADI_SYMBOL_EXPORT int {name}_batch(long long n, const casadi_real** in, const long long* in_stride,
                                      casadi_real** out, const long long* out_stride, int n_threads) {{
  int failed = 0;
  #pragma omp parallel num_threads(n_threads) reduction(|:failed)
  {{
    const casadi_real* arg[{sz_arg}];
    casadi_real* res[{sz_res}];
    casadi_int iw[{sz_iw}];
    casadi_real w[{sz_w}];
    long long i;
    int k;
    #pragma omp for schedule(static)
    for (i = 0; i < n; ++i) {{
      for (k = 0; k < {n_in}; ++k) arg[k] = in[k] + i * in_stride[k];
      for (k = 0; k < {n_out}; ++k) res[k] = out[k] + i * out_stride[k];
      failed |= {name}(arg, res, iw, w, 0);
    }}
  }}
  return failed;
}}
"""

_THREAD_MIN_ROWS = 4096
"""Below this many rows one thread is faster than starting a team."""


def cache_dir() -> Path:
    """Where compiled evaluators are kept: ``$DCBF_CACHE_DIR`` or ``~/.cache/dcbf``."""
    return Path(os.environ.get("DCBF_CACHE_DIR", Path.home() / ".cache" / "dcbf"))


def c_source(function: ca.Function) -> str:
    """CasADi-generated C code of ``function`` plus the batch driver ``<name>_batch``."""
    gen = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False, "casadi_real": "double"})
    gen.add(function)
    driver = _DRIVER.format(
        name=function.name(),
        sz_arg=max(function.sz_arg(), 1),
        sz_res=max(function.sz_res(), 1),
        sz_iw=max(function.sz_iw(), 1),
        sz_w=max(function.sz_w(), 1),
        n_in=function.n_in(),
        n_out=function.n_out(),
    )
    return gen.dump() + driver


def _compile(source: str, name: str) -> Path | None:
    compiler = os.environ.get("CC", "gcc")
    if shutil.which(compiler) is None:
        return None
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    target = cache_dir() / f"{name}_{digest}.so"
    if target.is_file():
        return target
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        return _build(source, name, compiler, target)
    except OSError as err:
        _log.warning("cannot build %s in %s (%s), using CasADi's VM", name, target.parent, err)
        return None


def _build(source: str, name: str, compiler: str, target: Path) -> Path | None:
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        src = Path(tmp) / f"{name}.c"
        src.write_text(source)
        lib = Path(tmp) / f"{name}.so"
        cmd = [compiler, "-O3", "-fPIC", "-shared", "-fopenmp", "-o", str(lib), str(src), "-lm"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            _log.warning("compiling %s failed, using CasADi's VM: %s", name, done.stderr[-2000:])
            return None
        os.replace(lib, target)  # atomic: concurrent first uses never load a half-written file
    return target


class BatchFunction:
    """Row-wise batched evaluation of a dense CasADi ``Function``.

    Args:
        function: every input and output dense; input k has ``function.nnz_in(k)`` values per row.
        backend: ``"auto"`` (compiled C if a compiler works, else CasADi), ``"c"`` (compiled C, error
            if impossible) or ``"casadi"`` (CasADi's VM, mapped over threads).
    """

    def __init__(self, function: ca.Function, backend: str = "auto") -> None:
        if backend not in ("auto", "c", "casadi"):
            raise ValueError(f"backend must be 'auto', 'c' or 'casadi', got {backend!r}")
        self.function = function
        self.in_sizes = [function.nnz_in(k) for k in range(function.n_in())]
        self.out_sizes = [function.nnz_out(k) for k in range(function.n_out())]
        self._batch = None
        if backend in ("auto", "c"):
            path = _compile(c_source(function), function.name())
            if path is not None:
                lib = ctypes.CDLL(str(path))
                self._batch = getattr(lib, f"{function.name()}_batch")
                self._batch.restype = ctypes.c_int
                self._lib = lib
            elif backend == "c":
                raise RuntimeError(f"could not compile {function.name()} with the system C compiler")
        self.backend = "c" if self._batch is not None else "casadi"
        self._mapped: dict[tuple[int, int], ca.Function] = {}

    def __call__(self, inputs: list[np.ndarray], n: int, n_threads: int | None = None) -> list[np.ndarray]:
        """Evaluate ``n`` rows.

        Args:
            inputs: input k as a C-contiguous float64 array of shape (1, size_k) (broadcast) or (n, size_k).
            n: number of rows.
            n_threads: threads to use (default: ``$DCBF_NUM_THREADS``, else the CPUs this process may run on;
                set 1 in worker processes that each own a core).
        Returns:
            outputs, each float64 (n, size).
        """
        if n < _THREAD_MIN_ROWS:
            n_threads = 1
        elif n_threads is None:
            n_threads = int(os.environ.get("DCBF_NUM_THREADS", 0)) or len(os.sched_getaffinity(0))
        outs = [np.empty((n, size)) for size in self.out_sizes]
        if n == 0:
            return outs
        if self._batch is not None:
            self._call_c(inputs, outs, n, n_threads)
        else:
            self._call_casadi(inputs, outs, n, n_threads)
        return outs

    def _call_c(self, inputs: list[np.ndarray], outs: list[np.ndarray], n: int, n_threads: int) -> None:
        # Arrays of raw addresses (c_void_p): as the C side's const double** but without a ctypes cast per
        # array, which cost more than a one-row evaluation (the online teacher calls this every step).
        in_ptrs = (ctypes.c_void_p * len(inputs))(*[a.ctypes.data for a in inputs])
        in_strides = (ctypes.c_longlong * len(inputs))(*[0 if a.shape[0] == 1 else a.shape[1] for a in inputs])
        out_ptrs = (ctypes.c_void_p * len(outs))(*[a.ctypes.data for a in outs])
        out_strides = (ctypes.c_longlong * len(outs))(*[a.shape[1] for a in outs])
        status = self._batch(ctypes.c_longlong(n), in_ptrs, in_strides, out_ptrs, out_strides, ctypes.c_int(n_threads))
        if status != 0:
            raise RuntimeError(f"{self.function.name()}: compiled evaluation failed")

    def _call_casadi(self, inputs: list[np.ndarray], outs: list[np.ndarray], n: int, n_threads: int) -> None:
        key = (n, n_threads)
        if key not in self._mapped:
            self._mapped = {key: self.function.map(n, "thread", n_threads)}
        values = self._mapped[key](*[a.T for a in inputs])  # one-row inputs broadcast inside the map
        for out, value in zip(outs, values if self.function.n_out() > 1 else [values]):
            arr = np.asarray(value)  # (rows, n * cols): the map stacks each row's output horizontally
            out[...] = arr.reshape(arr.shape[0], n, -1).transpose(1, 2, 0).reshape(n, -1)
