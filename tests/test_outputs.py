"""Output paths are checked before the work starts, a user's files are not replaced without --force, and
every output is written whole or not at all (a file under a temporary name, a folder staged beside its
target)."""

import json
import os
import sys

import pytest
from click.testing import CliRunner

import biotrack.report
import biotrack.sim.simulation
import biotrack.studies.compare
import biotrack.studies.future_work
from biotrack.cli import main
from biotrack.runtime import outputs
from biotrack.runtime.outputs import MARKER, OutputError, check_file, check_folder, staged_folder, write_text


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if a simulation starts: the path must be refused before any work."""

    def work(*args, **kwargs):
        raise AssertionError("the work started before the output path was checked")

    monkeypatch.setattr(biotrack.sim.simulation, "simulate", work)
    monkeypatch.setattr(biotrack.sim.simulation, "simulate_metrics", work)
    monkeypatch.setattr(biotrack.studies.compare, "run_suite", work)
    monkeypatch.setattr(biotrack.studies.future_work, "future_work", work)
    monkeypatch.setattr(biotrack.report, "reproduce", work)


def _refused(args, option):
    out = CliRunner().invoke(main, args)
    assert out.exit_code == 2, out.output
    assert out.output.startswith(f"error: {option}: ") and "Traceback" not in out.output, out.output
    assert len(out.output.strip().splitlines()) == 1
    return out.output


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["run", "line-4", "--save", "{tmp}/missing/r.npz"], "--save"),
        (["future-work", "--runs", "2", "--out", "{tmp}/missing/f.md"], "--out"),
        (["compare", "--runs", "2", "--out", "{tmp}/missing/deeper/cmp"], "--out"),
        (["reproduce", "--runs", "2", "--out", "{tmp}/missing/deeper/report"], "--out"),
    ],
)
def test_a_missing_folder_is_refused_before_the_work(tmp_path, no_work, args, option):
    _refused([a.format(tmp=tmp_path) for a in args], option)


@pytest.mark.skipif(sys.platform == "win32" or os.geteuid() == 0, reason="root writes anywhere")
def test_an_unwritable_folder_is_refused_before_the_work(tmp_path, no_work):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert "not writable" in _refused(["run", "line-4", "--save", str(locked / "r.npz")], "--save")
        assert "not writable" in _refused(["reproduce", "--out", str(locked / "report")], "--out")
    finally:
        locked.chmod(0o700)


def test_an_existing_file_is_not_replaced_without_force(tmp_path, no_work):
    mine = tmp_path / "mine.npz"
    mine.write_text("my own data")
    assert "pass --force" in _refused(["run", "line-4", "--save", str(mine)], "--save")
    notes = tmp_path / "notes.md"
    notes.write_text("my notes")
    _refused(["future-work", "--out", str(notes)], "--out")
    assert mine.read_text() == "my own data" and notes.read_text() == "my notes"


def test_save_with_force_replaces_the_file_whole(tmp_path):
    path = tmp_path / "r.npz"
    path.write_text("old")
    out = CliRunner().invoke(main, ["run", "line-4", "--set", "T=0.5", "--save", str(path), "--force"])
    assert out.exit_code == 0, out.output
    assert biotrack.SimResult.load(path).steps == 50
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npz"]  # no temporary left


def test_a_folder_of_the_users_files_is_not_written_into_without_force(tmp_path, no_work):
    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "report.md").write_text("my report")
    assert "--force" in _refused(["reproduce", "--out", str(folder)], "--out")
    assert "--force" in _refused(["compare", "--out", str(folder)], "--out")
    assert (folder / "report.md").read_text() == "my report"


def test_a_file_where_a_folder_belongs_is_refused(tmp_path, no_work):
    (tmp_path / "f").write_text("x")
    for command in ("reproduce", "compare"):
        out = CliRunner().invoke(main, [command, "--out", str(tmp_path / "f")])
        assert out.exit_code == 2 and "'--out'" in out.output and "is a file" in out.output, out.output
    with pytest.raises(OutputError, match="is a file, not a folder"):
        check_folder(tmp_path / "f", "out", "report")


def test_checks_name_the_rule(tmp_path):
    with pytest.raises(OutputError, match="is a folder, not a file"):
        check_file(tmp_path, "--save")
    assert check_file(tmp_path / "new.npz", "--save") == tmp_path / "new.npz"
    (tmp_path / "empty").mkdir()
    assert check_folder(tmp_path / "empty", "--out", "report") == tmp_path / "empty"


def test_a_write_that_fails_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "out.md"
    path.write_text("old")
    with pytest.raises(RuntimeError):
        with outputs.atomic_file(path, "w") as fh:
            fh.write("half")
            raise RuntimeError("interrupted halfway")
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.md"]
    write_text(path, "new")
    assert path.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["out.md"]


def test_a_result_save_that_fails_leaves_the_old_file(tmp_path, monkeypatch):
    result = biotrack.simulate("line-4")
    path = tmp_path / "r.npz"
    result.save(path)
    before = path.read_bytes()
    import numpy as np

    def broken(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", broken)
    with pytest.raises(KeyboardInterrupt):
        result.save(path)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["r.npz"]


def _folder(path):
    return {p.relative_to(path).as_posix(): p.read_text() for p in path.rglob("*") if p.is_file()}


def test_a_staged_folder_replaces_the_previous_output_whole_or_not_at_all(tmp_path):
    out = tmp_path / "report"
    with staged_folder(out, "report") as stage:
        (stage / "report.md").write_text("first")
        (stage / "figures").mkdir()
        (stage / "figures" / "old.png").write_text("png")
    assert json.loads((out / MARKER).read_text())["files"] == ["figures/old.png", "report.md"]
    first = _folder(out)
    with pytest.raises(KeyboardInterrupt):  # interrupted while the new one is made: the old one stays whole
        with staged_folder(out, "report") as stage:
            (stage / "report.md").write_text("second, half")
            raise KeyboardInterrupt
    assert _folder(out) == first
    with staged_folder(out, "report") as stage:  # a previous report is replaced without force, stale files gone
        (stage / "report.md").write_text("second")
    assert _folder(out) == {"report.md": "second", MARKER: (out / MARKER).read_text()}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]  # nothing staged is left behind


def test_a_previous_report_with_a_users_file_added_needs_force(tmp_path):
    out = tmp_path / "report"
    with staged_folder(out, "report") as stage:
        (stage / "report.md").write_text("ours")
    (out / "notes.txt").write_text("the user's")
    with pytest.raises(OutputError):
        check_folder(out, "--out", "report")
    with staged_folder(out, "report", force=True) as stage:  # forced: only the report's files are replaced
        (stage / "report.md").write_text("new")
    assert (out / "notes.txt").read_text() == "the user's" and (out / "report.md").read_text() == "new"


def test_a_comparison_folder_is_replaced_by_the_next_comparison(tmp_path):
    from biotrack.studies.compare import load_suite, run_suite

    suite = load_suite("standard").subset(["line"], ["backstepping"], ["clean"], None)
    out = tmp_path / "cmp"
    first = run_suite(suite, runs=2, jobs=1).save(out, figures=False)
    assert {p.name for p in first} == {"summary.csv", "runs.csv", "table.md"}
    run_suite(suite, runs=3, jobs=1).save(out, figures=False)
    assert "3" in (out / "table.md").read_text()
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "runs.csv", "summary.csv", "table.md"])


@pytest.mark.parametrize("command", ["plot", "animate"])
def test_plot_and_animate_check_their_file_before_the_work(tmp_path, no_work, command):
    suffix = ".png" if command == "plot" else ".gif"
    _refused([command, "line-4", "--out", str(tmp_path / "missing" / f"x{suffix}")], "--out")
    mine = tmp_path / f"mine{suffix}"
    mine.write_text("my own file")
    assert "pass --force" in _refused([command, "line-4", "--out", str(mine)], "--out")
    text = tmp_path / "notes.txt"
    text.write_text("my notes")
    _refused([command, "line-4", "--out", str(text)], "--out")  # not a figure: refused by its kind, never replaced
    assert mine.read_text() == "my own file" and text.read_text() == "my notes"
    out = CliRunner().invoke(main, [command, "line-4", "--runs", "2", "--run", "2", "--out", str(tmp_path / f"y{suffix}")])
    assert out.exit_code == 2 and out.output.startswith("error: --run must be below the 2 run(s) of --runs"), out.output


@pytest.mark.parametrize(("args", "option"), [(["run", "line-4", "--plot", "{tmp}/x.jpg"], "--plot"),
                                              (["run", "line-4", "--animate", "{tmp}/x.png"], "--animate"),
                                              (["plot", "line-4", "--out", "{tmp}/x.gif"], "--out"),
                                              (["animate", "line-4", "--out", "{tmp}/x.svg"], "--out")])
def test_a_figure_of_a_kind_not_written_is_refused_before_the_work(tmp_path, no_work, args, option):
    _refused([a.format(tmp=tmp_path) for a in args], option)


def test_plot_with_force_replaces_the_file_whole(tmp_path):
    path = tmp_path / "x.png"
    path.write_text("old")
    out = CliRunner().invoke(main, ["plot", "line-4", "--set", "T=0.5", "--out", str(path), "--force"])
    assert out.exit_code == 0, out.output
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and sorted(p.name for p in tmp_path.iterdir()) == ["x.png"]


def test_a_figure_that_fails_as_it_is_written_leaves_nothing(tmp_path):
    import errno

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from biotrack.report.run_figures import save_figure

    fig = plt.figure()

    def full(target, **kwargs):
        with open(target, "wb") as fh:
            fh.write(b"half a figure")
        raise OSError(errno.ENOSPC, "No space left on device")

    fig.savefig = full
    path = tmp_path / "x.png"
    with pytest.raises(outputs.WriteError, match=r"could not write '.*x.png': No space left on device; nothing was written"):
        save_figure(fig, path)
    assert list(tmp_path.iterdir()) == []
    plt.close(fig)


# ---- real file systems: a read-only one and a full one, each a tmpfs in a mount namespace of its own ----


def _namespaces_work():
    import shutil
    import subprocess

    if shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "-m", "true"], capture_output=True, timeout=30).returncode == 0


NAMESPACES = sys.platform == "linux" and _namespaces_work()
needs_namespaces = pytest.mark.skipif(not NAMESPACES, reason="needs unshare -m (root or user namespaces) to mount a small file system")


def _on_small_filesystem(tmp_path, args, options):
    """Run ``biotrack ARGS`` (``{fs}`` in them: a fresh tmpfs mounted with ``options``) in a mount namespace of
    its own; returns (exit code, stderr, the files the tmpfs holds after the command)."""
    import subprocess

    fs = tmp_path / "fs"
    fs.mkdir()
    script = 'fs="$1"; shift; mount -t tmpfs -o "$OPTIONS" tmpfs "$fs" || exit 99; "$@"; rc=$?; echo; echo "FILES:$(ls -A "$fs" | tr "\\n" " ")"; exit $rc'
    command = ["unshare", "-m", "sh", "-c", script, "sh", str(fs), sys.executable, "-m", "biotrack", *[a.format(fs=fs) for a in args]]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=tmp_path, env={**os.environ, "OPTIONS": options})
    assert done.returncode != 99, done.stderr
    files = done.stdout.rpartition("FILES:")[2].split()
    return done.returncode, done.stderr, files


@needs_namespaces
@pytest.mark.parametrize("args", [["plot", "line-4", "--out", "{fs}/x.png"], ["animate", "line-4", "--out", "{fs}/x.gif"],
                                  ["run", "line-4", "--save", "{fs}/r.npz"], ["run", "line-4", "--plot", "{fs}/r.png"],
                                  ["compare", "--runs", "1", "--out", "{fs}/cmp"], ["reproduce", "--runs", "2", "--out", "{fs}/report"]])
def test_a_read_only_file_system_is_refused_before_the_work(tmp_path, args):
    code, err, files = _on_small_filesystem(tmp_path, args, "size=1m,ro")
    assert code == 2, err
    assert err.startswith("error: --") and "is not writable (Read-only file system)" in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1 and "compiling" not in err and files == []


@needs_namespaces
@pytest.mark.parametrize(("args", "name"), [(["plot", "line-4", "--out", "{fs}/x.png"], "x.png"),
                                            (["animate", "line-4", "--set", "T=1", "--out", "{fs}/x.gif"], "x.gif"),
                                            (["run", "line-4", "--save", "{fs}/r.npz"], "r.npz")])
def test_a_full_file_system_is_a_clear_error_and_leaves_nothing(tmp_path, args, name):
    code, err, files = _on_small_filesystem(tmp_path, args, "size=8k")
    assert code == 1, err
    assert f"error: could not write '{tmp_path}/fs/{name}': No space left on device; nothing was written" in err, err
    assert "Traceback" not in err and files == [], (err, files)
