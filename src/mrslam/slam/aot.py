"""FastSLAM 2.0's kernels compiled ahead of time: one extension module, no Numba at run time.

The kernels of :mod:`mrslam.slam._kernels` are Numba functions, compiled on first use and cached
per machine. Cached, they still cost every process Numba's import and the loading of its
target registries, ~1.4 s CPU: more than webmap's whole filter. So the set-up step
(``python -m mrslam.compile_kernels``, which ``make run`` runs once) compiles the same functions
with ``numba.pycc`` into the extension module ``_kernels_aot`` beside this file (git-ignored),
for this machine's CPU, and records beside it the SHA-256 of the kernels' source
(``_kernels_aot.sha256``). :func:`load` gives that module when the record matches today's source;
otherwise :func:`kernels` falls back to the JIT kernels, so an edit of a
kernel never runs a stale build.

The module is built from the same Python functions, with the JIT's error model (``numpy``:
a division by zero gives inf or NaN, as in NumPy, not an exception) and no fast-math, so its
results are those of the JIT kernels to the bit (``tests/unit/test_kernels_aot.py``). Importing
it needs NumPy only.
"""

from __future__ import annotations

import hashlib
import importlib
import logging
import os
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from mrslam.slam import _linalg

log = logging.getLogger(__name__)

#: the extension module's name (in this package)
MODULE = "_kernels_aot"
#: the kernels' source: a change of either file makes a build stale
SOURCES = ("_kernels.py", "_linalg.py")

_F2, _F3, _F4 = "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, :, :, ::1]"
_F1, _I1, _I2, _IF = "float64[::1]", "int64[::1]", "int64[:, ::1]", "int64[::1, :]"
#: every kernel the Python side calls, with the one signature it calls it with (the table is
#: column-major, every other array C-contiguous, as :class:`mrslam.slam.ParticleSet` keeps them)
SIGNATURES: dict[str, str] = {
    "apply_increment": f"Tuple(({_F3}, boolean))({_F2}, {_F3}, {_F1}, {_F2})",
    "known_scan": (f"Tuple((int64, int64, {_F1}, {_F2}, {_F1}, boolean[::1], int64, {_F3}, "
                   f"{_F1}, {_F1}, float64, boolean))"
                   f"({_F2}, {_F3}, {_F1}, {_IF}, {_I1}, {_I1}, {_F3}, {_F4}, {_I2}, {_F3}, "
                   f"{_I2}, {_I1}, {_I1}, {_F2}, {_F2}, {_F2}, {_F2}, float64, boolean, boolean, "
                   "boolean)"),
    "gate_votes": f"{_F1}({_F2}, {_F3}, {_I2}, {_F2}, {_F3}, {_F2}, {_F2}, {_F1}, float64)",
    "_positions": f"{_I2}({_IF}, {_I1}, int64)",
    "pose_stats": f"Tuple(({_F1}, {_F2}, boolean))({_F2}, {_F1}, {_F3})",
    "resample": (f"Tuple(({_F2}, {_F3}, {_I1}, {_IF}))"
                 f"(float64[::1], float64, {_F2}, {_F3}, {_I1}, {_IF})"),
}


def _here() -> Path:
    return Path(__file__).resolve().parent


def source_digest() -> str:
    """SHA-256 of the kernels' source files, in order."""
    h = hashlib.sha256()
    for name in SOURCES:
        h.update((_here() / name).read_bytes())
    return h.hexdigest()


def stamp_path() -> Path:
    """Where a build records the digest of the source it was built from."""
    return _here() / f"{MODULE}.sha256"


def built() -> bool:
    """Whether an extension module built from today's kernel source is beside this file."""
    try:
        recorded = stamp_path().read_text().strip()
    except OSError:
        return False
    return recorded == source_digest() and any(_here().glob(f"{MODULE}.*"))


def load() -> SimpleNamespace | None:
    """The ahead-of-time kernels (the functions of :data:`SIGNATURES` and the status codes), or
    None when no build of today's source is here (or it cannot be imported: then why is
    logged)."""
    if os.environ.get("MRSLAM_KERNELS", "").lower() == "jit" or not built():
        return None
    try:
        mod = importlib.import_module(f"mrslam.slam.{MODULE}")
    except ImportError as exc:
        log.info("ahead-of-time kernels not importable (%s); using the JIT kernels", exc)
        return None
    return SimpleNamespace(**{name: getattr(mod, name) for name in SIGNATURES},
                           OK=_linalg.OK, GATE=_linalg.GATE, GROW=_linalg.GROW,
                           NOT_FINITE=_linalg.NOT_FINITE, ahead_of_time=True)


def build() -> Path:
    """Compile the kernels into the extension module beside this file, for this machine's CPU,
    and record their source's digest (written last, atomically: a build that fails midway leaves
    no record, so :func:`load` never takes it). Returns the module's path.

    Raises:
        Exception: whatever ``numba.pycc`` raises (no C compiler, say): the caller falls back to
            the JIT kernels.
    """
    import numba.pycc.compiler as pycc_compiler
    from llvmlite import binding
    from numba.core.compiler import Flags
    from numba.pycc import CC

    from mrslam.slam import _kernels

    class _NumpyErrors(Flags):  # the JIT kernels' error model (njit(error_model="numpy"))
        def __init__(self, *args: object, **kwargs: object) -> None:
            super().__init__(*args, **kwargs)
            self.error_model = "numpy"  # type: ignore[assignment]

    digest = source_digest()
    stamp = stamp_path()
    stamp.unlink(missing_ok=True)
    cc = CC(MODULE)
    cc.output_dir = str(_here())
    cc.target_cpu = binding.get_host_cpu_name()
    for name, sig in SIGNATURES.items():
        cc.export(name, sig)(getattr(_kernels, name).py_func)
    saved = pycc_compiler.Flags
    pycc_compiler.Flags = _NumpyErrors  # type: ignore[misc]
    try:
        cc.compile()
    finally:
        pycc_compiler.Flags = saved  # type: ignore[misc]
    tmp = stamp.with_suffix(".tmp")
    tmp.write_text(digest + "\n")
    tmp.replace(stamp)
    return _here() / cc.output_file


def kernels_cached() -> bool:
    """Whether Numba's cache of the JIT kernels is beside their source (``cache=True`` writes
    it to ``__pycache__`` there on a machine's first run; it is not part of a clone)."""
    return any((_here() / "__pycache__").glob("_kernels.*.nbi"))


#: the kernels in use, once loaded (the ahead-of-time module or the JIT one)
_LOADED: list[Any] = []


def kernels(*, warn: bool = True) -> Any:
    """The compiled kernels, loaded on first use: the ahead-of-time module when a build of
    today's kernel source is here (no Numba at run time), else Numba's
    JIT kernels, imported with Numba and loaded from its cache or, without one (a fresh clone
    that skipped the set-up step), compiled: 20-60 s, said first as a warning (unless ``warn`` is
    false: the caller said it), so that it never happens silently in a run's first tick.
    ``MRSLAM_KERNELS=jit`` in the environment takes the JIT kernels whatever is built."""
    if _LOADED:
        return _LOADED[0]
    mod: Any = load()
    if mod is None:
        if warn and not kernels_cached():
            log.warning("compiling kernels (once): FastSLAM's Numba kernels are not built or "
                        "cached yet; this takes 20-60 s and is kept for later runs (make run's "
                        "set-up step, python -m mrslam.compile_kernels, builds them ahead of "
                        "time)")
        from mrslam.slam import _kernels

        _kernels.warm_up()
        mod = _kernels
    _LOADED.append(mod)
    return mod


def main() -> None:
    """``python -m mrslam.compile_kernels``: build the ahead-of-time kernels now and say so;
    where that fails (no C compiler, say), compile (or load) the JIT kernels instead."""
    t0, c0 = time.perf_counter(), time.process_time()

    def took() -> str:
        return f"{time.process_time() - c0:.1f} s CPU, {time.perf_counter() - t0:.1f} s"

    if built():
        print(f"mrslam: FastSLAM's kernels are built ({MODULE}, today's source)",
              file=sys.stderr)
        return
    print("mrslam: building FastSLAM's kernels ahead of time (once, 30-90 s; kept for later "
          "runs)...", file=sys.stderr, flush=True)
    try:
        path = build()
    except Exception as exc:  # (any failure of the C tool chain: the JIT kernels still work)
        print(f"mrslam: the ahead-of-time build failed ({type(exc).__name__}: {exc}); "
              "compiling the JIT kernels instead...", file=sys.stderr, flush=True)
        kernels(warn=False)
        print(f"mrslam: JIT kernels compiled and cached ({took()})", file=sys.stderr)
        return
    print(f"mrslam: kernels built into {path.name} ({took()})", file=sys.stderr)


__all__ = ["MODULE", "SIGNATURES", "build", "built", "kernels", "kernels_cached", "load", "main",
           "source_digest", "stamp_path"]
