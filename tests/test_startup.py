"""Start-up: importing biotrack loads no heavy module it does not need and compiles nothing; the kernels of
fixed signature compile on first use, to that signature; the on-disk cache is keyed by every source file,
so a changed callee never leaves a stale caller (the files no compiled code depends on excepted)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

import biotrack
from biotrack import _jit
from biotrack.estimation import ekf, ukf
from biotrack.estimation.models import linear_model
from conftest import COMPILE, imports_of

PACKAGE = Path(biotrack.__file__).resolve().parent


def _child(code, **env):
    """Run ``code`` in a fresh interpreter; its last line of output, parsed as JSON."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env={**os.environ, **env}).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_importing_the_cli_loads_no_plotting_tables_or_optimiser_and_compiles_nothing(tmp_path):
    loaded = _child(
        "import json, sys, numba, biotrack, biotrack.cli\n"
        "from biotrack._jit import _OnFirstCall\n"
        "kernels = [obj for mod in list(sys.modules.values()) if (mod.__name__ or '').startswith('biotrack')\n"
        "           for obj in vars(mod).values() if isinstance(obj, _OnFirstCall)]\n"
        "jitted = [obj for mod in list(sys.modules.values()) if (mod.__name__ or '').startswith('biotrack')\n"
        "          for obj in vars(mod).values() if isinstance(obj, numba.core.registry.CPUDispatcher)]\n"
        "heavy = ['matplotlib', 'pandas', 'rich', 'scipy.stats', 'scipy.optimize', 'filterpy', 'jax']\n"
        "print(json.dumps({'heavy': [m for m in heavy if m in sys.modules], 'kernels': len(set(kernels)),\n"
        "                  'compiled': sorted({k.py_func.__qualname__ for k in jitted if k.signatures})}))",
        NUMBA_CACHE_DIR=str(tmp_path),
    )
    assert loaded["heavy"] == []
    assert loaded["kernels"] >= 10  # the filters' batch entry points, each waiting for its first call
    assert loaded["compiled"] == []


def test_a_fixed_signature_kernel_compiles_that_signature_on_first_use_and_no_other():
    kernel = ukf._ukf_predict_batch
    assert isinstance(kernel, _jit._OnFirstCall)
    models = [linear_model([[1.0, 0.1], [0.0, 1.0]], [[0.0], [0.1]], [[1.0, 0.0]]),
              linear_model([[1.0, 0.2], [0.0, 0.9]], [[0.1], [0.1]], [[1.0, 1.0]])]
    x, P, u = np.zeros((4, 2)), np.tile(np.eye(2), (4, 1, 1)), np.ones((4, 1))
    for model in models:  # two models, two process functions: one compiled kernel serves both
        f = ukf.UnscentedKalmanFilter(model=model, Q=1e-3, R=1e-2)
        x_new, P_new = f.predict(x, P, u, 0.1)
        np.testing.assert_allclose(x_new, np.tile(model.params[7:9], (4, 1)), atol=1e-12)  # A 0 + B 1
    assert kernel.signatures == [kernel._signature.args]
    assert not kernel._can_compile
    assert any(isinstance(a, numba.types.FunctionType) for a in kernel.signatures[0])
    with pytest.raises(TypeError):  # arguments of other types are refused as numba.njit(signature) refuses them
        kernel(x.astype(np.float32), P, u, 0.1, models[0].f, models[0].params, np.eye(2), *f._weights, models[0].state_angles)


def test_a_fixed_signature_kernel_called_first_from_another_kernel():
    """The first call may come from compiled code: typing that call compiles the signature."""
    model = linear_model([[1.0, 0.1], [0.0, 1.0]], [[0.0], [0.1]], [[1.0, 0.0]])
    kernel = ekf._ekf_innovation_batch

    @numba.njit
    def caller(x, P, z, h, H, params, R, angles):
        return kernel(x, P, z, h, H, params, R, angles)

    x, P, z, R = np.zeros((3, 2)), np.tile(np.eye(2), (3, 1, 1)), np.ones((3, 1)), np.eye(1) * 0.1
    y, S = caller(x, P, z, model.h, model.H, model.params, R, model.meas_angles)
    expected = ekf.KalmanFilter(model=model, Q=0.0, R=0.1).innovation(x, P, z)
    assert np.array_equal(y, expected[0]) and np.array_equal(S, expected[1])
    assert len(kernel.signatures) == 1 and not kernel._can_compile


def test_the_cache_is_keyed_by_every_source_file(tmp_path):
    """A caller whose callee (in another file) changed is compiled anew, never loaded stale.

    numba's own cache checks a kernel against its own file only: ``robot.body_error`` would keep the old
    ``geometry.wrap_scalar`` compiled into it. Here a copy of the package is run three times on one cache:
    compiled, then loaded from the cache, then, with ``wrap_scalar`` changed, compiled again with the change.
    """
    shutil.copytree(PACKAGE, tmp_path / "src" / "biotrack", ignore=shutil.ignore_patterns("__pycache__"))
    code = ("import json, biotrack.robot as r\n"
            "value = r.body_error(0.0, 0.0, 4.0, 0.0, 0.0, 0.0)[2]\n"
            "print(json.dumps({'file': r.__file__, 'value': value, 'hits': sum(r.body_error.stats.cache_hits.values())}))")
    env = {**COMPILE, "PYTHONPATH": str(tmp_path / "src"), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    first, second = _child(code, **env), _child(code, **env)
    assert first["file"].startswith(str(tmp_path))
    assert first["value"] == pytest.approx(4.0 - 2 * np.pi) and first["hits"] == 0
    assert second["value"] == first["value"] and second["hits"] == 1

    geometry = tmp_path / "src" / "biotrack" / "geometry.py"
    text = geometry.read_text()
    line = "    return vmath.select(r <= -math.pi, r + TWO_PI, vmath.select(r > math.pi, r - TWO_PI, r))\n"
    assert text.count(line) == 1
    geometry.write_text(text.replace(line, "    return a  # no wrapping\n"))
    third = _child(code, **env)
    assert third["value"] == 4.0 and third["hits"] == 0
    assert len(list((tmp_path / "cache").glob("kernels-*"))) == 2  # one folder per state of the sources
    figures = tmp_path / "src" / "biotrack" / "report" / "figures.py"  # a file no kernel depends on (_jit.NOT_COMPILED)
    figures.write_text(figures.read_text() + "\n# changed\n")
    fourth = _child(code, **env)
    assert fourth == {**third, "hits": 1} and len(list((tmp_path / "cache").glob("kernels-*"))) == 2


def _module_level_imports(name, path):
    """The biotrack modules ``name`` (file ``path``) imports outside its functions and classes (what its
    kernels can see), with the packages they are in."""
    found = set()
    for target, names, _ in imports_of(name, path):
        found.add(target)
        found.update(f"{target}.{n}" for n in names)
    parents = {".".join(m.split(".")[:i]) for m in found for i in range(1, m.count(".") + 1)}
    return {m for m in found | parents if m.startswith("biotrack")}


def test_the_files_left_out_of_the_cache_key_are_none_that_compiled_code_depends_on():
    """``_jit.NOT_COMPILED`` (a change to them keeps the kernels): no module there defines a kernel, and none is
    imported at the top of a module that defines one, nor of any module those import at theirs."""
    import importlib
    import pkgutil

    from numba.core.dispatcher import Dispatcher
    from numba.core.extending import _Intrinsic

    files = {}
    for info in pkgutil.walk_packages(biotrack.__path__, "biotrack."):
        files[info.name] = Path(importlib.util.find_spec(info.name).origin)
    files["biotrack"] = PACKAGE / "__init__.py"

    def defines_kernels(name):
        module = importlib.import_module(name)
        return any((isinstance(v, Dispatcher) and v.py_func.__module__ == name) or (isinstance(v, _Intrinsic) and v._defn.__module__ == name)
                   for v in vars(module).values())

    kernels = {name for name in files if defines_kernels(name)}
    assert {"biotrack.sim.batch", "biotrack.estimation.ukf", "biotrack.geometry", "biotrack.data.replay"} <= kernels
    seen, todo = set(), list(kernels)
    while todo:
        name = todo.pop()
        if name not in seen and name in files:
            seen.add(name)
            todo.extend(_module_level_imports(name, files[name]))
    left_out = {name for name, path in files.items() if not _jit._compiled_from(path)}
    assert {"biotrack.cli", "biotrack.report.figures", "biotrack.ros.node"} <= left_out
    assert left_out.isdisjoint(seen), sorted(left_out & seen)


@pytest.mark.parametrize("first", ["call", "function"])
def test_a_kernel_called_from_python_and_passed_as_a_function_is_one_entry_of_the_cache(tmp_path, first):
    """Called from Python, or passed to a kernel as a first-class function (numba compiles the latter for the
    whole signature): whichever use comes first, the other finds the kernel cached, in another process."""
    uses = {"call": "h(np.zeros(3), np.zeros(0))", "function": "h.get_compile_result(MEASUREMENT_FN.signature)"}
    code = ("import json, sys, numpy as np\n"
            "from biotrack._jit import MEASUREMENT_FN\n"
            "from biotrack.estimation.models import pose_measurement as h\n"
            f"exec({uses!r}[sys.argv[1]])\n"
            "print(json.dumps(sum(h.stats.cache_misses.values())))")
    env = {**os.environ, **COMPILE, "NUMBA_CACHE_DIR": str(tmp_path)}

    def misses(use):
        out = subprocess.run([sys.executable, "-c", code, use], capture_output=True, text=True, check=True, env=env).stdout
        return json.loads(out.strip().splitlines()[-1])

    other = "function" if first == "call" else "call"
    assert misses(first) == 1 and misses(other) == 0


def test_the_folders_of_old_source_states_are_removed_in_time(tmp_path):
    """Beyond the ``KEEP_CACHES`` most recently used, folders unused for a day go; the current one stays and
    is marked as used; folders of other states used recently, and anything not a kernel folder, stay."""
    now = __import__("time").time()
    recent = [tmp_path / f"kernels-{i:016x}" for i in range(3)]
    old = [tmp_path / f"kernels-{i:016x}" for i in range(3, 8)]
    for age, folder in [(3600.0, f) for f in recent] + [(2 * 86400.0 + 60 * i, f) for i, f in enumerate(old)]:
        (folder / "biotrack").mkdir(parents=True)
        os.utime(folder, (now - age, now - age))
    for name in ("other", "kernels-of-another-tool"):
        (tmp_path / name).mkdir()
        os.utime(tmp_path / name, (now - 10 * 86400, now - 10 * 86400))
    current = _child("import json, biotrack.sim.simulation; from biotrack._jit import _SourceDigestLocator as L; print(json.dumps(str(L.root)))",
                     NUMBA_CACHE_DIR=str(tmp_path))
    left = sorted(p.name for p in tmp_path.iterdir())
    # the 3 recent and the newest old one make KEEP_CACHES = 4; the other 4 old ones went
    assert _jit.KEEP_CACHES == 4
    assert left == sorted([Path(current).name, "other", "kernels-of-another-tool"] + [f.name for f in recent] + [old[0].name])
    assert now - Path(current).stat().st_mtime < 600


def test_a_kernel_called_with_constants_compiles_once_for_their_type_not_per_value():
    from biotrack.sim import streaming

    @numba.njit
    def caller(acc):  # two module constants, as the compiled loop passes its slots
        return streaming._rms(acc, streaming._TRACK, 0) + streaming._rms(acc, streaming._EST, 0)

    assert caller(np.ones((streaming.SLOTS, 1))) == 2.0
    assert len(streaming._rms.signatures) == 1
    assert not any(isinstance(t, numba.types.Literal) for t in streaming._rms.signatures[0])


NOTICE = "biotrack: compiling kernels, "


def test_a_run_compiles_its_own_filters_and_plants_kernels_alone_and_says_so_once(tmp_path):
    """In an empty cache, a kinematic run without a filter, tails or faults compiles no UKF or EKF kernel,
    no covariance repair, no other plant, no fault injection and no heavy tails; it says once, on stderr,
    that it compiles (each of its several kernels is compiled in turn), and the same run again, on the
    filled cache, says nothing."""
    code = ("import json, biotrack\n"
            "from biotrack.estimation import _pose_kernels as pose, health\n"
            "from biotrack.control import compiled as laws\n"
            "from biotrack.plants import dynamic, limited\n"
            "from biotrack.sensors import faults\n"
            "from biotrack.noise import pcg64\n"
            "biotrack.simulate_metrics(biotrack.load_scenario('line-4', {'T': 0.1}), runs=2)\n"
            "kernels = {'ukf': pose.pose_ukf_predict, 'ekf': pose.pose_ekf_predict, 'kalman': pose.pose_kalman_update,\n"
            "           'repair': health.repair_covariance, 'limited': limited.step, 'dynamic': dynamic.step,\n"
            "           'faults': faults.inject, 'tails': pcg64.chisquare, 'law': laws.law}\n"
            "print(json.dumps({name: len(k.signatures) for name, k in kernels.items()}))")
    env = {**os.environ, **COMPILE, "NUMBA_CACHE_DIR": str(tmp_path)}
    cold = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert json.loads(cold.stdout.splitlines()[-1]) == {"ukf": 0, "ekf": 0, "kalman": 0, "repair": 0, "limited": 0, "dynamic": 0,
                                                        "faults": 0, "tails": 0, "law": 1}
    assert cold.stderr.count(NOTICE) == 1 and _jit.TYPICAL in cold.stderr, cold.stderr  # nothing compiled here before
    times = json.loads((tmp_path / _jit.COMPILE_TIMES).read_text())
    (record,) = times.values()
    assert len(record) == 1 and 0 < record[0] < 3600  # the run of compiles, under its first kernel

    warm = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert warm.stderr == ""


def test_a_compile_is_said_whenever_one_happens_with_the_time_it_took_here_before(tmp_path):
    """Not only in an empty cache: a process that compiles one kernel beside others cached says so, with
    the seconds its last compile took on this machine once there is a record; loading says nothing."""
    code = ("import logging, sys, numpy as np\n"
            "from biotrack import geometry\n"
            "if sys.argv[1:] == ['log']:\n"
            "    logging.getLogger('biotrack.compile').addHandler(logging.FileHandler('log.txt'))\n"
            "a, angles = np.zeros(3), np.array([False, False, True])\n"
            "geometry.residual(a, a, angles)\n"
            "geometry.add_wrapped(a, a, angles)\n")
    env = {**os.environ, **COMPILE, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    (tmp_path / "log.txt").write_text("")

    def run(*args):
        done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=True, env=env, cwd=tmp_path)
        return done.stderr, (tmp_path / "log.txt").read_text()

    stderr, _ = run()  # compiles both kernels: said once, on stderr where logging is not configured
    assert stderr.count(NOTICE) == 1 and _jit.TYPICAL in stderr, stderr
    assert run("log") == ("", "")
    (kernels,) = (tmp_path / "cache").glob("kernels-*")
    for cached in kernels.rglob("geometry.residual-*"):  # the cache holds add_wrapped; residual compiles again
        cached.unlink()
    (seconds,) = json.loads((tmp_path / "cache" / _jit.COMPILE_TIMES).read_text())["biotrack.geometry.residual"]
    stderr, log = run("log")  # to the handler a program gave the logger
    assert stderr == "" and log == f"{NOTICE}about {seconds:.0f} s on this machine (then cached)\n", log
    # a small job and a large one that begin with the same kernel: the range, not the last one's time
    record = tmp_path / "cache" / _jit.COMPILE_TIMES
    record.write_text(json.dumps({**json.loads(record.read_text()), "biotrack.geometry.residual": [60.0, 1.0]}))
    for cached in kernels.rglob("geometry.residual-*"):
        cached.unlink()
    (tmp_path / "log.txt").write_text("")
    stderr, log = run("log")
    assert log == f"{NOTICE}1-60 s on this machine (then cached)\n", log
    assert json.loads(record.read_text())["biotrack.geometry.residual"][:2] == [60.0, 1.0]  # and this run's after them


def _said_first_in_worker():
    return _jit.compile_notice._first_said()


def test_a_pool_says_once_for_all_its_processes():
    """The processes of ``run_in_processes`` and their parent share whether it was said: of three workers'
    first compiles, one says it, unless this process had already."""
    from biotrack.runtime import interrupts

    before = _jit.compile_notice.said.value
    said = []
    try:
        interrupts.run_in_processes(_said_first_in_worker, [()] * 3, 2, lambda i, future: said.append(future.result()))
        assert sorted(said) == [False, False, not before] and _jit.compile_notice.said.value
    finally:
        _jit.compile_notice.said.value = before
