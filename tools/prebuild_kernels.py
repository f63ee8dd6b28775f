"""Build the kernels shipped with the package, ``src/biotrack/_prebuilt/`` (see ``biotrack._jit.PREBUILT``).

A fresh install's first run would otherwise spend a minute of CPU compiling. This compiles, for each
x86-64 level, every kernel that the first things a user runs need (``WORKLOADS``: the README's first run
and its first runs of the landmark and position sensors, ``reproduce``, the Tracker, the Gym environment,
a replay of a real log through every filter) and packs each level's kernel cache as an archive, with a
manifest naming the sources (their digest), numba, Python and platform.

The workloads run once, for the highest level this CPU has, each kernel that Python asks to compile being
recorded (``BIOTRACK_RECORD_COMPILES``); every other level is then compiled from that record without
running anything, so a machine without AVX-512 builds the AVX-512 level too (compiling code is not running
it). Run it after changing the sources (``tests/test_prebuilt.py`` fails while the shipped kernels are for
other sources), from the repository's root, on a quiet tree:

    python tools/prebuild_kernels.py
    python tools/prebuild_kernels.py --check     # exit 1 if the shipped kernels are not for these sources
"""

import argparse
import importlib
import json
import os
import pickle
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
OUT = SRC / "biotrack" / "_prebuilt"
BUILT_LEVELS = ("x86-64-v4", "x86-64-v3")
"""AVX-512 and AVX2 machines (x86-64 CPUs without AVX2 compile for themselves)."""

_TRACKER = """
import biotrack, numpy as np
sc = biotrack.load_scenario("line-noise")
tracker = biotrack.Tracker.from_scenario(sc)
rng = np.random.default_rng(0)
x = np.array(sc.start, float)
for k in range(200):
    v, w = tracker.step(k * sc.dt, x + rng.normal(0, 0.01, 3))
    x = x + sc.dt * np.array([v * np.cos(x[2]), v * np.sin(x[2]), w])
tracker.update(2.0, x, R=np.eye(3) * 1e-4)  # the asynchronous calls: a pose with its R, the odometry, a GPS fix
tracker.predict(2.01, (0.5, 0.0))
tracker.update(2.02, x[:2], sensor=biotrack.sensors.SensorConfig(type="position", R=1e-4))
tracker.command(2.02)
for name in ("circle-landmarks", "line-position"):  # and the trackers of the other sensors' scenarios
    sc = biotrack.load_scenario(name)
    tracker = biotrack.Tracker.from_scenario(sc)
    for k in range(20):
        tracker.update(k * sc.dt, np.full((len(sc.sensor.parts()), 2), np.nan))
        tracker.command(k * sc.dt)
"""
_GYM = """
import gymnasium, biotrack.gym
env = gymnasium.make("biotrack/Tracking-v0")
env.reset(seed=0)
for _ in range(20):
    env.step(env.action_space.sample())
envs = biotrack.gym.TrackingVectorEnv(num_envs=512, threads=2)  # and a vector env's robots in ranges on threads
envs.reset(seed=0)
for _ in range(20):
    envs.step(envs.action_space.sample())
"""
WORKLOADS = {
    "run line-noise": ["-m", "biotrack", "run", "line-noise"],
    "run circle-landmarks": ["-m", "biotrack", "run", "circle-landmarks", "--runs", "2"],  # the other sensors' first runs (README)
    "run line-position": ["-m", "biotrack", "run", "line-position", "--runs", "2"],
    "reproduce": ["-m", "biotrack", "reproduce", "--out", "{tmp}/report"],
    "tracker": ["-c", _TRACKER],
    "gym": ["-c", _GYM],
    "replay": ["-m", "biotrack", "replay", str(ROOT / "tests" / "data" / "mrclam_excerpt"), "--filter", "all"],
}
"""What a user runs first, as the processes that run it (``{tmp}``: a scratch folder)."""


def _env(level, cache, **more):
    """The environment of a process that compiles for ``level`` (None: this CPU) into ``cache``."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), *filter(None, [os.environ.get("PYTHONPATH")])]), "NUMBA_CACHE_DIR": str(cache),
           "BIOTRACK_PREBUILT": "0", **more}
    for name in ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "BIOTRACK_THREADS"):
        env.pop(name, None)
    if level is not None:
        env.update(NUMBA_CPU_NAME=level, NUMBA_CPU_FEATURES="")
    return env


def _sources():
    """(digest, numba version, platform tag) of the sources in this tree, as the package computes them."""
    code = "import json, numba, biotrack._jit as j; print(json.dumps([j.DIGEST, numba.__version__, j.platform_tag()]))"
    out = subprocess.run([sys.executable, "-c", code], env=_env(None, tempfile.gettempdir()), capture_output=True, text=True, check=True)
    return json.loads(out.stdout.splitlines()[-1])


def _host_levels():
    code = "import json, llvmlite.binding as ll, biotrack._jit as j; print(json.dumps(j.cpu_levels(ll.get_host_cpu_features())))"
    out = subprocess.run([sys.executable, "-c", code], env=_env(None, tempfile.gettempdir()), capture_output=True, text=True, check=True)
    return json.loads(out.stdout.splitlines()[-1])


def record(level, cache, records, workloads):
    """Run the workloads with kernels for ``level`` into ``cache``, recording what Python asked to compile."""
    with tempfile.TemporaryDirectory(prefix="biotrack-prebuild-") as tmp:
        for name in workloads:
            args = WORKLOADS[name]
            start = time.perf_counter()
            args = [a.replace("{tmp}", tmp) for a in args]
            subprocess.run([sys.executable, *args], env=_env(level, cache, BIOTRACK_RECORD_COMPILES=str(records)), cwd=tmp, check=True,
                           stdout=subprocess.DEVNULL)
            print(f"  {name}: {time.perf_counter() - start:.0f} s", flush=True)


def replay(records):
    """In this process (started with the level's settings): compile each recorded kernel, running nothing."""
    done = set()
    for line in Path(records).read_text().split():
        (module, name, made_with), args, return_type = pickle.loads(bytes.fromhex(line))
        if (module, name, repr(made_with), repr(args)) in done:
            continue
        done.add((module, name, repr(made_with), repr(args)))
        make = importlib.import_module(module)
        for part in name.split("."):
            make = getattr(make, part)
        kernel = make if made_with is None else make(*made_with)
        kernel.compile(tuple(args) if return_type is None else return_type(*args))


def pack(cache, digest, level, out):
    """The cache's folder of these sources as ``out/<level>.tar.xz`` (sorted, no owners or times: the same
    kernels give the same archive)."""
    folder = Path(cache) / f"kernels-{digest}"
    staged = out / f".{level}.tar.xz.partial"

    def plain(info):
        info.uid = info.gid = 0
        info.uname = info.gname = ""
        info.mtime = 0
        return info

    with tarfile.open(staged, "w:xz", preset=9) as archive:
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            archive.add(path, arcname=path.relative_to(folder).as_posix(), filter=plain)
    os.replace(staged, out / f"{level}.tar.xz")
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def check():
    digest, numba_version, tag = _sources()
    try:
        manifest = json.loads((OUT / "manifest.json").read_text())
    except (OSError, ValueError):
        manifest = {}
    want = {"digest": digest, "numba": numba_version, "platform": tag}
    got = {k: manifest.get(k) for k in want}
    if got != want:
        print(f"the prebuilt kernels are for {got}, the sources are {want}: run python tools/prebuild_kernels.py")
        return 1
    print(f"the prebuilt kernels are for these sources ({digest}, numba {numba_version}, {tag}; levels {', '.join(manifest['levels'])})")
    return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="only say whether the shipped kernels are for these sources")
    parser.add_argument("--only", nargs="+", choices=list(WORKLOADS), default=list(WORKLOADS), metavar="WORKLOAD",
                        help=f"build the kernels of these workloads alone (default: all of {', '.join(WORKLOADS)})")
    parser.add_argument("--replay", metavar="RECORDS", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.replay:
        return replay(args.replay)
    if args.check:
        return check()
    digest, numba_version, tag = _sources()
    runnable = [level for level in BUILT_LEVELS if level in _host_levels()]
    if not runnable:
        sys.exit("this CPU runs none of the levels built (x86-64-v3 at least is needed to run the workloads)")
    with tempfile.TemporaryDirectory(prefix="biotrack-kernels-") as work:
        work = Path(work)
        records, built = work / "records", work / "built"
        built.mkdir()
        print(f"{runnable[0]}: running the workloads", flush=True)
        record(runnable[0], work / runnable[0], records, args.only)
        sizes = {runnable[0]: pack(work / runnable[0], digest, runnable[0], built)}
        for level in BUILT_LEVELS:
            if level in sizes:
                continue
            start = time.perf_counter()
            subprocess.run([sys.executable, __file__, "--replay", str(records)], env=_env(level, work / level), check=True)
            sizes[level] = pack(work / level, digest, level, built)
            print(f"{level}: compiled from the record, {time.perf_counter() - start:.0f} s", flush=True)
        if _sources()[0] != digest:
            sys.exit("the sources changed while the kernels were built: build them again on a quiet tree")
        # the old kernels give way to the new only now; the manifest last (without it no archive is used)
        OUT.mkdir(exist_ok=True)
        (OUT / "manifest.json").unlink(missing_ok=True)
        for old in OUT.glob("*.tar.xz"):
            old.unlink()
        for level in BUILT_LEVELS:
            shutil.move(built / f"{level}.tar.xz", OUT / f"{level}.tar.xz")
    manifest = {"digest": digest, "numba": numba_version, "platform": tag, "levels": list(BUILT_LEVELS), "workloads": args.only}
    (OUT / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    for level in BUILT_LEVELS:
        print(f"{level}: {sizes[level] / 1e6:.1f} MB of kernels, {(OUT / f'{level}.tar.xz').stat().st_size / 1e6:.1f} MB packed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
