"""Ctrl-C during a CasADi solve: CasADi turns it into a failed solve or another exception; the
block below turns it back into a KeyboardInterrupt, so that an interrupted run stops (and the
command line exits 130) instead of being carried on as a solver failure."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["interruptible", "raise_if_interrupted"]


#: Signals received during the outermost :func:`interruptible` (main thread only).
_HIT: list[int] = []
_DEPTH = [0]


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """Ctrl-C (and SIGTERM where the caller made it raise, as the CLI does) inside the block
    leaves it as KeyboardInterrupt, whatever CasADi made of it.

    CasADi turns a KeyboardInterrupt raised inside IPOPT into a failed solve
    ("NonIpopt_Exception_Thrown") and returns normally, and one raised while SWIG converts a
    Function's arguments into a ``NotImplementedError`` ("Wrong number or type of arguments"):
    the outermost block records every such signal, and on leaving any block, normally or with
    another exception, a recorded signal is raised as KeyboardInterrupt, so that an interrupted
    solve is never taken for a failed one and a run is not carried on. Off the main thread,
    nothing changes.
    """
    main = threading.current_thread() is threading.main_thread()
    olds: dict[int, Any] = {}
    if main and _DEPTH[0] == 0:
        _HIT.clear()
        for sig in (signal.SIGINT, signal.SIGTERM):
            old = signal.getsignal(sig)
            if callable(old):
                def handler(signum, frame, _old=old):
                    _HIT.append(signum)
                    _old(signum, frame)

                olds[sig] = old
                signal.signal(sig, handler)
    if main:
        _DEPTH[0] += 1
    try:
        yield
    except KeyboardInterrupt:
        raise
    except Exception:
        if main and _HIT:
            raise KeyboardInterrupt from None
        raise
    finally:
        if main:
            _DEPTH[0] -= 1
        for sig, old in olds.items():
            signal.signal(sig, old)
    if main and _HIT:
        raise KeyboardInterrupt


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if a signal reached the enclosing :func:`interruptible` block:
    a loop calls it once per step, so that a Ctrl-C that CasADi turned into a counted fault (a
    failed solve, an exception the loop survives) stops the loop at once."""
    if threading.current_thread() is threading.main_thread() and _HIT:
        raise KeyboardInterrupt
