"""Ctrl-C, never lost: the long commands stop on it, whatever the code it lands in does with it.

``watch()`` (the command line wraps each command in it) installs a SIGINT handler that records the
interrupt before raising ``KeyboardInterrupt``. Code that must keep going past one failure (a
simulation or a figure that fails is recorded and the others run) calls ``check()`` where it records a
failure and between items of work: if Ctrl-C was pressed it raises ``KeyboardInterrupt`` again, even
when a library turned the interrupt into an ordinary error or swallowed it. Outside ``watch()``,
``check()`` does nothing and Python's own handling applies.

``run_in_processes`` spreads work over processes that ignore SIGINT (the parent alone decides), and on
an interrupt cancels what is queued and ends the workers at once instead of waiting for them.

``ExitOnInterrupt`` covers code that does not return to Python for seconds (numba's compiler in LLVM,
``_jit``): Python runs a signal handler only between bytecodes, so Ctrl-C there would wait for it.
"""

import contextlib
import multiprocessing
import os
import signal
import socket
import sys
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

_state = {"watching": False, "interrupted": None}  # the interrupt's class once one came


class Terminated(KeyboardInterrupt):
    """SIGTERM to a command run as the process (``watch(last=True)``): the same stop as Ctrl-C (what is
    being written is dropped, earlier outputs are left as they were), exit code 143."""


def _on_sigint(signum, frame):
    _state["interrupted"] = KeyboardInterrupt
    raise KeyboardInterrupt


def _on_sigterm(signum, frame):
    _state["interrupted"] = Terminated
    raise Terminated


def sigterm_is_an_interrupt():
    """Whether SIGTERM is taken as ``Terminated`` now (a command run as the process, ``watch(last=True)``)."""
    return signal.getsignal(signal.SIGTERM) is _on_sigterm


@contextlib.contextmanager
def watch(last=False):
    """Record Ctrl-C for ``check()`` while the block runs (main thread only; elsewhere a no-op).

    ``last``: the block is the process's last work (a command of the command line run as the process):
    SIGTERM stops it as Ctrl-C does (``Terminated``), and on leaving it SIGINT is ignored instead of
    restored. The work is done or its end is being said, and a Ctrl-C while the interpreter then exits
    (its handlers reset) would end it by the signal, silently."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, _on_sigint)
    previous_term = signal.signal(signal.SIGTERM, _on_sigterm) if last else None
    previous_hook = sys.unraisablehook
    if last:
        previous = signal.SIG_IGN
        sys.unraisablehook = _quiet_when_interrupted
    saved = dict(_state)
    _state.update(watching=True, interrupted=None)
    try:
        yield
        check()
    except Exception:
        if _state["interrupted"]:  # a library turned the interrupt into an error of its own (numba's compiler may)
            raise _state["interrupted"] from None
        raise
    finally:
        signal.signal(signal.SIGINT, previous)
        if last:
            signal.signal(signal.SIGTERM, previous_term)
            sys.unraisablehook = previous_hook
        _state.update(saved)


def _quiet_when_interrupted(unraisable):
    """``sys.unraisablehook`` of a command: the interrupt raised where Python can only print it ("Exception
    ignored in": a callback from C, as llvmlite's while numba compiles) is not printed, its traceback and
    all; it is recorded, and the command ends on it (``check``, ``ExitOnInterrupt``)."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt) and _state["interrupted"]:
        return
    sys.__unraisablehook__(unraisable)


def interrupted():
    """True when Ctrl-C was pressed (or, in the process's command, SIGTERM came) inside the current ``watch()``."""
    return bool(_state["watching"] and _state["interrupted"])


def check():
    """Raise ``KeyboardInterrupt`` (``Terminated`` for a SIGTERM) if one came inside the current ``watch()``."""
    if interrupted():
        raise _state["interrupted"]


class ExitOnInterrupt:
    """Between ``start()`` and ``stop()`` (called by the main thread), Ctrl-C ends the process within
    ``GRACE`` seconds with exit code 130, even while that thread is inside C code.

    Python's own handler raises ``KeyboardInterrupt`` as soon as the thread runs Python again, which
    is how the interrupt normally ends the block; when it has not by ``GRACE`` seconds, a thread woken
    by the signal (``signal.set_wakeup_fd``) says so on stderr and ends the process (SIGTERM too, exit
    code 143, where the command takes it: ``watch(last=True)``). It acts only where
    SIGINT raises ``KeyboardInterrupt`` (Python's default handler or ``watch()``'s): a process that
    ignores SIGINT, or handles it its own way, is left to do so. Other threads' blocks are not covered
    (only the main thread may set the wakeup fd)."""

    GRACE = 0.25

    def __init__(self, what):
        self.what = what
        self._reader = self._writer = None
        self._previous_fd = -1
        self._idle = threading.Event()
        self._idle.set()

    def start(self):
        if threading.current_thread() is not threading.main_thread() or not self._idle.is_set():
            return
        if signal.getsignal(signal.SIGINT) not in (signal.default_int_handler, _on_sigint):
            return
        if self._reader is None:  # once: the socket pair and the thread that waits on it
            self._reader, self._writer = socket.socketpair()
            self._writer.setblocking(False)
            threading.Thread(target=self._watch, name="biotrack-interrupt", daemon=True).start()
        self._previous_fd = signal.set_wakeup_fd(self._writer.fileno(), warn_on_full_buffer=False)
        self._idle.clear()

    def stop(self):
        if not self._idle.is_set() and threading.current_thread() is threading.main_thread():
            self._idle.set()
            signal.set_wakeup_fd(self._previous_fd, warn_on_full_buffer=False)

    def _watch(self):
        while True:
            signals = self._reader.recv(64)
            if self._previous_fd != -1:  # whoever set the wakeup fd before us (an asyncio loop) still hears it
                with contextlib.suppress(OSError):
                    os.write(self._previous_fd, signals)
            terminated = signal.SIGTERM in signals and sigterm_is_an_interrupt()
            if (signal.SIGINT in signals or terminated) and not self._idle.wait(self.GRACE):  # the main thread is not back in Python
                os.write(2, f"{'terminated' if terminated else 'interrupted'} ({self.what})\n".encode())
                os._exit(143 if terminated else 130)


def _start_worker(compile_said):
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from .. import _jit

    _jit.share_compile_notice(compile_said)  # the pool says once that kernels compile, not each worker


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


@contextlib.contextmanager
def _children_ignore_sigint():
    """Processes started in the block ignore SIGINT from their first instruction: a Ctrl-C while a worker
    still imports (before its initializer) would otherwise print its traceback. An ignored signal stays
    ignored across exec; the parent ignores it for the few milliseconds its pool takes to start them."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


STALL_SECONDS = 3600.0
"""The longest ``run_in_processes`` waits with no call finishing before it gives up on its workers."""


class WorkersStalled(RuntimeError):
    """No worker process finished a call within ``STALL_SECONDS``: they were ended."""


def run_in_processes(fn, argsets, workers, on_done, context="spawn", stall=None):
    """Call ``fn(*args)`` for each of ``argsets`` in ``workers`` processes; ``on_done(index, future)`` as
    each finishes (in the parent, in the order they finish). On any exception in the parent, a Ctrl-C
    included, the queued calls are cancelled and the workers ended before it propagates. Every wait is
    bounded: ``stall`` seconds (``STALL_SECONDS``) with no call finishing ends the workers with a
    ``WorkersStalled`` that says so; once all are done, a worker that does not exit is ended."""
    from .. import _jit

    stall = STALL_SECONDS if stall is None else stall
    mp_context = multiprocessing.get_context(context)  # context None: the platform's default
    compile_said = mp_context.Value("b", _jit.compile_notice.said.value)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp_context, initializer=_start_worker, initargs=(compile_said,))
    said_before = _jit.share_compile_notice(compile_said)
    try:
        with _children_ignore_sigint():
            futures = {pool.submit(fn, *args): i for i, args in enumerate(argsets)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=stall, return_when=FIRST_COMPLETED)
            if not done:
                raise WorkersStalled(f"no worker process finished its work within {stall:g} s ({len(pending)} of {len(futures)} "
                                     "calls left): the workers were ended")
            for future in done:
                check()
                on_done(futures[future], future)
    except BaseException:
        _stop(pool)
        raise
    finally:
        said_before.value = compile_said.value
        _jit.share_compile_notice(said_before)
    _finish(pool)


def _finish(pool, seconds=30.0):
    """Shut an idle pool down, waiting at most ``seconds`` for each worker to exit; one that does not is killed."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False)
    for process in processes:
        process.join(timeout=seconds)
        if process.is_alive():
            process.kill()
            process.join(timeout=5.0)
    if manager is not None:
        manager.join(timeout=seconds)
