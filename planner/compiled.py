"""The search kernels compiled ahead of time, so a CLI process plans without starting numba.

numba's disk cache spares a second run the compilation, but importing numba and loading the cached kernels
still starts its lowering machinery (its array, linear-algebra and random registries, and with them
``scipy.linalg``): half of a 0.96 s ``harp plan`` on a 500 x 500 map. The same functions compiled by
``numba.pycc`` into an extension module import in milliseconds and need no numba to run.

The module's name carries a key of the search's source (:mod:`planner.search`, :mod:`planner.search_kernels`
and :mod:`planner.lattice`, whose arrays are the kernels' arguments), so an edited kernel never runs stale:
the key no longer matches, and the JIT runs instead. Compiled kernels hold the GIL (pycc cannot release it),
which is why only CLI processes use them and a server keeps numba's JIT. pycc is pending deprecation in
numba; without it, :func:`build` says so and everything runs as before, on the JIT.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import tempfile
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

from planner import search

KERNELS = ("reverse_dijkstra", "follow")
_PACKAGE = Path(__file__).resolve().parent
SOURCES = ("search.py", "search_kernels.py", "lattice.py")
_PREFIX = "harp_search_"


class CompileError(RuntimeError):
    """The kernels could not be compiled ahead of time (no pycc, no C compiler): the JIT keeps running them."""


def default_directory() -> Path:
    """Where the compiled module lives: the package's ``__pycache__``, beside numba's own cache."""
    return _PACKAGE / "__pycache__"


def module_name() -> str:
    """``harp_search_<key>``: the key is a hash of the search's source files."""
    key = hashlib.sha256()
    for name in SOURCES:
        key.update((_PACKAGE / name).read_bytes())
    return _PREFIX + key.hexdigest()[:16]


def module_path(directory: Path | None = None) -> Path:
    """The file the current search compiles to (it may not exist yet)."""
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    return (directory or default_directory()) / f"{module_name()}{suffix}"


def load(directory: Path | None = None) -> ModuleType | None:
    """The compiled kernels of the current source, or None if there are none (or they will not load)."""
    path = module_path(directory)
    if not path.is_file():
        return None
    spec = importlib.util.spec_from_file_location(path.name.split(".")[0], path)
    if spec is None or spec.loader is None:
        return None
    try:
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except (ImportError, OSError):  # built against another numpy or Python: the JIT runs instead
        return None
    return module if all(hasattr(module, k) for k in KERNELS) else None


def _signature(dispatcher: Any) -> Any:
    """The one signature a kernel was compiled for in this process (the tiny plan's)."""
    signatures = dispatcher.nopython_signatures
    if len(signatures) != 1:
        name = dispatcher.py_func.__name__
        raise CompileError(f"{name} has {len(signatures)} signatures in this process: build in a fresh one")
    return signatures[0]


@contextmanager
def compiled_kernels(directory: Path | None = None) -> Iterator[bool]:
    """Within the block, search with the compiled kernels if they are current; yields True if so, else the
    JIT runs. ``directory``: where :func:`build` put them (default: :func:`default_directory`)."""
    token = search.compiled_module.set(load(directory))
    try:
        yield search.compiled_module.get() is not None
    finally:
        search.compiled_module.reset(token)


def build(directory: Path | None = None) -> Path:
    """Compile the search kernels into an extension module in ``directory``; return its path.

    The kernels' signatures are the ones the planner calls them with: a tiny plan runs them through numba
    first, so build in a fresh process (``harp compile``). Older modules in ``directory`` are removed. Takes a
    few seconds; needs a C compiler and Python's headers.
    """
    directory = directory or default_directory()
    from planner import search_kernels
    from planner.plan import compile_kernels

    try:
        directory.mkdir(parents=True, exist_ok=True)
        scratch_dir = tempfile.TemporaryDirectory(dir=directory)
    except OSError as exc:  # an installed package's folder may not be writable
        raise CompileError(f"cannot write the compiled search to {directory}: {exc.strerror or exc}") from exc
    compile_kernels()
    name = module_name()
    with warnings.catch_warnings(), scratch_dir as scratch:
        warnings.simplefilter("ignore")  # pycc's pending-deprecation notice, distutils' own
        try:
            from numba.pycc.cc import CC
        except ImportError as exc:
            raise CompileError(f"this numba has no ahead-of-time compiler (numba.pycc): {exc}") from exc
        try:
            cc = CC(name)  # type: ignore[no-untyped-call]
            cc.output_dir = scratch
            cc.verbose = False
            for kernel in KERNELS:
                dispatcher = getattr(search_kernels, kernel)
                cc.export(kernel, _signature(dispatcher))(dispatcher.py_func)  # type: ignore[no-untyped-call]
            cc.compile()
        except CompileError:
            raise
        except Exception as exc:  # no compiler, no headers: pycc and distutils raise whatever they raise
            reason = str(exc).strip().split(". ")[0].splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise CompileError(f"could not compile the search kernels (is a C compiler installed?): {reason}") from exc
        target = module_path(directory)
        os.replace(next(Path(scratch).glob(f"{name}*")), target)  # atomic: a reader sees the old or the new file
    for old in directory.glob(f"{_PREFIX}*"):
        if old != target:
            old.unlink(missing_ok=True)
    return target
