"""The compiled kernels a run may use, and a watch on numba compiling them.

numba compiles a kernel on its first use and keeps the machine code in its on-disk cache
(``cache=True``); later processes load it in well under a second. The first run after an
install therefore compiles (about 1½ minutes for t2 on the paper arm). :class:`CompileWatch`
listens to numba's ``numba:compile`` events, which numba sends only when it really compiles
(not when it loads from the cache): it says on stderr, once per kernel module, what it is
compiling, and it measures the seconds spent compiling, which a run's timing leaves out.
:data:`KERNEL_MODULES` names the modules, in plain words, and their ``warm_up`` functions.
"""

from __future__ import annotations

import importlib
import sys
import time
from collections.abc import Callable, Collection, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

from sot2_drake.core.jit import AVAILABLE

__all__ = ["KERNEL_MODULES", "WARM_UP_MODULES", "CompileWatch", "kernel_label", "quiet",
           "warm_up_modules"]

_QUIET = [0]


@contextmanager
def quiet() -> Iterator[None]:
    """Within it, a :class:`CompileWatch` with the default ``announce`` says nothing (a caller
    that reports the compilations itself, as ``sot2-drake warm-up`` does)."""
    _QUIET[0] += 1
    try:
        yield
    finally:
        _QUIET[0] -= 1


def _to_stderr(message: str) -> None:
    if not _QUIET[0]:
        print(f"sot2-drake: {message}", file=sys.stderr, flush=True)

KERNEL_MODULES: dict[str, str] = {
    "sot2_drake.core.sliding_mode_kernel": "the SMC's law",
    "sot2_drake.core.inverse_dynamics_kernel": "the model's inverse dynamics",
    "sot2_drake.core.fuzzy.inputs_kernel": "the compensator's inputs",
    "sot2_drake.core.fuzzy.sample_kernel": "the residual sampler",
    "sot2_drake.core.fuzzy.cycle_kernel": "the fuzzy cycle",
    "sot2_drake.core.fuzzy.period_kernel": "the compensator's whole period",
    "sot2_drake.core.fuzzy.inference_kernel": "the fuzzy inference",
    "sot2_drake.core.fuzzy.type_reduction_kernel": "the Karnik-Mendel type reducer",
    "sot2_drake.core.fuzzy.composite_kernel": "the residual fit",
}
"""Every module of compiled kernels (module → what it computes). The first six have a
``warm_up()`` that compiles (or loads) their entry points; the others are compiled as the
callees of those."""

WARM_UP_MODULES: dict[str, str] = {
    module: module.replace("cycle_kernel", "cycle") for module in list(KERNEL_MODULES)[:6]}
"""The kernel modules with a ``warm_up()`` → the module that has it (the fuzzy cycle's is in
its Python side, ``core.fuzzy.cycle``), in the order :func:`warm_up_modules` calls them."""


def kernel_label(module: str) -> str:
    """What the kernels of ``module`` compute, in plain words (its name if unknown)."""
    return KERNEL_MODULES.get(module, module)


@dataclass
class CompileWatch:
    """A context manager that listens to numba's compilations while it is open.

    ``announce`` (default: a line on stderr, unless within :func:`quiet`) is called with a
    message the first time a kernel module starts compiling: "compiling the fuzzy cycle
    (sot2_drake.core.fuzzy.cycle_kernel; numba, …, once)…"; None: silent. After the block,
    :attr:`seconds` is the wall time spent compiling (the outermost compilations: the nested
    ones are inside them), :attr:`compiled` the number of functions compiled and
    :attr:`by_module` the functions and the seconds per module (without the nested
    compilations of other modules).
    """

    announce: Callable[[str], None] | None = _to_stderr
    seconds: float = 0.0
    compiled: int = 0
    kernels: int = 0
    """Of :attr:`compiled`, the project's own functions (the rest are numba's helpers)."""
    by_module: dict[str, list[float]] = field(default_factory=dict)
    """module → [functions compiled, seconds]."""
    _stack: list[list[Any]] = field(default_factory=list)
    _listener: Any = None
    _announced: set[str] = field(default_factory=set)

    def __enter__(self) -> CompileWatch:
        if AVAILABLE:
            from numba.core import event

            watch = self

            class _Listener(event.Listener):
                def on_start(self, ev: Any) -> None:
                    watch._started(ev.data["dispatcher"].py_func.__module__)

                def on_end(self, ev: Any) -> None:
                    watch._ended()

            self._listener = _Listener()
            event.register("numba:compile", self._listener)
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        if self._listener is not None:
            from numba.core import event

            event.unregister("numba:compile", self._listener)
            self._listener = None

    def _started(self, module: str) -> None:
        now = time.perf_counter()
        if self._stack:  # the enclosing compilation pauses its own clock
            self._stack[-1][2] += now - self._stack[-1][1]
        self._stack.append([module, now, 0.0, now])
        self.compiled += 1
        self.kernels += module.startswith("sot2_drake.")
        entry = self.by_module.setdefault(module, [0, 0.0])
        entry[0] += 1
        if module in KERNEL_MODULES and module not in self._announced:
            self._announced.add(module)
            if self.announce is not None:
                self.announce(f"compiling {kernel_label(module)} ({module}; numba, the first "
                              "run after install or an edit, once)…")

    def _ended(self) -> None:
        now = time.perf_counter()
        module, since, own, began = self._stack.pop()
        self.by_module[module][1] += own + now - since
        if self._stack:
            self._stack[-1][1] = now
        else:
            self.seconds += now - began

    def summary(self) -> str:
        """One line: how many kernels compiled in how many seconds (empty if none)."""
        if not self.compiled:
            return ""
        helpers = self.compiled - self.kernels
        return (f"compiled {self.kernels} kernels (and {helpers} of numba's helpers) in "
                f"{self.seconds:.1f} s; numba cached them, so the next runs load them")


def warm_up_modules(
    report: Callable[[str, str, float], None] | None = None,
    only: Collection[str] | None = None,
) -> dict[str, float]:
    """Calls the ``warm_up()`` of every module of :data:`WARM_UP_MODULES` (or of those in
    ``only``), compiling, or loading from numba's cache, its entry points; ``report(module,
    "compiled" | "loaded", seconds)`` after each. Returns the seconds per module. Without
    numba: nothing."""
    if not AVAILABLE:
        return {}
    seconds = {}
    for name, holder in WARM_UP_MODULES.items():
        if only is not None and name not in only:
            continue
        module = importlib.import_module(holder)
        start = time.perf_counter()
        with CompileWatch(announce=None) as watch:
            module.warm_up()
        seconds[name] = time.perf_counter() - start
        if report is not None:
            report(name, "compiled" if watch.compiled else "loaded", seconds[name])
    return seconds
