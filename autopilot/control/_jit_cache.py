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
fingerprint hashes every source file of the packages a kernel is made of (``autopilot``, the
ground floor every package of ours may use, the package of the kernel's own function and those
of the compiled functions it closes over: a controller's kernel is keyed by ``autopilot`` alone,
the simulator's by ``autopilot`` and ``sitl_plant``) and the Python, numpy and numba versions, so
a change of any of them starts an empty cache; and each kernel has a stable identity (its
function's module and qualified name, and the identities of the compiled functions and the
values in its closure) that replaces the pickled closure in numba's key and names the index
file, so two kernels of one factory never share an index or a key. A package of ours is a
top-level package of this source tree (a directory with an ``__init__.py`` beside
``autopilot``). A kernel whose function, or a compiled function it closes over, comes from
elsewhere (a test's model, for instance), or that closes over anything else, is compiled
uncached.

The numba internals used here (``numba.core.caching``) are those of the numba minor version
``pyproject.toml`` pins; with another numba whose internals differ, ``jit`` compiles uncached.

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
import types
from functools import lru_cache
from pathlib import Path

import numba
import numpy as np
from numba.core import caching

_AUTOPILOT = Path(__file__).resolve().parents[1]
_ROOT = _AUTOPILOT.parent
STALE_S = 7 * 86400.0


def cache_root() -> Path:
    """``$HELI_SITL_CACHE/numba`` (the project's cache, as ``autopilot.mavlink.codec``'s)."""
    base = os.environ.get("HELI_SITL_CACHE", Path.home() / ".cache" / "heli-sitl")
    return Path(base) / "numba"


def enabled() -> bool:
    return os.environ.get("HELI_SITL_NUMBA_CACHE", "1") != "0"


@lru_cache(maxsize=None)
def fingerprint(packages: frozenset[Path]) -> str:
    """A hash of every source file of ``packages`` and of the tool versions."""
    h = hashlib.sha256(f"{sys.version}|{np.__version__}|{numba.__version__}".encode())
    for pkg in sorted(packages):
        for path in sorted(pkg.rglob("*.py")):
            h.update(str(path.relative_to(_ROOT)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:24]


@lru_cache(maxsize=None)
def cache_dir(packages: frozenset[Path]) -> Path:
    """The cache directory of kernels made of ``packages``' sources as they are now (made on
    first use; week-old siblings removed)."""
    root = cache_root()
    path = root / fingerprint(packages)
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


def package_of(py_func) -> Path | None:
    """The package of ours (see the module docstring) that holds ``py_func``'s source, or None."""
    top = str(getattr(py_func, "__module__", "") or "").partition(".")[0]
    if not top:
        return None
    pkg = _ROOT / top
    try:
        path = Path(inspect.getfile(py_func)).resolve()
    except (TypeError, OSError):
        return None
    return pkg if (pkg / "__init__.py").is_file() and pkg in path.parents else None


def identity(py_func) -> tuple[str, frozenset[Path]] | None:
    """The stable identity of a kernel of ``py_func`` and the packages it is made of, or None
    if it cannot be cached safely: module and qualified name, and the identity of each closure
    cell (a dispatcher made by ``jit`` and cacheable, or a number, string or None)."""
    own = package_of(py_func)
    if own is None:
        return None
    parts, packages = [], {_AUTOPILOT, own}
    for cell in py_func.__closure__ or ():
        value = cell.cell_contents
        ident = getattr(value, "_heli_identity", None)
        if ident is not None:
            parts.append(ident)
            packages |= value._heli_packages
        elif value is None or isinstance(value, (bool, int, float, str)):
            parts.append(repr(value))
        else:
            return None
    return f"{py_func.__module__}.{py_func.__qualname__}[{','.join(parts)}]", frozenset(packages)


class _Locator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """Our cache directory; the fingerprint as the source stamp; the identity's hash in the
    file names (``_ident`` is set on a subclass per kernel)."""

    _ident = ""
    _packages: frozenset[Path] = frozenset()

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno

    def get_cache_path(self):
        return str(cache_dir(self._packages))

    def get_source_stamp(self):
        return fingerprint(self._packages)

    def get_disambiguator(self):
        return f"{self._lineno}-{hashlib.sha256(self._ident.encode()).hexdigest()[:16]}"


_REFRESHED: set[int] = set()


def _first_refresh(target_context) -> None:
    """numba's first refresh of a target (at the first kernel it loads or compiles) imports
    ``numba.np.arraymath``, which imports ``scipy.linalg`` only to learn whether
    ``np.correlate``/``np.convolve`` may call BLAS: 0.8 s and 15 MB of every process's start,
    for two functions no kernel of ours calls. That first refresh runs here with
    ``scipy.linalg`` hidden (those two then use numba's own loop; numba itself imports only
    the top of ``scipy``, to check its version); anything after it imports scipy as usual (numba's
    ``np.dot`` and ``np.linalg`` import it when they are typed, and call BLAS through it)."""
    if id(target_context) in _REFRESHED:
        return
    _REFRESHED.add(id(target_context))
    if "scipy.linalg" in sys.modules:
        target_context.refresh()
        return
    sys.modules["scipy.linalg"] = None  # an import of it now fails at once, as if not installed
    try:
        target_context.refresh()
    finally:
        if sys.modules.get("scipy.linalg", 0) is None:
            del sys.modules["scipy.linalg"]


class _Cache(caching.FunctionCache):
    """numba's function cache, located by ``_Locator`` and keyed by the identity."""

    def __init__(self, py_func, ident: str, packages: frozenset[Path]):
        self._ident = ident
        locator = type("_KernelLocator", (_Locator,), {"_ident": ident, "_packages": packages})
        self._impl_class = type("_KernelCacheImpl", (caching.CompileResultCacheImpl,),
                                {"_locator_classes": [locator]})
        super().__init__(py_func)

    def load_overload(self, sig, target_context):
        """The cached code, or None (then numba compiles) if the index cannot be read."""
        _first_refresh(target_context)
        try:
            return super().load_overload(sig, target_context)
        except Exception:  # e.g. an index entry naming a class this process has not made
            return None

    def _index_key(self, sig, codegen):
        """numba's key with the identity in place of the bytecode and pickled closure (the
        fingerprint covers the bytecode)."""
        return (sig, codegen.magic_tuple(), (hashlib.sha256(self._ident.encode()).hexdigest(),))


def _named_by_identity(py_func, ident: str):
    """A copy of ``py_func`` whose qualified name carries the identity's hash. numba names a
    kernel's machine code by its qualified name and a per-process counter, so two kernels of
    one factory (``fly_member`` of two controllers, a serial and a parallel ``fly``) compiled
    in two processes and loaded from the cache into a third would share a symbol, and the one
    loaded second would run the first one's code (seen as wrong commands, or a heap corruption
    when the two controllers' state vectors differ in size)."""
    func = types.FunctionType(py_func.__code__, py_func.__globals__, py_func.__name__,
                              py_func.__defaults__, py_func.__closure__)
    func.__kwdefaults__, func.__doc__ = py_func.__kwdefaults__, py_func.__doc__
    func.__module__ = py_func.__module__
    func.__qualname__ = f"{py_func.__qualname__}_{hashlib.sha256(ident.encode()).hexdigest()[:12]}"
    return func


def jit(py_func=None, *, parallel: bool = False):
    """``numba.njit(py_func, parallel=...)``, cached on disk when that is safe (see the
    module docstring). Usable as a decorator."""
    if py_func is None:
        return lambda f: jit(f, parallel=parallel)
    found = identity(py_func)
    if found is not None and enabled():
        ident, packages = found
        ident += "|parallel" if parallel else ""
        py_func = _named_by_identity(py_func, ident)
    disp = numba.njit(parallel=parallel)(py_func) if parallel else numba.njit(py_func)
    disp._heli_identity = None
    if found is None or not enabled():
        return disp
    try:
        disp._cache = _Cache(py_func, ident, packages)
    except (AttributeError, OSError, RuntimeError, TypeError):  # another numba: no cache
        return disp
    disp._heli_identity, disp._heli_packages = ident, packages
    return disp
