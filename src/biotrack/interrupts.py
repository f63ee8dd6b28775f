"""Ctrl-C, never lost: the long commands stop on it, whatever the code it lands in does with it.

``watch()`` (the command line wraps each command in it) installs a SIGINT handler that records the
interrupt before raising ``KeyboardInterrupt``. Code that must keep going past one failure (a
simulation or a figure that fails is recorded and the others run) calls ``check()`` where it records a
failure and between items of work: if Ctrl-C was pressed it raises ``KeyboardInterrupt`` again, even
when a library turned the interrupt into an ordinary error or swallowed it. Outside ``watch()``,
``check()`` does nothing and Python's own handling applies.

``run_in_processes`` spreads work over processes that ignore SIGINT (the parent alone decides), and on
an interrupt cancels what is queued and ends the workers at once instead of waiting for them.
"""

import contextlib
import multiprocessing
import signal
import threading
from concurrent.futures import ProcessPoolExecutor, as_completed

_state = {"watching": False, "interrupted": False}


def _on_sigint(signum, frame):
    _state["interrupted"] = True
    raise KeyboardInterrupt


@contextlib.contextmanager
def watch():
    """Record Ctrl-C for ``check()`` while the block runs (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, _on_sigint)
    saved = dict(_state)
    _state.update(watching=True, interrupted=False)
    try:
        yield
        check()
    finally:
        signal.signal(signal.SIGINT, previous)
        _state.update(saved)


def interrupted():
    """True when Ctrl-C was pressed inside the current ``watch()``."""
    return _state["watching"] and _state["interrupted"]


def check():
    """Raise ``KeyboardInterrupt`` if Ctrl-C was pressed inside the current ``watch()``."""
    if interrupted():
        raise KeyboardInterrupt


def _ignore_sigint():
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop(pool):
    """Cancel the queued work and end the workers now (they ignore SIGINT and would finish their task),
    then wait for the pool's own threads to finish tearing down: one still closing its pipes when the
    interpreter exits races concurrent.futures' exit hook, which writes to them (EBADF, a traceback)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # before shutdown() forgets them
    manager = getattr(pool, "_executor_manager_thread", None)  # sees the workers gone, then closes all
    if hasattr(pool, "terminate_workers"):  # Python 3.14
        pool.terminate_workers()
    else:
        for process in processes:
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:  # SIGTERM ends a worker at once; a worker held up past that is killed
        process.join(timeout=5.0)
        if process.is_alive():
            process.kill()
            process.join(timeout=5.0)
    if manager is not None:
        manager.join(timeout=10.0)


def run_in_processes(fn, argsets, workers, on_done, context="spawn"):
    """Call ``fn(*args)`` for each of ``argsets`` in ``workers`` processes; ``on_done(index, future)`` as
    each finishes (in the parent, in the order they finish). On any exception in the parent, a Ctrl-C
    included, the queued calls are cancelled and the workers ended before it propagates."""
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(context),
                               initializer=_ignore_sigint)  # context None: the platform's default
    try:
        futures = {pool.submit(fn, *args): i for i, args in enumerate(argsets)}
        for future in as_completed(futures):
            check()
            on_done(futures[future], future)
    except BaseException:
        _stop(pool)
        raise
    pool.shutdown(wait=True)
