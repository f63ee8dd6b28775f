"""Ctrl-C stops the long commands promptly with exit code 130, is never recorded as a failure nor
swallowed, and leaves the output folder as it was (the previous complete report, or nothing)."""

import contextlib
import os
import signal
import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

from biotrack.cli import main
from biotrack.report import experiments
from biotrack.runtime import interrupts
from biotrack.runtime.outputs import staged_folder
from conftest import COMPILE, cpu_seconds, wait_for_exit, wait_until_working


def _swallowing_simulate(*args, **kwargs):
    """A library that turns Ctrl-C into an ordinary error (the interrupt lands inside it)."""
    try:
        signal.raise_signal(signal.SIGINT)
        time.sleep(0.1)
    except KeyboardInterrupt:
        raise RuntimeError("something inside failed") from None


def test_an_interrupt_turned_into_an_error_is_not_recorded_as_a_failed_simulation(monkeypatch):
    monkeypatch.setattr(experiments, "simulate", _swallowing_simulate)
    sims = [experiments.Simulation(key=f"s{i}", scenario="line-4") for i in range(3)]
    done = []
    with pytest.raises(KeyboardInterrupt), interrupts.watch():
        experiments.run_simulations(sims, 2, 0, on_done=done.append)
    assert done == []  # the first one stopped everything; nothing was recorded as failed


def test_an_interrupt_swallowed_whole_still_stops_the_command(monkeypatch):
    def swallowed(*args, **kwargs):
        try:
            signal.raise_signal(signal.SIGINT)
            time.sleep(0.1)
        except KeyboardInterrupt:
            pass  # and the work "finishes"

    monkeypatch.setattr(experiments, "simulate", swallowed)
    with pytest.raises(KeyboardInterrupt), interrupts.watch():
        experiments.run_simulations([experiments.Simulation(key="s", scenario="line-4")] * 2, 2, 0)


def test_an_interrupt_turned_into_an_error_anywhere_in_the_block_is_an_interrupt():
    """As when Ctrl-C lands in a callback numba's compiler makes from LLVM, which then fails otherwise."""
    with pytest.raises(KeyboardInterrupt), interrupts.watch():
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            raise RuntimeError("the compile failed") from None
    with pytest.raises(RuntimeError), interrupts.watch():  # without an interrupt, an error is itself
        raise RuntimeError("a failure")


def test_the_cli_exits_130_on_ctrl_c(monkeypatch):
    import biotrack.sim.simulation

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(biotrack.sim.simulation, "simulate", interrupted)
    out = CliRunner().invoke(main, ["run", "line-4"])
    assert out.exit_code == 130 and "interrupted" in out.output and "Traceback" not in out.output


def _old_report(folder):
    with staged_folder(folder, "report") as stage:
        (stage / "report.md").write_text("the old complete report")
        (stage / "figures").mkdir()
        (stage / "figures" / "fig-4.1.png").write_text("old figure")
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _contents(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


@pytest.mark.parametrize(("work", "jobs", "group", "sig"), [(3.0, 1, False, signal.SIGINT), (6.0, 1, False, signal.SIGINT),
                                                      (10.0, 1, True, signal.SIGINT), (8.0, 2, True, signal.SIGINT),
                                                      (6.0, 1, False, signal.SIGTERM), (8.0, 2, False, signal.SIGTERM)])
def test_ctrl_c_during_reproduce_exits_130_at_once_and_leaves_the_old_report(tmp_path, work, jobs, group, sig):
    """Interrupted after ``work`` seconds of CPU (loading, compiling or simulating, whatever the load), it ends
    at once: less than a second of work after the interrupt (CPU time, which load does not stretch; the
    simulations left would take minutes), within 30 s of wall.
    SIGTERM (a service manager's, ``kill``'s) stops it the same way, with exit code 143: it left the
    staged report behind when it ended the process at once."""
    out = tmp_path / "report"
    old = _old_report(out)
    logs = tmp_path.parent / f"{tmp_path.name}-logs"
    logs.mkdir()
    with open(logs / "stdout", "w") as stdout, open(logs / "stderr", "w") as stderr:
        proc = subprocess.Popen([sys.executable, "-m", "biotrack", "reproduce", "--runs", "3", "--jobs", str(jobs), "--out", str(out)],
                                stdout=stdout, stderr=stderr, start_new_session=True, cwd=tmp_path)
    if not wait_until_working(proc, work):  # (its stderr says nothing until the end where no kernel compiles)
        pytest.fail("reproduce ended before the interrupt: " + (logs / "stderr").read_text()[-2000:])
    at_interrupt = cpu_seconds(proc.pid)
    if group:  # as a terminal does: the whole process group, workers included
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    try:
        after = wait_for_exit(proc, 30) - at_interrupt
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    err = (logs / "stderr").read_text()
    assert proc.returncode == (130 if sig == signal.SIGINT else 143), err[-2000:]
    assert err.strip().splitlines()[-1].startswith("interrupted" if sig == signal.SIGINT else "terminated"), err[-2000:]  # (... while compiling)
    assert "Traceback" not in err
    assert after < 1.0, after
    assert _contents(out) == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]  # nothing staged left behind


def test_an_interrupt_ends_the_worker_processes_and_the_pool_threads_at_once():
    """Nothing of the pool runs once the interrupt propagates: a pool thread still tearing down races
    the interpreter's exit (concurrent.futures' atexit hook writes to a pipe that thread closes)."""
    import multiprocessing
    import threading

    def stop(index, future):
        raise KeyboardInterrupt

    before = set(multiprocessing.active_children())  # any left by other tests are not this call's
    threads = set(threading.enumerate())
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):  # the first call returns at once; the others would sleep 60 s
        interrupts.run_in_processes(time.sleep, [(0,), (60,), (60,)], 2, stop)
    assert time.monotonic() - start < 30
    assert set(multiprocessing.active_children()) - before == set()
    assert set(threading.enumerate()) - threads == set()


_IN_C = """
import hashlib, signal, sys
from biotrack.runtime import interrupts
# each case sets its own disposition: a child inherits an ignored SIGINT from whoever started it
signal.signal(signal.SIGINT, signal.SIG_IGN if sys.argv[1] == "ignored" else signal.default_int_handler)
guard = interrupts.ExitOnInterrupt("while testing")
guard.start()
print("ready", flush=True)
hashlib.pbkdf2_hmac("sha256", b"x", b"y", int(sys.argv[2]))  # seconds in C without a return to Python, as LLVM
guard.stop()
print("finished", flush=True)
"""


@pytest.mark.parametrize("sigint", ["raises", "ignored"])
def test_ctrl_c_inside_c_code_ends_the_process_within_a_second_unless_sigint_is_ignored(sigint):
    """``ExitOnInterrupt``: Python would run its handler only once the C call returns; a process that
    ignores SIGINT (a pool's worker: the parent decides) is left to finish."""
    rounds = 3_000_000 if sigint == "ignored" else 200_000_000  # ~1 s of C, or far longer than the test waits
    proc = subprocess.Popen([sys.executable, "-c", _IN_C, sigint, str(rounds)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline() == "ready\n"
        time.sleep(0.3)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
        took = time.monotonic() - sent
    finally:
        proc.kill()
    if sigint == "ignored":
        assert proc.returncode == 0 and out == "finished\n" and err == ""
    else:
        assert proc.returncode == 130 and err == "interrupted (while testing)\n" and out == ""
        assert took < 5.0, took  # GRACE (0.25 s) on a timer, and a thread's wake-up: load barely stretches it


def test_ctrl_c_while_kernels_compile_ends_the_command_at_once(tmp_path):
    """A compile holds the main thread in LLVM for seconds at a time (an empty kernel cache: the command
    compiles its kernels); Ctrl-C there still ends it at once, with exit code 130: less than a second of
    work after it (CPU time, which load does not stretch; the compiles would take tens of seconds)."""
    import queue
    import threading

    env = {**os.environ, **COMPILE, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.Popen([sys.executable, "-m", "biotrack", "run", "line-noise", "--runs", "2"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    lines = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stderr], daemon=True).start()  # read as it comes
    try:
        first = lines.get(timeout=300)  # importing, reading the scenario, then the first compile says so
        assert first.startswith("biotrack: compiling kernels, "), first
        time.sleep(3.0)  # well inside the compiles
        assert proc.poll() is None
        at_interrupt = cpu_seconds(proc.pid)
        proc.send_signal(signal.SIGINT)
        after = wait_for_exit(proc, 30) - at_interrupt
    finally:
        proc.kill()
    said = "".join(lines.get() for _ in range(lines.qsize()))
    assert proc.returncode == 130 and after < 1.0, (after, said)


@pytest.mark.parametrize("command", [["list"], ["show", "no-such-scenario"]])
def test_a_command_run_as_the_process_ignores_ctrl_c_once_it_is_done(command):
    """Once the command's work is done (or its error said), a Ctrl-C while the interpreter exits would end
    the process by SIGINT with nothing said (its handlers are reset by then): the command's last act is
    to ignore it. Called in a process (CliRunner), the command restores the handler it found."""
    probe = ("import atexit, signal, sys\n"
             "atexit.register(lambda: print('ignored' if signal.getsignal(signal.SIGINT) is signal.SIG_IGN else 'not', file=sys.stderr))\n"
             f"sys.argv = ['biotrack', *{command!r}]\n"
             "from biotrack.cli import entry\n"
             "entry()\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert done.stderr.rstrip().endswith("ignored"), done.stderr
    before = signal.getsignal(signal.SIGINT)
    CliRunner().invoke(main, command)
    assert signal.getsignal(signal.SIGINT) is before


def test_ctrl_c_while_the_command_line_loads_is_the_commands_own_end():
    """``import biotrack`` loads nothing heavy, so Ctrl-C while the command line imports numpy, numba and the
    rest lands in the entry point, which ends as an interrupted command does: it printed the imports'
    traceback. (The interrupt is raised by an import hook as numpy is imported.)"""
    code = ("import sys\n"
            "class Stop:\n"
            "    def find_spec(self, name, path, target=None):\n"
            "        if name == 'numpy':\n"
            "            raise KeyboardInterrupt\n"
            "sys.meta_path.insert(0, Stop())\n"
            "import biotrack\n"
            "assert 'numpy' not in sys.modules and biotrack.__version__\n"
            "sys.argv = ['biotrack', 'list']\n"
            "from biotrack.__main__ import main\n"
            "main()\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 130 and done.stderr == "interrupted\n", done.stderr


def test_ctrl_c_while_click_parses_the_command_line_is_the_commands_own_end():
    """Between the imports and the command's own handler, click parses the command line; Ctrl-C there ended
    with click's "Aborted!" and exit 1 (a random-moment Ctrl-C found it). The interrupt is raised as click
    makes the command's context."""
    code = ("import sys, click\n"
            "def stop(*args, **kwargs):\n"
            "    raise KeyboardInterrupt\n"
            "click.Context.__init__ = stop\n"
            "sys.argv = ['biotrack', 'list']\n"
            "from biotrack.__main__ import main\n"
            "main()\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 130 and done.stderr.strip() == "interrupted", done.stderr
