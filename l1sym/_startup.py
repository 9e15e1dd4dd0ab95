"""Ctrl-C and SIGTERM while the ``l1sym`` console script imports numpy, SciPy and CasADi.

:func:`l1sym.cli.main` imports the chosen command's module (:mod:`l1sym.commands`: NumPy, SciPy, CasADi, orjson) after
parsing, a second or more on a loaded machine; a signal while they load printed a 16-49-line traceback and exited 1
or 130.  :func:`guard` (the first thing ``import l1sym`` does) installs, for the console script and ``python -m
l1sym`` only, handlers that print the one line and leave with 130 / 143 -- nothing can have been written yet;
:func:`release` (what ``main`` does once the command's module is imported) restores Python's own SIGINT handling, so an interrupt from then on goes through ``main``'s ``except KeyboardInterrupt``.  A program
that imports l1sym as a library keeps its handlers.

A worker process of l1sym's own process pool (:func:`l1sym.simulate.sweep._start_pool` spawns it with
:data:`WORKER_ENV` set to its own pid) ignores SIGINT from the first ``import l1sym`` on -- its parent handles a
Ctrl-C to the group and stops the pool.  The spawn re-imports the parent's main module (``l1sym.cli``) and the
task's modules before the pool's initializer runs, seconds of numpy, SciPy and CasADi on a loaded machine, and a
library loaded then can leave SIGINT unblocked in a thread of its own: a Ctrl-C there printed the worker's
traceback.  Ignoring it discards a Ctrl-C still pending from the parent's mask too.  SIGTERM (the pool's
``terminate``) keeps its default: the worker ends without a word.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["guard", "release", "console_script", "signals_held", "WORKER_ENV"]

#: Set by l1sym's process pool, for the workers it spawns, to its own pid: such a worker ignores SIGINT.
WORKER_ENV = "L1SYM_POOL_PARENT"

_MESSAGES = {
    signal.SIGINT: (b"l1sym: interrupted; nothing written\n", 130),
    signal.SIGTERM: (b"l1sym: terminated; nothing written\n", 143),
}


def _leave(signum, frame) -> None:  # noqa: ARG001
    text, status = _MESSAGES[signum]
    os.write(2, text)
    os._exit(status)


#: The modules ``python -m`` runs as the command line.
_MODULES = ("l1sym", "l1sym.cli", "l1sym.__main__")
#: The interpreter's options that take the next argument.
_WITH_ARGUMENT = ("-W", "-X", "--check-hash-based-pycs")


def console_script() -> bool:
    """This process is the command line: the ``l1sym`` console script, or ``python -m l1sym`` (or
    ``l1sym.cli``) -- told by the interpreter's own arguments, since ``-m`` imports the package before its
    ``__main__`` exists."""
    main = sys.modules.get("__main__")
    if os.path.basename(getattr(main, "__file__", None) or "") == "l1sym":
        return True
    argv = list(getattr(sys, "orig_argv", None) or ())[1:]
    while argv:
        arg = argv.pop(0)
        if arg == "-m":
            return bool(argv) and argv[0] in _MODULES
        if arg.startswith("-m"):
            return arg[2:] in _MODULES
        if arg in _WITH_ARGUMENT:
            argv = argv[1:]
        elif not arg.startswith("-") or arg in ("-c", "-"):
            return False
    return False


def guard() -> None:
    """Install the start-up handlers when this process is the ``l1sym`` console script (in its main thread, with
    Python's default handlers in place); in a worker of l1sym's process pool, ignore SIGINT."""
    if threading.current_thread() is not threading.main_thread():
        return
    if os.environ.get(WORKER_ENV) == str(os.getppid()):  # a child of the pool's process itself, no grandchild
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        return
    if not console_script():
        return
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _leave)
    if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _leave)


def release() -> None:
    """Python's own handlers back, where :func:`guard` installed its own."""
    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGINT) is _leave:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if signal.getsignal(signal.SIGTERM) is _leave:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextmanager
def signals_held(blocked: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """SIGINT and SIGTERM held back for a few lines that must run together or not at all, then delivered on the
    way out (their handlers run after the block, where the block's caller is).

    Two holds, because a mask alone does not hold a Python handler: a signal sent to the process goes to any
    thread that does not block it (OpenBLAS's threads, tqdm's monitor: three threads in a sweep, none blocking),
    and Python runs its handler in the main thread whatever that thread's mask -- a KeyboardInterrupt raised in
    the middle of ``multiprocessing.Pool()`` under a blocked mask, found by the sweep's signal tests.  So in the
    main thread the two handlers are swapped for one that notes the signal (a handler set to SIG_IGN keeps it),
    and ``blocked`` is blocked in the calling thread's mask, which the processes it starts inherit (fork and exec
    keep it).  On the way out the handlers and the mask come back first, then each signal noted is raised again,
    once.  A signal whose C-level handler ran but whose Python handler had not yet run meanwhile reaches the
    restored handler by itself."""
    noted: list[int] = []
    swapped: dict[int, signal._HANDLER] = {}  # (not evaluated: typing is not imported at start-up)
    if threading.current_thread() is threading.main_thread():

        def note(signum, frame) -> None:  # noqa: ARG001
            if signum not in noted:
                noted.append(signum)

        for signum in (signal.SIGINT, signal.SIGTERM):
            previous = signal.getsignal(signum)
            if previous is not None and previous != signal.SIG_IGN:
                swapped[signum] = previous
                signal.signal(signum, note)
    old = signal.pthread_sigmask(signal.SIG_BLOCK, set(blocked)) if hasattr(signal, "pthread_sigmask") else None
    try:
        yield
    finally:
        for held, handler in swapped.items():
            signal.signal(held, handler)
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        for came in noted:
            signal.raise_signal(came)
