"""Start-up: how long a single run takes from the shell, the first time ever (compiling) and afterwards (cached).

Each measurement is a fresh process, as a user's ``biotrack run NAME`` is. For each scenario a new, empty
kernel cache (``NUMBA_CACHE_DIR``, a temporary folder) is made: the first run in it compiles every kernel
the run needs (cold), the next ``--repeats`` load them from that cache (warm). Reported: the child's wall
time and its CPU time (user + sys, from ``os.wait4``), medians over the repeats. On a shared machine the
CPU time is the steadier guide; wall time includes waiting for a core. For reference it also times a
process that only imports numba (the floor under any run) and one that imports biotrack's CLI.

    python benchmarks/startup.py                           # line-4 (no filter) and line-noise (UKF)
    python benchmarks/startup.py --repeats 9 --cold-repeats 2 circle-noise
"""

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

TARGET_COLD, TARGET_WARM = 30.0, 2.0
"""Seconds: the first ever run (compiling), and a run that finds the kernels cached."""


def timed(cmd, env):
    """(wall s, CPU s of the child) of one process running ``cmd``, which must succeed."""
    start = time.perf_counter()
    child = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    child.returncode = os.waitstatus_to_exitcode(status)
    err = child.stderr.read().decode(errors="replace")
    child.stderr.close()
    if child.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {child.returncode}:\n{err}")
    return wall, usage.ru_utime + usage.ru_stime


def biotrack_command():
    """The ``biotrack`` script installed beside this interpreter (what a user types), else ``python -m biotrack``."""
    script = shutil.which("biotrack", path=os.path.dirname(sys.executable))
    return [script] if script else [sys.executable, "-m", "biotrack"]


def measure(cmd, repeats, cache, cold_repeats=0):
    """[("cold" | "warm", (wall, cpu))]: cold runs each start from an empty cache (the first in ``cache``),
    warm runs find ``cache`` filled."""
    rows = []
    for i in range(cold_repeats):
        with tempfile.TemporaryDirectory(prefix="biotrack-cold-") as empty:
            rows.append(("cold", timed(cmd, dict(os.environ, NUMBA_CACHE_DIR=cache if i == 0 else empty))))
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    if not cold_repeats:
        timed(cmd, env)  # fill the cache
    rows += [("warm", timed(cmd, env)) for _ in range(repeats)]
    return rows


def summary(rows, kind):
    times = [t for k, t in rows if k == kind]
    if not times:
        return None
    return len(times), statistics.median(w for w, _ in times), statistics.median(c for _, c in times)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", default=["line-4", "line-noise"], help="Shipped scenario names or TOML files.")
    parser.add_argument("--repeats", type=int, default=5, help="Warm runs per scenario (default 5).")
    parser.add_argument("--cold-repeats", type=int, default=1, help="Cold runs per scenario, each compiling from scratch (default 1).")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.cold_repeats < 0:
        parser.error("--repeats must be >= 1 and --cold-repeats >= 0")

    import numba

    load = os.getloadavg()
    print(f"{os.cpu_count()}-core {platform.machine()}, Python {platform.python_version()}, numba {numba.__version__}; "
          f"load average {load[0]:.2f} at the start; medians of the runs; CPU = user + sys of the child process")
    print()
    header = f"{'command':44s} {'cache':5s} {'runs':>4s} {'wall s':>8s} {'CPU s':>8s}  target"
    print(header)
    print("-" * len(header))
    bt = biotrack_command()
    cases = [([sys.executable, "-c", "import numba"], "python -c 'import numba'", 0, None),
             ([sys.executable, "-c", "import biotrack.cli"], "python -c 'import biotrack.cli'", 0, None)]
    cases += [(bt + ["run", name], f"biotrack run {name}", args.cold_repeats, name) for name in args.scenarios]
    for cmd, label, cold, scenario in cases:
        with tempfile.TemporaryDirectory(prefix="biotrack-cache-") as cache:
            rows = measure(cmd, args.repeats, cache, cold)
        for kind in ("cold", "warm"):
            s = summary(rows, kind)
            if s is None:
                continue
            n, wall, cpu = s
            target = (TARGET_COLD if kind == "cold" else TARGET_WARM) if scenario else None
            note = "" if target is None else f"<= {target:g} s: {'met' if cpu <= target else 'NOT met'} (CPU)"
            print(f"{label:44s} {kind:5s} {n:4d} {wall:8.2f} {cpu:8.2f}  {note}", flush=True)
    print()
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
