"""The NMPC's NLP functions compiled to machine code once per machine, and kept.

IPOPT spends about a quarter of each iteration in the NLP's functions (the Lagrangian's
Hessian, the constraints and their Jacobian).  Built with ``expand=True`` they run on CasADi's
virtual machine; the same functions generated as C (``Function.generate_dependencies``) and
compiled with ``gcc -O1`` give the same numbers, bit for bit (the same operations in the same
order, no fused multiply-add), in less time: winter, 135 warm and cold solves of the first
three hours after dawn replayed alternately in one process, 4.18 ms an iteration against 4.98
(16 % less; 14 % in another run, ``benchmarks/bench_compiled.py``).  Compiling the 11 MB of C takes about 80 s here, so
it is done once and the library kept in a cache directory (:func:`cache_dir`), named by a hash
of the NLP itself (its serialized expression graph, the CasADi version and the flags): a
changed aircraft, grid, objective or transcription is a different NLP and another library;
the same NLP finds the one compiled before.

A solver uses a cached library when there is one (:func:`find`); it compiles one only when
asked (:func:`compile_library`; ``gcs-planner rehearse --compile``, the benchmark).  Without a
C compiler, or when compiling fails, it runs on the virtual machine as before, with the same
results.  The cache holds machine code that the planner loads: it lives in the user's own
cache directory (``$GCS_PLANNER_CACHE``, else ``$XDG_CACHE_HOME/gcs-planner``, else
``~/.cache/gcs-planner``).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from gcs_planner.cache import CACHE_ENV, cache_dir

__all__ = ["CACHE_ENV", "FLAGS", "CompileError", "cache_dir", "compile_library", "compiler", "find", "nlp_key"]

#: The C compiler's flags: no -march, no fast-math (the results stay those of the virtual machine).
FLAGS = ("-O1", "-fPIC", "-shared")
#: Wall seconds a compile may take before it is given up.
COMPILE_TIMEOUT_S = 1800.0


class CompileError(RuntimeError):
    """The NLP's functions could not be compiled (no compiler, a compiler error, a timeout)."""


def compiler() -> str | None:
    """The C compiler: ``$CC``, else gcc, else cc (None: none on this machine)."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    return shutil.which("gcc") or shutil.which("cc")


def nlp_key(nlp: dict[str, Any]) -> str:
    """The library's name for the NLP ``nlp`` (CasADi's ``x``, ``p``, ``f``, ``g``): a hash of
    its serialized graph, the CasADi version and :data:`FLAGS` (about 50 ms here)."""
    import casadi as ca

    fn = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
    h = hashlib.sha256()
    for part in (fn.serialize(), ca.__version__, " ".join(FLAGS)):
        h.update(part.encode() if isinstance(part, str) else bytes(part))
    return f"nmpc_{h.hexdigest()[:24]}"  # a C identifier: CasADi names the generated file by it


def _library(key: str) -> Path:
    return cache_dir() / f"{key}.so"


def find(key: str) -> Path | None:
    """The cached library for ``key``, or None."""
    path = _library(key)
    return path if path.is_file() else None


def compile_library(solver: Any, key: str) -> tuple[Path, float]:
    """Generate the C of ``solver``'s NLP functions (a CasADi ``nlpsol`` of the NLP named by
    ``key``), compile it and keep the library in the cache; returns its path and the wall
    seconds it took.  An existing library is returned at once (0 s).  :class:`CompileError`
    when there is no compiler or it fails; the cache is never left with a partial library."""
    path = _library(key)
    if path.is_file():
        return path, 0.0
    cc = compiler()
    if cc is None:
        raise CompileError("no C compiler on this machine (gcc, cc or $CC): the NMPC runs on CasADi's virtual machine")
    tic = time.perf_counter()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix="gcs-nmpc-") as tmp:
            try:
                with contextlib.chdir(tmp):  # CasADi writes the generated file into the working directory
                    solver.generate_dependencies(f"{key}.c")
            except RuntimeError as exc:
                raise CompileError(
                    f"CasADi could not generate the NMPC's functions as C: {str(exc).strip().splitlines()[-1]}"
                ) from exc
            out = path.parent / f".{key}.{os.getpid()}.so"
            try:
                proc = subprocess.run(
                    [cc, *FLAGS, str(Path(tmp) / f"{key}.c"), "-o", str(out), "-lm"],
                    capture_output=True,
                    text=True,
                    timeout=COMPILE_TIMEOUT_S,
                    check=False,
                )
                if proc.returncode != 0:
                    last = (proc.stderr.strip().splitlines() or ["no message"])[-1]
                    raise CompileError(
                        f"{Path(cc).name} failed on the NMPC's functions (exit {proc.returncode}): {last}"
                    )
                os.replace(out, path)  # atomic: a reader sees no library or the whole one
            finally:
                out.unlink(missing_ok=True)
    except subprocess.TimeoutExpired as exc:
        raise CompileError(f"compiling the NMPC's functions took more than {COMPILE_TIMEOUT_S:.0f} s") from exc
    except OSError as exc:
        raise CompileError(f"compiling the NMPC's functions failed: {exc}") from exc
    return path, time.perf_counter() - tic
