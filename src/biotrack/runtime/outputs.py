"""Output written whole or not at all, to paths checked before the work starts.

- ``check_file`` / ``check_folder``: called before any computation, so a missing or read-only folder, or
  a file that is not biotrack's to replace, is refused at once (an ``OutputError`` naming the option)
  instead of after the work is done.
- ``atomic_file`` / ``write_text``: a file is written under a temporary name in its own folder and
  renamed over the target when complete (``os.replace``): a reader, or an interrupted run, sees the
  old file or the new one, never a part.
- ``staged_folder``: a folder of outputs (a report, a comparison) is built beside its target and swapped
  into place at the end, so the folder holds the old complete set or the new complete set. biotrack
  marks the folders it writes with ``MARKER`` (its kind and the files it wrote); such a folder is
  replaced without ``force``, any other non-empty folder only with it (and then only the files of the
  new set are replaced: the folder's other files stay).
"""

import contextlib
import json
import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path

from . import interrupts

MARKER = ".biotrack-output"
"""The file that marks a folder as biotrack's output: JSON with its kind and the files written."""


class OutputError(ValueError):
    """An output path that cannot or may not be written; the message names the option."""


class WriteError(OSError):
    """An output that failed as it was written (a full disk, a folder gone): nothing of it was left."""


def _writable_folder(folder, option, path):
    """Refuse a folder that is missing or that a file cannot be made in: a probe file is created and
    removed (permissions alone miss a read-only file system, and root passes every permission check)."""
    if not folder.is_dir():
        raise OutputError(f"{option}: the folder {str(folder)!r} of {str(path)!r} does not exist")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".biotrack-probe-")
    except OSError as exc:
        raise OutputError(f"{option}: the folder {str(folder)!r} is not writable ({exc.strerror or exc})") from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)


def check_file(path, option, force=False):
    """Refuse (``OutputError``) a file path whose folder is missing or read-only, that is a folder, or that
    exists when ``force`` is false. Returns the path."""
    path = Path(path)
    _writable_folder(path.parent if str(path.parent) else Path("."), option, path)
    if path.is_dir():
        raise OutputError(f"{option}: {str(path)!r} is a folder, not a file")
    if path.exists() and not force:
        raise OutputError(f"{option}: {str(path)!r} exists; pass --force to replace it")
    return path


def _files(folder):
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if not p.is_dir())


def owned(folder, kind):
    """True when ``folder`` is a previous biotrack output of ``kind`` holding only the files it wrote."""
    try:
        mark = json.loads((Path(folder) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    if not isinstance(mark, dict) or mark.get("kind") != kind or not isinstance(mark.get("files"), list):
        return False
    return set(_files(Path(folder))) <= {*mark["files"], MARKER}


def check_folder(path, option, kind, force=False):
    """Refuse (``OutputError``) an output folder whose parent is missing or read-only, that is a file, or
    that holds files biotrack did not write there (unless ``force``). Returns the path."""
    path = Path(path)
    _writable_folder(path.resolve().parent, option, path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{option}: {str(path)!r} is a file, not a folder")
    if path.is_dir():
        _writable_folder(path, option, path)
        if not force and any(path.iterdir()) and not owned(path, kind):
            raise OutputError(f"{option}: {str(path)!r} holds files that are not a biotrack {kind}; "
                              "pass --force to write into it (its files of the same names are replaced)")
    return path


@contextlib.contextmanager
def interrupts_deferred():
    """Hold Ctrl-C (SIGINT), and SIGTERM where the command line takes it as ``Terminated``, until
    the block is done, then raise it: for the few renames that put a complete output in place, which must
    not be split. Only in the main thread (elsewhere, a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    held = [signal.SIGINT] + ([signal.SIGTERM] if interrupts.sigterm_is_an_interrupt() else [])
    previous = {sig: signal.signal(sig, lambda signum, frame: caught.append(signum)) for sig in held}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if caught:
            raise interrupts.Terminated if signal.SIGTERM in caught else KeyboardInterrupt


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path`` for a writer that takes a file name (a figure, an animation);
    when the block ends without error the file is flushed to disk and replaces ``path``. On any error or
    interrupt the temporary file is removed; an ``OSError`` (a full disk) becomes a ``WriteError`` that
    names ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", prefix=f".{path.name}.", suffix=".partial")
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as exc:
        error = WriteError(f"could not write {str(path)!r}: {exc.strerror or exc}; nothing was written")
        error.errno = exc.errno
        raise error from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


@contextlib.contextmanager
def atomic_file(path, mode="wb"):
    """Open a temporary file beside ``path``; when the block ends without error it replaces ``path``
    (``atomic_path``: a full disk is a ``WriteError``, and nothing is left)."""
    with atomic_path(path) as tmp, open(tmp, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as fh:
        yield fh


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path, text):
    """Write ``text`` (UTF-8) to ``path`` whole or not at all."""
    with atomic_file(path, "w") as fh:
        fh.write(text)


@contextlib.contextmanager
def staged_folder(path, kind, force=False):
    """Yield a new empty folder beside ``path`` to write a complete output into; when the block ends
    without error it takes ``path``'s place (the previous output of this kind is removed). On an error
    or an interrupt the staged folder is removed and ``path`` is left as it was."""
    path = Path(path)
    parent = path.resolve().parent
    stage = Path(tempfile.mkdtemp(dir=parent, prefix=f".{path.name}.", suffix=".partial"))
    try:
        yield stage
        replace_folder = not path.exists() or owned(path, kind) or not any(path.iterdir())
        if not replace_folder and not force:
            raise OutputError(f"{str(path)!r} holds files that are not a biotrack {kind}; pass force=True to write into it")
        if replace_folder:  # the marker says the whole folder is biotrack's
            (stage / MARKER).write_text(json.dumps({"kind": kind, "files": _files(stage)}, indent=1) + "\n", encoding="utf-8")
        os.chmod(stage, 0o777 & ~_umask())
        with interrupts_deferred():
            if replace_folder:
                _swap(stage, path)
            else:  # forced into a folder of the user's: replace only the files of the new set
                _merge(stage, path)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)


def _swap(stage, path):
    if not path.exists():
        os.rename(stage, path)
        return
    old = Path(tempfile.mkdtemp(dir=stage.parent, prefix=f".{path.name}.", suffix=".old"))
    os.rename(path, old / "previous")
    os.rename(stage, path)
    shutil.rmtree(old, ignore_errors=True)


def _merge(stage, path):
    for entry in sorted(stage.iterdir()):
        target = path / entry.name
        if target.is_dir() and not entry.is_dir():
            raise OutputError(f"{str(target)!r} is a folder; biotrack writes a file there")
        if entry.is_dir():
            target.mkdir(exist_ok=True)
            _merge(entry, target)
        else:
            os.replace(entry, target)
