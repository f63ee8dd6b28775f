"""Start-up: how long a single run takes from the shell, the first time ever and afterwards (cached).

Each measurement is a fresh process, as a user's ``biotrack run NAME`` is. For each scenario a new, empty
kernel cache (``NUMBA_CACHE_DIR``, a temporary folder) is made for each first run: ``first`` is a fresh
install's first run (its cache starts from the kernels built with the package, ``biotrack._jit.PREBUILT``,
where they are for this CPU and these sources), ``compile`` the same compiling every kernel for this very
CPU (``BIOTRACK_PREBUILT=0``: what a first run costs where no prebuilt kernels apply); the next
``--repeats`` load the kernels from a filled cache (``warm``). Reported: the child's wall time and its CPU
time (user + sys, from ``os.wait4``), medians over the repeats. On a shared machine the CPU time is the
steadier guide; wall time includes waiting for a core. For reference it also times a process that only
imports numba (the floor under any run) and one that imports biotrack's CLI.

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

TARGETS = {"first": 10.0, "compile": 30.0, "warm": 2.0}
"""CPU seconds: a fresh install's first run, a first run compiling every kernel, a run that finds them cached."""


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


def measure(cmd, repeats, cold_repeats=0):
    """[("first" | "compile" | "warm", (wall, cpu))]: each first run starts from an empty cache, with the
    prebuilt kernels (``first``) and without (``compile``); the warm runs find a cache the first run filled."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="biotrack-cache-") as caches:
        for i in range(max(cold_repeats, 1)):
            for kind, env in (("first", {}), ("compile", {"BIOTRACK_PREBUILT": "0"})):
                if kind == "compile" and not cold_repeats:
                    continue
                cache = os.path.join(caches, f"{kind}-{i}")
                timing = timed(cmd, dict(os.environ, NUMBA_CACHE_DIR=cache, **env))
                if cold_repeats:
                    rows.append((kind, timing))
        env = dict(os.environ, NUMBA_CACHE_DIR=os.path.join(caches, "first-0"))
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
    parser.add_argument("--cold-repeats", type=int, default=1, help="First runs per scenario of each kind, each on an empty cache (default 1).")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.cold_repeats < 0:
        parser.error("--repeats must be >= 1 and --cold-repeats >= 0")

    import numba

    load = os.getloadavg()
    print(f"{os.cpu_count()}-core {platform.machine()}, Python {platform.python_version()}, numba {numba.__version__}; "
          f"load average {load[0]:.2f} at the start; medians of the runs; CPU = user + sys of the child process")
    print()
    from biotrack import _jit

    print(f"prebuilt kernels: {_jit.LEVEL or 'none for this CPU and these sources'}")
    header = f"{'command':36s} {'run':7s} {'runs':>4s} {'wall s':>8s} {'CPU s':>8s}  target"
    print(header)
    print("-" * len(header))
    bt = biotrack_command()
    cases = [([sys.executable, "-c", "import numba"], "python -c 'import numba'", 0, None),
             ([sys.executable, "-c", "import biotrack.cli"], "python -c 'import biotrack.cli'", 0, None)]
    cases += [(bt + ["run", name], f"biotrack run {name}", args.cold_repeats, name) for name in args.scenarios]
    for cmd, label, cold, scenario in cases:
        rows = measure(cmd, args.repeats, cold)
        for kind in ("first", "compile", "warm"):
            s = summary(rows, kind)
            if s is None:
                continue
            n, wall, cpu = s
            target = TARGETS[kind] if scenario else None
            note = "" if target is None else f"<= {target:g} s: {'met' if cpu <= target else 'NOT met'} (CPU)"
            print(f"{label:36s} {kind:7s} {n:4d} {wall:8.2f} {cpu:8.2f}  {note}", flush=True)
    print()
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
