"""numba kernels compiled once per machine, not once per process: a disk cache that is safe for
kernels built inside factory functions (OURS: implementation plumbing, no math).

numba's own ``cache=True`` is not safe, nor useful, for our factories as it stands (numba 0.68,
``numba/core/caching.py``):

* the cache key of a function is its bytecode, the pickled contents of its closure cells, the
  signature and the CPU; its *globals are not in the key*, and the index is invalidated only by
  a change of the function's *own* source file. A kernel compiled with code from other files
  (the model's ``rates``, the blocks' kernels) would load stale machine code after those files
  change;
* a closure cell holding another compiled function pickles with that dispatcher's random
  per-process uuid (and a nested function pickles by value, with its globals), so a factory's
  kernel would never be found again: a miss and a new entry in every process, without bound.

``jit`` makes it safe: the cache lives in ``<cache>/numba/<fingerprint>``, where the
fingerprint hashes every source file of ``autopilot`` and ``sitl_plant`` (and the Python, numpy
and numba versions), so a change of any of them starts an empty cache; and each kernel has a
stable identity (its function's module and qualified name, and the identities of the compiled
functions and the values in its closure) that replaces the pickled closure in numba's key and
names the index file, so two kernels of one factory never share an index or a key. A kernel
whose function, or a compiled function it closes over, comes from outside those two packages
(a test's model, for instance), or that closes over anything else, is compiled uncached.

The cache directory is ``$HELI_SITL_CACHE/numba`` (default ``~/.cache/heli-sitl/numba``);
``HELI_SITL_NUMBA_CACHE=0`` turns the cache off. Fingerprints unused for a week are removed.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import shutil
import sys
import time
from functools import lru_cache
from pathlib import Path

import numba
import numpy as np
from numba.core import caching

_ROOT = Path(__file__).resolve().parents[2]
_PACKAGES = (_ROOT / "autopilot", _ROOT / "sitl_plant")
STALE_S = 7 * 86400.0


def cache_root() -> Path:
    """``$HELI_SITL_CACHE/numba`` (the project's cache, as ``autopilot.mavlink.codec``'s)."""
    base = os.environ.get("HELI_SITL_CACHE", Path.home() / ".cache" / "heli-sitl")
    return Path(base) / "numba"


def enabled() -> bool:
    return os.environ.get("HELI_SITL_NUMBA_CACHE", "1") != "0"


@lru_cache(maxsize=None)
def fingerprint() -> str:
    """A hash of every source file of the two packages and of the tool versions."""
    h = hashlib.sha256(f"{sys.version}|{np.__version__}|{numba.__version__}".encode())
    for pkg in _PACKAGES:
        for path in sorted(pkg.rglob("*.py")):
            h.update(str(path.relative_to(_ROOT)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:24]


@lru_cache(maxsize=None)
def cache_dir() -> Path:
    """This source tree's cache directory (made on first use; week-old siblings removed)."""
    root = cache_root()
    path = root / fingerprint()
    path.mkdir(parents=True, exist_ok=True)
    now = time.time()
    for other in root.iterdir():
        try:
            if other != path and other.is_dir() and now - other.stat().st_mtime > STALE_S:
                shutil.rmtree(other, ignore_errors=True)
        except OSError:
            pass
    os.utime(path)
    return path


def _in_packages(py_func) -> bool:
    try:
        path = Path(inspect.getfile(py_func)).resolve()
    except (TypeError, OSError):
        return False
    return any(pkg in path.parents for pkg in _PACKAGES)


def identity(py_func) -> str | None:
    """The stable identity of a kernel of ``py_func``, or None if it cannot be cached safely:
    module and qualified name, and the identity of each closure cell (a dispatcher made by
    ``jit`` and cacheable, or a number, string or None)."""
    if not _in_packages(py_func):
        return None
    parts = []
    for cell in py_func.__closure__ or ():
        value = cell.cell_contents
        ident = getattr(value, "_heli_identity", None)
        if ident is not None:
            parts.append(ident)
        elif value is None or isinstance(value, (bool, int, float, str)):
            parts.append(repr(value))
        else:
            return None
    return f"{py_func.__module__}.{py_func.__qualname__}[{','.join(parts)}]"


class _Locator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """Our cache directory; the fingerprint as the source stamp; the identity's hash in the
    file names (``_ident`` is set on a subclass per kernel)."""

    _ident = ""

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno

    def get_cache_path(self):
        return str(cache_dir())

    def get_source_stamp(self):
        return fingerprint()

    def get_disambiguator(self):
        return f"{self._lineno}-{hashlib.sha256(self._ident.encode()).hexdigest()[:16]}"


class _Cache(caching.FunctionCache):
    """numba's function cache, located by ``_Locator`` and keyed by the identity."""

    def __init__(self, py_func, ident: str):
        self._ident = ident
        locator = type("_KernelLocator", (_Locator,), {"_ident": ident})
        self._impl_class = type("_KernelCacheImpl", (caching.CompileResultCacheImpl,),
                                {"_locator_classes": [locator]})
        super().__init__(py_func)

    def load_overload(self, sig, target_context):
        """The cached code, or None (then numba compiles) if the index cannot be read."""
        try:
            return super().load_overload(sig, target_context)
        except Exception:  # e.g. an index entry naming a class this process has not made
            return None

    def _index_key(self, sig, codegen):
        """numba's key with the identity in place of the bytecode and pickled closure (the
        fingerprint covers the bytecode)."""
        return (sig, codegen.magic_tuple(), (hashlib.sha256(self._ident.encode()).hexdigest(),))


def jit(py_func=None, *, parallel: bool = False):
    """``numba.njit(py_func, parallel=...)``, cached on disk when that is safe (see the
    module docstring). Usable as a decorator."""
    if py_func is None:
        return lambda f: jit(f, parallel=parallel)
    disp = numba.njit(parallel=parallel)(py_func) if parallel else numba.njit(py_func)
    ident = identity(py_func)
    disp._heli_identity = None
    if ident is None or not enabled():
        return disp
    ident += "|parallel" if parallel else ""
    try:
        disp._cache = _Cache(py_func, ident)
    except (AttributeError, OSError, RuntimeError, TypeError):  # another numba: no cache
        return disp
    disp._heli_identity = ident
    return disp
