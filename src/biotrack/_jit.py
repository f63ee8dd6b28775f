"""The compiler every formula of biotrack goes through, and the types of the model functions.

Each formula is written once, as a numba function over scalars or small arrays; the batch functions,
the objects, the online API and the tests all call that same compiled code, cached on disk between
processes (set ``NUMBA_DISABLE_JIT=1`` to run it as plain Python, e.g. under a debugger).

Model functions (a filter's f, h and their Jacobians) are passed to the kernels as first-class
functions of fixed signature, so one compiled, cached kernel serves every model, the user's included.
Nothing compiles at import: a kernel compiles (or loads from the cache) on its first call, so a process
pays only for the kernels it uses. The cache is kept per state of the package's sources, and starts from
the kernels built with the package for the CPU's x86-64 level where they are for these sources
(``PREBUILT``): a fresh install's first run loads them instead of compiling.
"""

import hashlib
import json
import logging
import math
import os
import pickle
import platform
import shutil
import sys
import tarfile
import threading
import time
from pathlib import Path

import llvmlite.binding
import numba
import numba.core.event
from numba import types
from numba.core import caching, ir, ir_utils, registry, typeinfer
from numba.core.compiler import CompilerBase, DefaultPassBuilder
from numba.core.compiler_lock import global_compiler_lock
from numba.core.compiler_machinery import FunctionPass, register_pass
from numba.core.registry import CPUDispatcher
from numba.core.untyped_passes import InlineInlinables
from numba.extending import intrinsic as _numba_intrinsic

from .runtime import interrupts

_PACKAGE = Path(__file__).resolve().parent


NOT_COMPILED = ("__main__.py", "cli.py", "report/", "ros/", "studies/", "analysis/consistency.py", "data/fetch.py", "data/figures.py",
                "data/identify.py", "data/simulated.py", "data/tune.py", "gym/__init__.py", "gym/env.py", "gym/render.py", "gym/sb3.py",
                "plants/mujoco.py")
"""The package's files (a name ending in / is a folder) that no compiled code depends on: they define no
kernel, and no module that defines one imports them at its top, nor any module those import at theirs
(a kernel sees its module's globals alone; ``tests/test_startup.py`` checks both). Left out of the
digest: a change to the command line, the report or the ROS nodes keeps every kernel compiled."""


def _compiled_from(path):
    name = path.relative_to(_PACKAGE).as_posix()
    return not any(name == x or (x.endswith("/") and name.startswith(x)) for x in NOT_COMPILED)


def _source_digest():
    """A digest of the package's source files that compiled code depends on (and of numba's version)."""
    h = hashlib.sha256(numba.__version__.encode())
    for path in sorted(p for p in _PACKAGE.rglob("*.py") if _compiled_from(p)):
        h.update(path.relative_to(_PACKAGE).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


DIGEST = _source_digest()
"""The state of the package's sources that this process's kernels are compiled from: its kernel cache's
folder is named by it."""


# ---- kernels built ahead of time ------------------------------------------------------------------------

PREBUILT = _PACKAGE / "_prebuilt"
"""Kernels compiled when the package was built (``tools/prebuild_kernels.py``): one archive of a kernel
cache per x86-64 level (``<level>.tar.xz``) and ``manifest.json`` naming the sources, numba, Python and
platform they were compiled for. Where all of them are this process's, its kernel cache starts from the
archive of the highest level the CPU has (``prebuilt_level``), and every kernel of the process, loaded or
compiled, is code for that level rather than for this very CPU: the same instructions on the CPUs each
level names (the numbers are the same to the bit: ``tests/test_prebuilt.py``). Elsewhere (another CPU
family, OS or numba, sources changed since the build, ``BIOTRACK_PREBUILT=0``, or ``NUMBA_CPU_NAME`` /
``NUMBA_CPU_FEATURES`` set) kernels compile for this CPU, as they always did."""

LEVELS = {
    "x86-64-v4": ("avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"),
    "x86-64-v3": ("avx", "avx2", "bmi", "bmi2", "f16c", "fma", "lzcnt", "movbe", "xsave"),
    "x86-64-v2": ("cx16", "sahf", "popcnt", "sse3", "sse4.1", "sse4.2", "ssse3"),
}
"""The x86-64 micro-architecture levels (psABI), each with the CPU features it adds to the one below."""


def cpu_levels(features):
    """The x86-64 levels a CPU with ``features`` (a name -> bool mapping, llvmlite's) runs, highest first."""
    have = {name for name, on in features.items() if on}
    ordered = list(LEVELS)
    return [level for i, level in enumerate(ordered) if all(set(LEVELS[below]) <= have for below in ordered[i:])]


def platform_tag():
    """What a prebuilt kernel's object code is for, besides the CPU: OS, machine, Python."""
    return f"{sys.platform}-{platform.machine().lower()}-cp{sys.version_info[0]}{sys.version_info[1]}"


def prebuilt_manifest():
    """``PREBUILT``'s manifest, or None where there is none or it cannot be read."""
    try:
        manifest = json.loads((PREBUILT / "manifest.json").read_text())
        return manifest if isinstance(manifest, dict) else None
    except (OSError, ValueError):
        return None


def prebuilt_level(manifest=None, features=None):
    """The level of the prebuilt kernels this process runs, or None: see ``PREBUILT`` for when."""
    manifest = prebuilt_manifest() if manifest is None else manifest
    if (os.environ.get("BIOTRACK_PREBUILT", "1") == "0" or os.environ.get("NUMBA_CPU_NAME") or os.environ.get("NUMBA_CPU_FEATURES") is not None
            or numba.config.DISABLE_JIT or not manifest or manifest.get("digest") != DIGEST or manifest.get("numba") != numba.__version__
            or manifest.get("platform") != platform_tag()):
        return None
    built = set(manifest.get("levels") or ())
    runs = cpu_levels(llvmlite.binding.get_host_cpu_features() if features is None else features)
    return next((level for level in runs if level in built and (PREBUILT / f"{level}.tar.xz").is_file()), None)


LEVEL = None if "_toplevel_target_context" in vars(registry.cpu_target) else prebuilt_level()
"""The x86-64 level this process's kernels are code for, or None: for this very CPU (also where numba had
compiled before biotrack was imported: its code generator was then made for this CPU)."""
if LEVEL is not None:
    numba.config.CPU_NAME, numba.config.CPU_FEATURES = LEVEL, ""


def _seed(root, level):
    """Start the kernel cache ``root`` of a source state from the prebuilt archive of ``level``: unpacked
    beside it, then moved in place whole (a process starting at the same time finds it either absent or
    complete); a cache folder that exists already is left as it is."""
    staged = root.with_name(f".{root.name}.{os.getpid()}.seed")
    try:
        with tarfile.open(PREBUILT / f"{level}.tar.xz") as archive:
            members = [m for m in archive.getmembers() if m.isfile() and not Path(m.name).is_absolute() and ".." not in Path(m.name).parts]
            archive.extractall(staged, members=members, **({"filter": "data"} if hasattr(tarfile, "data_filter") else {}))
        os.rename(staged, root)
    except (OSError, tarfile.TarError, EOFError):  # another process seeded it first, or the archive is unreadable: compile
        pass
    finally:
        shutil.rmtree(staged, ignore_errors=True)


KEEP_CACHES = 4
"""Folders of other states of the sources kept beside the current one, however old (the most recently used)."""
STALE_AFTER = 24 * 3600.0
"""Seconds unused after which a folder beyond those is removed."""


def _prune_caches(parent, current):
    """Mark ``current`` as used now and remove the kernel folders of old source states.

    Each change of the sources (a new version, or an edit while developing) starts a folder of its
    own; without this they would pile up. A folder is removed only when ``KEEP_CACHES`` more recently
    used ones exist beside the current one and it has not been used for ``STALE_AFTER`` seconds, so
    processes running other checkouts at the same time keep theirs.
    """
    try:
        if current.is_dir():
            os.utime(current)
        others = [p for p in parent.glob("kernels-" + "[0-9a-f]" * 16) if p != current and p.is_dir()]
        others.sort(key=lambda p: p.stat().st_mtime, reverse=True)
        now = time.time()
        for old in others[KEEP_CACHES:]:
            if now - old.stat().st_mtime > STALE_AFTER:
                shutil.rmtree(old, ignore_errors=True)
    except OSError:  # a folder we cannot read or change is left as it is
        pass


def _user_cache_dir():
    """Where this platform keeps a user's caches: %LOCALAPPDATA% on Windows, ~/Library/Caches on macOS,
    $XDG_CACHE_HOME or ~/.cache elsewhere."""
    if sys.platform == "win32":
        return Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")


class _SourceDigestLocator(caching.UserProvidedCacheLocator):
    """Keeps biotrack's compiled kernels in a folder named by the digest of all its sources.

    numba checks a cached kernel only against its own file, so a kernel would keep running stale code
    after a kernel it calls, in another file, changed; under this locator any change of the sources
    starts a fresh cache. The folder is under NUMBA_CACHE_DIR, or the platform's cache directory
    (``_user_cache_dir``); those of
    old source states are removed in time (``_prune_caches``).
    """

    parent = Path(os.environ.get("NUMBA_CACHE_DIR") or _user_cache_dir() / "biotrack")
    root = parent / f"kernels-{DIGEST}"
    _pruned = False

    def ensure_cache_path(self):
        cls = type(self)
        if not cls._pruned:  # once a process, before the first kernel's folder is made
            cls._pruned = True
            _prune_caches(cls.parent, cls.root)
            if LEVEL is not None and not cls.root.exists():
                cls.parent.mkdir(parents=True, exist_ok=True)
                _seed(cls.root, LEVEL)
        super().ensure_cache_path()

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(self.root / self.get_suitable_cache_subpath(py_file))

    @classmethod
    def get_suitable_cache_subpath(cls, py_file):
        """The file's folder inside the package (numba's default names it by a hash of its absolute path,
        which would tie a cache to where the package is installed)."""
        folder = Path(py_file).resolve().parent.relative_to(_PACKAGE)
        return "_".join(("biotrack", *folder.parts))

    def get_source_stamp(self):
        """The sources' state (numba's default, the file's time and size, differs between installs of the
        same sources; the folder is the sources' state already)."""
        return DIGEST

    @classmethod
    def from_function(cls, py_func, py_file):
        if not Path(py_file).resolve().is_relative_to(_PACKAGE):
            return None
        # skip UserProvidedCacheLocator's own test of numba's CACHE_DIR setting
        return super(caching.UserProvidedCacheLocator, cls).from_function(py_func, py_file)


caching.CacheImpl._locator_classes.insert(0, _SourceDigestLocator)


# ---- saying so when kernels compile -----------------------------------------------------------------

compile_log = logging.getLogger("biotrack.compile")
"""Says, once a process, that biotrack is compiling kernels and about how long it takes on this machine,
as a compile starts (a WARNING: where logging is not configured it shows on stderr); each further compile of
the process at INFO. Whatever the entry point (a command, ``simulate``, ``Tracker``, the Gym environment, a
ROS node, a sweep's worker), every compile goes through here."""

COMPILE_TIMES = "compile-times.json"
"""The file, beside the kernel folders, of how long compiling took on this machine: for the kernel that
began each run of compiles, the wall seconds of the last ``KEPT_TIMES`` such runs, which the next compile
beginning with that kernel, after any change of the sources, expects (a small job and a large one may
begin with the same kernel: the notice then gives their range)."""
KEPT_TIMES = 5

TYPICAL = "typically 20-70 s on 2 cores"
"""What compiling is said to take where this machine has no record yet (one simulation compiles 15-30 s of
CPU without a filter, 35-70 s with one, on the project's 2-core machine)."""

RUN_GAP = 60.0
"""Seconds without a compile after which the next compile begins a new run of compiles (what one command or
call compiles: its first kernels, the ones that follow as its work reaches them)."""


class _Flag:
    """``multiprocessing.Value("b")``'s interface for one process."""

    def __init__(self):
        self.value = False
        self._lock = threading.Lock()

    def get_lock(self):
        return self._lock


def _kernel_name(dispatcher):
    """The function's module and name, and its variant's constants (the batch loop's) where it has them."""
    fn = dispatcher.py_func
    name = f"{fn.__module__}.{fn.__qualname__}"
    cells = [c.cell_contents for c in fn.__closure__ or ()]
    if cells and all(isinstance(c, int | bool | str) for c in cells):
        name += repr(tuple(cells))
    return name


class _CompileNotice(numba.core.event.Listener):
    """Hears numba start and end each compile (never a load from the cache) and, for biotrack's kernels:
    says so (``compile_log``), lets Ctrl-C end the process within a second while one runs
    (``interrupts.ExitOnInterrupt``), and records how long the run of compiles took (``COMPILE_TIMES``).
    A compile of a kernel inside another's counts as the outer one's."""

    def __init__(self):
        self.depth = 0
        self.started = self.ended = -math.inf
        self.first = None  # the kernel that began the current run of compiles
        self.recorded = False  # whether the current run of compiles has its entry in COMPILE_TIMES
        self.run_seconds = 0.0
        self.seconds = 0.0
        """Wall seconds this process has spent compiling biotrack's kernels."""
        self.said = _Flag()
        """Whether it was said: this process's own, or one its pool shares (``share_compile_notice``)."""
        self.interrupt = interrupts.ExitOnInterrupt("while compiling kernels")

    @staticmethod
    def _ours(event):
        return event.data["dispatcher"].py_func.__module__.startswith("biotrack.")

    def on_start(self, event):
        if not self._ours(event):
            return
        self.depth += 1
        if self.depth > 1:
            return
        self.interrupt.start()
        if RECORD:
            _record_compile(event.data)
        kernel = _kernel_name(event.data["dispatcher"])
        self.started = time.perf_counter()
        if self.started - self.ended > RUN_GAP:
            self.first, self.run_seconds, self.recorded = kernel, 0.0, False
        self._say(kernel)

    def on_end(self, event):
        if not self._ours(event):
            return
        self.depth -= 1
        if self.depth > 0:
            return
        self.interrupt.stop()
        self.ended = time.perf_counter()
        self.seconds += self.ended - self.started
        self.run_seconds += self.ended - self.started
        if event._exc_details is None:  # (numba's Event.is_failed says the opposite of what happened)
            _record_compiles(self.first, self.run_seconds, self.recorded)
            self.recorded = True

    def _first_said(self):
        """True once: for the first compile of this process, or of the processes sharing ``said``."""
        with self.said.get_lock():
            first, self.said.value = not self.said.value, True
            return first

    def _say(self, kernel):
        if not self._first_said():
            compile_log.info("biotrack: compiling %s", kernel, extra={"kernel": kernel})
            return
        seen = _seconds_of(_compile_times().get(kernel))
        if not seen:
            about, expected = TYPICAL, None
        elif max(seen) <= 1.5 * min(seen) + 1.0:
            about, expected = f"about {max(seen):.0f} s on this machine", max(seen)
        else:
            about, expected = f"{min(seen):.0f}-{max(seen):.0f} s on this machine", max(seen)
        compile_log.warning("biotrack: compiling kernels, %s (then cached)", about,
                            extra={"kernel": kernel, "expected_seconds": expected})


def _seconds_of(record):
    """The seconds a ``COMPILE_TIMES`` entry holds (a list; a number in older files), the valid ones."""
    values = record if isinstance(record, list) else [record]
    return [float(v) for v in values if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0]


def _compile_times():
    try:
        times = json.loads((_SourceDigestLocator.parent / COMPILE_TIMES).read_text())
        return times if isinstance(times, dict) else {}
    except (OSError, ValueError):
        return {}


def _record_compiles(first, seconds, again):
    """Record in ``COMPILE_TIMES`` the run of compiles begun by ``first`` so far, ``seconds`` long: a new
    entry, or with ``again`` (the run recorded before) its last one updated (written whole: another
    process may be reading it)."""
    path = _SourceDigestLocator.parent / COMPILE_TIMES
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        times = _compile_times()
        kept = _seconds_of(times.get(first))
        times[first] = [*(kept[:-1] if again and kept else kept), round(seconds, 1)][-KEPT_TIMES:]
        staged = path.with_name(f"{path.name}.{os.getpid()}")
        staged.write_text(json.dumps(times, indent=0, sort_keys=True))
        os.replace(staged, path)
    except OSError:  # a cache folder we cannot write: the next compile says what is typical
        pass


RECORD = os.environ.get("BIOTRACK_RECORD_COMPILES")
"""A file to which each compile that Python asked for (not one inside another kernel's) is added, as the
way to make the kernel and its signature again in another process (``tools/prebuild_kernels.py``)."""


def made_by(kernel, factory, *args):
    """Mark ``kernel`` as what ``factory(*args)`` returns (a kernel made in a function, not at a module's top),
    for ``RECORD``; returns it."""
    kernel.biotrack_made_by = (factory.__module__, factory.__qualname__, args)
    return kernel


def _record_compile(data):
    """Add to ``RECORD`` how to make this compile again: the kernel (a module's name for it, or the call that
    made it) and the signature."""
    dispatcher = data["dispatcher"]
    recipe = getattr(dispatcher, "biotrack_made_by", None)
    if recipe is None:
        module = sys.modules[dispatcher.py_func.__module__]
        name = next((k for k, v in vars(module).items() if v is dispatcher), None)
        if name is None:
            raise RuntimeError(f"{_kernel_name(dispatcher)}: a kernel compiled from Python that neither its module names nor made_by marks")
        recipe = (module.__name__, name, None)
    line = pickle.dumps((recipe, tuple(data["args"]), data["return_type"])).hex() + "\n"
    with open(RECORD, "a") as f:  # one write of a line: processes compiling at once each add theirs whole
        f.write(line)


compile_notice = _CompileNotice()
numba.core.event.register("numba:compile", compile_notice)


def share_compile_notice(flag):
    """Say that kernels compile once across processes: ``flag``, a ``multiprocessing.Value("b")`` that the
    processes of a pool and their parent share (``interrupts.run_in_processes``), set by the first to compile.
    Returns the flag in use before."""
    previous, compile_notice.said = compile_notice.said, flag
    return previous


class _OneTypePerConstant(CPUDispatcher):
    """A dispatcher that compiles a call with a constant argument (a slot index, a kind passed as a module
    constant) for the constant's type, not for its value: numba would compile a specialisation for each
    constant value a caller passes (``streaming._rms`` six times, once per slot). The code is the same:
    where the function is inlined into its caller, LLVM still folds the constant."""

    def get_call_template(self, args, kws):
        return super().get_call_template(tuple(types.unliteral(a) for a in args), {k: types.unliteral(t) for k, t in kws.items()})

    def get_compile_result(self, sig):
        """The kernel for ``sig``'s arguments as a call from Python compiles (or loads) it, then checked
        against ``sig``'s return type. (numba compiles a kernel passed as a first-class function for the
        whole signature, an entry of the disk cache apart from the call's: which of the two a process
        compiled would depend on which use came first, and a kernel cached for one would compile for the
        other.)"""
        if tuple(sig.args) not in self.overloads and self._can_compile:
            self.compile(tuple(sig.args))
        return super().get_compile_result(sig)


def _compiler(**options):
    """``numba.njit(cache=True, **options)`` with ``_OneTypePerConstant`` as its dispatcher."""

    def decorate(fn):
        if numba.config.DISABLE_JIT:
            return fn
        dispatcher = _OneTypePerConstant(fn, targetoptions={"nopython": True, **options})
        dispatcher.enable_caching()
        return dispatcher

    return decorate


jit = _compiler(error_model="numpy")
"""Compile a kernel (no Python objects inside, cached on disk between processes).

Arithmetic follows IEEE 754 as numpy's does (x / 0 is inf or nan, not ZeroDivisionError): kernels
then have no hidden exception paths, which lets numba drop the reference counting of the arrays
passed into a per-step kernel (atomic operations that would otherwise dominate a compiled step).
"""

jit_inline = _compiler(error_model="numpy", forceinline=True)
"""``jit`` for the per-step kernels of the compiled loop: inlined into each caller, so that a step of
the loop is one function that LLVM optimises whole (no calls, tuples kept in registers, common terms
computed once, a loop over lanes vectorised).

The inlining is LLVM's (the function is marked ``alwaysinline``), not numba's: the kernel compiles
once per signature and each caller links it. (numba's own ``inline="always"`` compiles the callee
anew at every call site, which made the compiled loop take minutes to compile.)
"""


vec = types.float64[::1]
mat = types.float64[:, ::1]
mats = types.float64[:, :, ::1]
mask = types.boolean[::1]

PROCESS_FN = types.FunctionType(vec(vec, vec, types.float64, vec))
"""f(x, u, dt, params) -> x_next, or a Jacobian with ``PROCESS_JACOBIAN_FN``."""
PROCESS_JACOBIAN_FN = types.FunctionType(mat(vec, vec, types.float64, vec))
MEASUREMENT_FN = types.FunctionType(vec(vec, vec))
"""h(x, params) -> z, or its Jacobian with ``MEASUREMENT_JACOBIAN_FN``."""
MEASUREMENT_JACOBIAN_FN = types.FunctionType(mat(vec, vec))


class _OnFirstCall(CPUDispatcher):
    """A dispatcher of one fixed signature, compiled (or loaded from the cache) on its first use.

    ``numba.njit(signature)`` compiles at import, so every process would pay for every entry point
    of the package, used or not. This one waits for its first call, from Python or from another
    kernel, then compiles exactly that signature and stops compiling, which leaves it as
    ``numba.njit(signature)`` would have: model functions passed in are converted to the signature's
    first-class function types (one cached kernel for every model) instead of each compiling a
    specialisation of its own that the cache cannot keep.
    """

    _signature = None

    def _compile_signature(self):
        with global_compiler_lock:  # two threads' first calls: one compiles, the other then finds it done
            if self._can_compile:
                with typeinfer.register_dispatcher(self):
                    self.compile(self._signature)
                self.disable_compile()

    def _compile_for_args(self, *args, **kws):  # a call from Python that matched nothing compiled
        if not self._can_compile:
            return super()._compile_for_args(*args, **kws)
        self._compile_signature()
        return self  # numba calls it again with the arguments, now against the signature

    def get_call_template(self, args, kws):  # a call from another kernel, being typed
        self._compile_signature()
        return super().get_call_template(args, kws)

    def get_compile_result(self, sig):  # passed to a kernel as a first-class function
        self._compile_signature()
        return super().get_compile_result(sig)

    def _reduce_states(self):
        return dict(super()._reduce_states(), signature=self._signature)

    @classmethod
    def _rebuild(cls, uuid, py_func, locals, targetoptions, can_compile, sigs, signature):
        self = super()._rebuild(uuid, py_func, locals, targetoptions, can_compile, sigs)
        self._signature = signature
        return self


def kernel(signature):
    """Compile with a fixed signature (needed where model functions are arguments), cached, on first use."""

    def decorate(fn):
        if numba.config.DISABLE_JIT:
            return fn
        dispatcher = _OnFirstCall(fn, targetoptions={"nopython": True, "error_model": "numpy"})
        dispatcher.enable_caching()
        dispatcher._signature = signature
        return dispatcher

    return decorate


jit_piece = numba.njit(error_model="numpy", inline="always")
"""``jit`` for a piece of code with few callers, each compiled once (a half of a loop's step, the block of
the batch loop, the filter's step taken out of line): numba inlines its code into each caller, so it is
not also compiled, optimised and linked on its own (LLVM optimises every function a kernel links once
more inside it, so each level of functions compiled on their own costs the whole of what is below it)."""


@register_pass(mutates_CFG=False, analysis_only=False)
class _FoldConstantItems(FunctionPass):
    """Replace an item taken at a constant index from a tuple of constants by the constant itself, so that
    numba's dead-branch pruning (which follows a value back to a constant, never through a tuple) can
    take out the branches on it: a kernel's variant built from constants (``sim.batch._kernel``) then
    compiles its own branches alone."""

    _name = "biotrack_fold_constant_items"

    def __init__(self):
        FunctionPass.__init__(self)

    def run_pass(self, state):
        func_ir, folded = state.func_ir, False
        for block in func_ir.blocks.values():
            for stmt in block.body:
                expr = stmt.value if isinstance(stmt, ir.Assign) else None
                if not (isinstance(expr, ir.Expr) and expr.op in ("static_getitem", "getitem")):
                    continue
                index = expr.index if expr.op == "static_getitem" else ir_utils.guard(ir_utils.find_const, func_ir, expr.index)
                items = ir_utils.guard(ir_utils.get_definition, func_ir, expr.value)
                if not (isinstance(index, int) and isinstance(items, ir.Expr) and items.op == "build_tuple" and 0 <= index < len(items.items)):
                    continue
                try:
                    value = ir_utils.find_const(func_ir, items.items[index])
                except ir_utils.GuardException:
                    continue
                stmt.value = ir.Const(value, expr.loc)
                folded = True
        if folded:
            func_ir._definitions = ir_utils.build_definitions(func_ir.blocks)
        return folded


class _VariantCompiler(CompilerBase):
    """numba's pipeline with ``_FoldConstantItems`` after it inlines the pieces (before it prunes again)."""

    def define_pipelines(self):
        pm = DefaultPassBuilder.define_nopython_pipeline(self.state)
        pm.add_pass_after(_FoldConstantItems, InlineInlinables)
        pm.finalize()
        return [pm]


jit_variant = numba.njit(cache=True, error_model="numpy", nogil=True, pipeline_class=_VariantCompiler)
"""``jit`` for a kernel of one variant given as a tuple of constants (the batch loop): what its inlined
pieces (``jit_piece``) do on another variant is not compiled at all."""


def intrinsic(python):
    """numba's ``intrinsic`` (the function's LLVM code written by hand) in compiled kernels; ``python``, a
    function of the same meaning, where the kernels run as plain Python (``NUMBA_DISABLE_JIT=1``)."""

    def decorate(fn):
        return python if numba.config.DISABLE_JIT else _numba_intrinsic(fn)

    return decorate


# ---- for the batch loop's kernel: code generation numba leaves to its defaults ----------------------


@intrinsic(python=lambda: None)
def prefer_wide_vectors(typingctx):
    """Let LLVM vectorise the calling function with 512-bit registers where the CPU has them.

    LLVM's default on CPUs with AVX-512 is 256-bit vectors (the "prefer-256-bit" tuning): the batch
    loop, which is arithmetic on 16 lanes of doubles and nothing else, runs about 1.2x faster with 8
    lanes a register. The function attribute is clang's ``-mprefer-vector-width=512``, for this one
    function (numba's ``NUMBA_CPU_FEATURES`` would change it for every kernel of the process); on a CPU
    without AVX-512 it changes nothing."""

    def codegen(context, builder, signature, args):
        set.add(builder.function.attributes, '"prefer-vector-width"="512"')  # a string attribute: llvmlite lists only keywords
        return context.get_dummy_value()

    return types.none(), codegen


@intrinsic(python=lambda a: a)
def borrowed(typingctx, a):
    """A view of the array a that numba does not reference-count (its owner pointer is null).

    numba counts references to an array each time it is bound to a new name, as when a piece of code
    that takes it is inlined (``jit_piece``): an atomic increment and decrement, for each array the
    batch loop passes into its pieces, some twenty a step of a block (about 5% of the loop's time). A
    borrowed view is valid while its owner lives: the caller holds the owner until the last use of the
    view (``keep_alive``)."""
    if not isinstance(a, types.Array):
        return None

    def codegen(context, builder, signature, args):
        view = context.make_array(a)(context, builder, value=args[0])
        view.meminfo = context.get_constant_null(types.MemInfoPointer(a.dtype))
        return view._getvalue()

    return a(a), codegen


@intrinsic(python=lambda owners: None)
def keep_alive(typingctx, owners):
    """A use of ``owners`` that does nothing: called after the last use of their ``borrowed`` views, it
    keeps numba from releasing them sooner."""

    def codegen(context, builder, signature, args):
        return context.get_dummy_value()

    return types.none(owners), codegen
