import importlib
import os

import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("ci", deadline=None, max_examples=60)
settings.load_profile("ci")


@pytest.fixture(autouse=True)
def _ctrl_c_as_found(request):
    """Every test leaves SIGINT as it found it: a test that left it ignored (a command run as the process
    ignores it as its last act) would pass the ignored signal on to every process the later tests start."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.getsignal(signal.SIGINT)
    yield
    if signal.getsignal(signal.SIGINT) is not before:
        signal.signal(signal.SIGINT, before)
        pytest.fail(f"{request.node.nodeid} left SIGINT changed", pytrace=False)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def require(module, extra=None):
    """Import an optional part of the test extra, or skip the tests that need it; under CI (``CI`` set),
    where every extra is installed, a missing one fails instead. Called at a module's top level, it
    skips the whole module."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        message = f"{module} is not installed ({exc})" + (f": pip install 'biotrack[{extra}]'" if extra else "")
        if os.environ.get("CI"):
            pytest.fail(f"under CI every extra must be installed: {message}", pytrace=False)
        pytest.skip(message, allow_module_level=True)


@pytest.fixture(name="require", scope="session")
def require_fixture():
    """``require(module)`` as a fixture, for the tests that take it as an argument."""
    return require


def user_pose_model():
    """The thesis's model given as a user would: own Python functions, so the general kernels run."""
    from biotrack.estimation import StateSpaceModel
    from biotrack.estimation.models import pose_measurement_jacobian
    from biotrack.geometry import POSE_ANGLES
    from biotrack.robot import unicycle_jacobian, unicycle_model

    def f(x, u, dt, params):
        return unicycle_model(x, u, dt, params)

    def h(x, params):
        return x.copy()

    return StateSpaceModel(f=f, h=h, F=unicycle_jacobian, H=pose_measurement_jacobian, n=3, m=3, nu=2,
                           state_angles=POSE_ANGLES, meas_angles=POSE_ANGLES)


COMPILE = {"BIOTRACK_PREBUILT": "0"}
"""The environment of a process that compiles its kernels: the kernels built with the package
(``biotrack._jit.PREBUILT``) left out, so an empty ``NUMBA_CACHE_DIR`` stays empty until it compiles."""


def cpu_seconds(pid):
    """CPU seconds used so far by process ``pid``, its threads and its descendants (those still running and
    those it has waited for): a measure of work that a loaded machine does not stretch, as it does wall time."""
    import pathlib

    def stat(p):
        fields = p.read_text().rsplit(")", 1)[1].split()  # after the command's name, which may hold spaces
        return int(fields[1]), sum(map(int, fields[11:15]))  # ppid; utime, stime, cutime, cstime (ticks)

    stats = {}
    for p in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            stats[int(p.parent.name)] = stat(p)
        except (OSError, ValueError, IndexError):  # ended meanwhile
            pass
    tree, frontier = {pid}, [pid]
    while frontier:
        parent = frontier.pop()
        children = [child for child, (ppid, _) in stats.items() if ppid == parent]
        tree.update(children)
        frontier += children
    return sum(stats[p][1] for p in tree if p in stats) / os.sysconf("SC_CLK_TCK")


def wait_for_exit(proc, timeout):
    """Wait for the ``subprocess.Popen`` ``proc`` to end (at most ``timeout`` seconds: a hang fails, the
    process killed); returns the CPU seconds it used in all, its descendants included (``os.wait4``), and
    sets ``proc.returncode``. Its output must go to files or be read meanwhile: a full pipe would block it."""
    import subprocess
    import time

    deadline = time.monotonic() + timeout
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            proc.returncode = os.waitstatus_to_exitcode(status)
            return usage.ru_utime + usage.ru_stime
        if time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            raise subprocess.TimeoutExpired(proc.args, timeout)
        time.sleep(0.01)


def wait_until_working(proc, cpu, started=lambda: True, timeout=600):
    """Wait until ``proc`` and its descendants have done ``cpu`` seconds of CPU and ``started()`` holds: a
    point in its work that load does not move, as it moves a fixed sleep's (under load a command may still
    be importing after seconds of wall). Returns False if it ended first."""
    import time

    deadline = time.monotonic() + timeout
    while not (cpu_seconds(proc.pid) >= cpu and started()):
        if proc.poll() is not None:
            return False
        assert time.monotonic() < deadline, f"{proc.args} did not reach {cpu} s of CPU in {timeout} s"
        time.sleep(0.05)
    return True


def imports_of(name, path, inside_functions=False):
    """What module ``name`` (file ``path``) imports, as (module, names, line): ``import a.b`` gives ("a.b",
    (), line), ``from .x import y, z`` gives (x's full name, ("y", "z"), line). By default what runs as it is imported
    (the module's statements, blocks such as ``if`` and ``try`` included, not its functions' and classes'
    bodies: what a kernel can see); with ``inside_functions``, every import in the file."""
    import ast

    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text())
    if inside_functions:
        nodes = ast.walk(tree)
    else:
        nodes = (node for top in tree.body if not isinstance(top, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)
                 for node in ast.walk(top))
    for node in nodes:
        if isinstance(node, ast.Import):
            yield from ((a.name, (), node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package
            for _ in range(node.level - 1):
                base = base.rpartition(".")[0]
            yield ".".join(filter(None, [base if node.level else "", node.module or ""])), tuple(a.name for a in node.names), node.lineno
