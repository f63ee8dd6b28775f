"""The kernels built with the package (``biotrack._jit.PREBUILT``): they are for the sources as they are,
every level holds the same kernels, a fresh install's first run loads them and compiles nothing, and they
give the numbers of kernels compiled for this very CPU, to the bit."""

import json
import os
import pickle
import subprocess
import sys
import tarfile
from pathlib import Path

import numba
import pytest

from biotrack import _jit
from conftest import COMPILE

ROOT = Path(__file__).resolve().parents[1]
AVX2 = {name: True for name in _jit.LEVELS["x86-64-v3"] + _jit.LEVELS["x86-64-v2"]}
AVX512 = {**AVX2, **{name: True for name in _jit.LEVELS["x86-64-v4"]}}


def test_the_shipped_kernels_are_for_these_sources():
    """Fails after any change of the sources until ``python tools/prebuild_kernels.py`` is run again (the
    first run of a fresh install would compile for a minute)."""
    manifest = _jit.prebuilt_manifest()
    assert manifest is not None, f"no {_jit.PREBUILT / 'manifest.json'}: run python tools/prebuild_kernels.py"
    assert (manifest["digest"], manifest["numba"]) == (_jit.DIGEST, numba.__version__), "stale: run python tools/prebuild_kernels.py"
    assert manifest["platform"] == _jit.platform_tag()
    assert sorted(manifest["levels"]) == ["x86-64-v3", "x86-64-v4"]
    assert subprocess.run([sys.executable, str(ROOT / "tools" / "prebuild_kernels.py"), "--check"], capture_output=True).returncode == 0


def _index(level):
    """{index file: the keys' x86-64 level names} of one level's archive."""
    with tarfile.open(_jit.PREBUILT / f"{level}.tar.xz") as archive:
        indexes = {}
        for member in archive.getmembers():
            if member.name.endswith(".nbi"):
                data = archive.extractfile(member)
                assert pickle.load(data) == numba.__version__
                stamp, overloads = pickle.loads(data.read())
                assert stamp == _jit.DIGEST
                indexes[member.name] = {key[1][1] for key in overloads}  # (signature, magic tuple (triple, cpu, features), code)
        return indexes


def test_every_level_holds_the_same_kernels_each_compiled_for_its_level():
    """The AVX-512 level is compiled from the record of what the workloads compiled for the other (on a machine
    that need not run it): the same kernels, each for its own level."""
    v3, v4 = _index("x86-64-v3"), _index("x86-64-v4")
    assert len(v3) > 50 and v3.keys() == v4.keys()
    assert set().union(*v3.values()) == {"x86-64-v3"} and set().union(*v4.values()) == {"x86-64-v4"}


def test_the_level_is_the_highest_the_cpu_runs_that_was_built():
    assert _jit.cpu_levels(AVX512) == ["x86-64-v4", "x86-64-v3", "x86-64-v2"]
    assert _jit.cpu_levels(AVX2) == ["x86-64-v3", "x86-64-v2"]
    assert _jit.cpu_levels({**AVX512, "avx2": False}) == ["x86-64-v2"]  # a level needs every level below it
    assert _jit.cpu_levels({}) == []
    manifest = {"digest": _jit.DIGEST, "numba": numba.__version__, "platform": _jit.platform_tag(), "levels": ["x86-64-v4", "x86-64-v3"]}
    assert _jit.prebuilt_level(manifest, AVX512) == "x86-64-v4"
    assert _jit.prebuilt_level(manifest, AVX2) == "x86-64-v3"
    assert _jit.prebuilt_level({**manifest, "levels": ["x86-64-v3"]}, AVX512) == "x86-64-v3"
    assert _jit.prebuilt_level(manifest, {name: True for name in _jit.LEVELS["x86-64-v2"]}) is None


@pytest.mark.parametrize("change", [{"digest": "0" * 16}, {"numba": "0.1"}, {"platform": "win32-amd64-cp311"}, {"levels": []}])
def test_kernels_built_for_other_sources_numba_or_platform_are_not_used(change):
    manifest = {"digest": _jit.DIGEST, "numba": numba.__version__, "platform": _jit.platform_tag(), "levels": ["x86-64-v4", "x86-64-v3"]}
    assert _jit.prebuilt_level({**manifest, **change}, AVX2) is None


@pytest.mark.parametrize("env", [COMPILE, {"NUMBA_CPU_NAME": "haswell"}, {"NUMBA_CPU_FEATURES": "+avx2"}])
def test_asking_to_compile_or_for_a_cpu_of_ones_own_leaves_them_out(monkeypatch, env):
    manifest = {"digest": _jit.DIGEST, "numba": numba.__version__, "platform": _jit.platform_tag(), "levels": ["x86-64-v4", "x86-64-v3"]}
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    assert _jit.prebuilt_level(manifest, AVX2) is None


def _run(tmp_path, cache, *args, **env):
    """``biotrack`` ARGS in a fresh process on the kernel cache ``cache``: (stdout, stderr, what it compiled)."""
    record = tmp_path / f"compiled-{cache}"
    done = subprocess.run([sys.executable, "-m", "biotrack", *args], capture_output=True, text=True, cwd=tmp_path, check=True,
                          env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / cache), "BIOTRACK_RECORD_COMPILES": str(record), **env})
    return done.stdout, done.stderr, record.read_text().split() if record.exists() else []


def test_a_fresh_install_runs_the_thesis_experiment_on_the_prebuilt_kernels_as_on_kernels_compiled_here(tmp_path):
    """The README's first run on an empty kernel cache compiles nothing and says nothing of compiling; the same
    run compiling every kernel for this very CPU gives the same numbers, to the bit."""
    args = ("run", "line-noise", "--runs", "2", "--set", "T=3", "--json")
    out, err, compiled = _run(tmp_path, "fresh", *args)
    assert compiled == [] and "compiling" not in err, err
    assert (tmp_path / "fresh" / f"kernels-{_jit.DIGEST}").is_dir()
    native, err, compiled = _run(tmp_path, "native", *args, **COMPILE)
    assert compiled and "compiling" in err
    assert json.loads(out) == json.loads(native) and out == native


def test_a_cache_folder_that_exists_is_left_as_it_is(tmp_path):
    """Seeding is for an empty cache: kernels this machine compiled itself are never replaced."""
    root = tmp_path / f"kernels-{_jit.DIGEST}"
    root.mkdir()
    (root / "mine").write_text("kept")
    _jit._seed(root, "x86-64-v3")
    assert [p.name for p in root.iterdir()] == ["mine"] and list(tmp_path.iterdir()) == [root]
    fresh = tmp_path / "fresh" / root.name
    fresh.parent.mkdir()
    _jit._seed(fresh, "x86-64-v3")
    assert len(list(fresh.rglob("*.nbi"))) == len(_index("x86-64-v3")) and list(fresh.parent.iterdir()) == [fresh]
