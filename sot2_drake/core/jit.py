"""The numba shim every compiled kernel of the core imports: numba (or None), the decorators,
the fused multiply-add, and an on-disk cache that notices edits anywhere in the core.

numba's cache (``cache=True``) keys each compiled function on its own source file's
modification time and size only, so a kernel that calls into another file (the compiled cycle
calls the forward pass, which calls the Karnik-Mendel reducer) would load a stale machine-code
version after that other file changed. Importing this module registers a cache locator, first
in numba's list, for the functions defined under ``sot2_drake/core/``: the same cache places as
numba's own (``NUMBA_CACHE_DIR`` if set, else ``__pycache__`` next to the file), but a source
stamp that is a digest of every ``.py`` file under the core, so any edit there recompiles every
core kernel on its next use. Functions elsewhere are left to numba's own locators.

Without numba, :data:`numba` is None, :func:`jit` and :func:`inline` return the function
unchanged and :func:`fma` is ``a * b + c``: the modules still import, and the kernels report
themselves unavailable.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

try:
    import numba
    from llvmlite import ir as _ir
    from numba import types
    from numba.core import caching as _caching
    from numba.core import cgutils as _cgutils
    from numba.extending import intrinsic as _intrinsic
except ImportError:  # pragma: no cover - exercised in a subprocess by the tests
    numba = None
    types = None

__all__ = ["AVAILABLE", "CORE", "core_digest", "fma", "inline", "jit", "numba", "types"]

AVAILABLE: bool = numba is not None
"""Whether numba could be imported (the kernels can run at all)."""

CORE = Path(__file__).resolve().parent
"""The folder whose kernels share the source digest."""


@functools.cache
def core_digest() -> str:
    """SHA-256 over the paths and contents of every ``.py`` file under the core (once a
    process)."""
    digest = hashlib.sha256()
    for path in sorted(CORE.rglob("*.py")):
        digest.update(path.relative_to(CORE).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


if AVAILABLE:
    jit: Callable[[Callable], Any] = numba.njit(cache=True, error_model="numpy", nogil=True)
    """``numba.njit`` as the kernels use it: cached, NumPy's error model, no GIL."""
    inline: Callable[[Callable], Any] = numba.njit(cache=True, error_model="numpy", nogil=True,
                                                   inline="always")
    """:data:`jit` inlined into its callers (numba IR)."""

    @_intrinsic
    def fma(typingctx, a, b, c):
        """Fused ``a·b + c`` (one rounding), the ``llvm.fma.f64`` intrinsic."""
        if not all(t == types.float64 for t in (a, b, c)):
            return None
        sig = types.float64(types.float64, types.float64, types.float64)

        def codegen(context, builder, signature, args):
            dbl = _ir.DoubleType()
            fnty = _ir.FunctionType(dbl, [dbl, dbl, dbl])
            fn = _cgutils.get_or_insert_function(builder.module, fnty, "llvm.fma.f64")
            return builder.call(fn, args)

        return sig, codegen

    def _numba_locator(*names: str) -> type:
        for name in names:
            if hasattr(_caching, name):
                return getattr(_caching, name)
        raise ImportError(f"numba.core.caching has none of {names}")

    class _CoreStamp:
        """The source stamp of every core kernel: the core's digest, not the file's mtime."""

        def get_source_stamp(self) -> tuple[str, str]:
            return ("sot2_drake.core", core_digest())

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            if not Path(py_file).resolve().is_relative_to(CORE):
                return None
            return super().from_function(py_func, py_file)

    class _CoreUserProvidedLocator(
            _CoreStamp, _numba_locator("UserProvidedCacheLocator", "_UserProvidedCacheLocator")):
        """``NUMBA_CACHE_DIR``'s place, the core's stamp."""

    class _CoreInTreeLocator(
            _CoreStamp, _numba_locator("InTreeCacheLocator", "_InTreeCacheLocator")):
        """``__pycache__``'s place, the core's stamp."""

    class _CoreUserWideLocator(
            _CoreStamp, _numba_locator("UserWideCacheLocator", "_UserWideCacheLocator")):
        """The user-wide cache's place (a read-only install), the core's stamp."""

    _locators = _numba_locator("CacheImpl", "_CacheImpl")._locator_classes
    for _locator in (_CoreUserWideLocator, _CoreInTreeLocator, _CoreUserProvidedLocator):
        if _locator not in _locators:
            _locators.insert(0, _locator)

else:  # pragma: no cover - plain Python stand-ins so that the module imports without numba

    def jit(func: Callable) -> Callable:
        return func

    inline = jit

    def fma(a: float, b: float, c: float) -> float:
        return a * b + c
