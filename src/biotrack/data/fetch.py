"""Fetch a published MRCLAM dataset: download its zip, check it, unpack it whole or not at all.

``fetch_mrclam(n, to)`` downloads ``MRCLAM_DatasetN.zip`` (n in 1-9) from the dataset's page
(``URL``, or a mirror: the ``url`` argument, else the environment variable ``BIOTRACK_MRCLAM_URL``;
either a template with ``{n}`` or a folder address ending in ``/``, to which the zip's name is
appended; ``file://`` addresses work too), and leaves ``to/MRCLAM_DatasetN`` holding its files.

What it got is checked before anything takes the final name: the zip must be a zip whose members'
checksums hold (``ZipFile.testzip``), with no member outside its folder; it must hold every file of the
published layout (``LAYOUT``: ``Barcodes.dat``, ``Landmark_Groundtruth.dat`` and the five robots'
three files), at its root or in one folder; and the unpacked folder must load (``mrclam.load``, which
checks every line). The download goes to a temporary file and the unpacking to a temporary folder
beside the target, renamed into place only when all of that holds: an interrupted or failed fetch
leaves no folder that looks complete (nor any partial file once it has cleaned up).
"""

import os
import shutil
import tempfile
import urllib.error
import urllib.request
import zipfile
import zlib
from pathlib import Path, PurePosixPath

from ..runtime.progress import progress_bar
from . import mrclam

URL = "http://asrl.utias.utoronto.ca/datasets/mrclam/MRCLAM_Dataset{n}.zip"
"""Where the dataset's page publishes dataset n's zip."""
ENV = "BIOTRACK_MRCLAM_URL"
"""The environment variable that points the download at a mirror (a template with {n}, or a folder
address ending in /)."""
DATASETS = range(1, 10)
LAYOUT = ("Barcodes.dat", "Landmark_Groundtruth.dat",
          *(f"Robot{r}_{stem}.dat" for r in mrclam.ROBOTS for stem in ("Odometry", "Measurement", "Groundtruth")))
"""The files every published dataset holds."""
TIMEOUT = 60.0
"""s: the longest wait for the server to answer or send the next block."""
_BLOCK = 1 << 16


class FetchError(RuntimeError):
    """The download failed or what it got is not the dataset (the message says which, and the address)."""


def dataset_url(n, url=None):
    """The address of dataset n's zip: ``url`` or ``$BIOTRACK_MRCLAM_URL`` or ``URL``, with {n} filled
    in, or the zip's name appended to an address ending in /."""
    _check_number(n)
    template = url or os.environ.get(ENV) or URL
    if "{n}" in template:
        return template.replace("{n}", str(n))
    if template.endswith("/"):
        return f"{template}MRCLAM_Dataset{n}.zip"
    return template


def _check_number(n):
    if isinstance(n, bool) or not isinstance(n, int) or n not in DATASETS:
        raise ValueError(f"the MRCLAM dataset number must be one of 1-9, got {n!r}")


def fetch_mrclam(n, to, url=None, progress=None, force=False):
    """Download, check and unpack dataset n into ``to/MRCLAM_DatasetN``; returns that folder.

    A folder already there that loads is kept as it is (``force``: fetched again and replaced).
    ``progress``: True for a bar on stderr, a function called with each block's size, or None.
    Raises ``FetchError`` for a failed download or a zip that is not the dataset, ``ValueError`` for a
    bad argument."""
    _check_number(n)
    to = Path(to)
    if not to.is_dir():
        raise ValueError(f"--to: {str(to)!r} is not a folder")
    if not os.access(to, os.W_OK | os.X_OK):
        raise ValueError(f"--to: the folder {str(to)!r} is not writable")
    target = to / f"MRCLAM_Dataset{n}"
    if target.exists() and not force:
        try:
            missing = [name for name in LAYOUT if not (target / name).is_file()]
            if missing:
                raise mrclam.DataError(f"it lacks {', '.join(missing)}")
            mrclam.load(target)
        except (mrclam.DataError, ValueError) as exc:
            raise ValueError(f"{target} exists but is not a whole dataset ({exc}); pass --force to fetch it again") from None
        return target
    address = dataset_url(n, url)
    with tempfile.TemporaryDirectory(prefix=f".MRCLAM_Dataset{n}.", dir=to) as work:
        archive = Path(work) / f"MRCLAM_Dataset{n}.zip"
        download(address, archive, progress)
        unpacked = Path(work) / f"MRCLAM_Dataset{n}"
        unpack(archive, unpacked, source=address)
        try:
            mrclam.load(unpacked)
        except (mrclam.DataError, ValueError) as exc:
            raise FetchError(f"{address}: the files do not read as a MRCLAM dataset: {exc}") from None
        if target.exists():
            old = Path(work) / "replaced"
            os.replace(target, old)
        os.replace(unpacked, target)
    return target


def download(url, out, progress=None):
    """Write what ``url`` serves to the file ``out`` (under a temporary name, renamed when complete);
    a network failure, an HTTP error or a short transfer raises ``FetchError``."""
    out = Path(out)
    part = out.with_name(out.name + ".part")
    try:
        with urllib.request.urlopen(url, timeout=TIMEOUT) as answer:
            size = answer.headers.get("Content-Length")
            total = int(size) if size and size.isdigit() else None
            got = 0
            with open(part, "wb") as f, progress_bar(progress, f"MRCLAM {out.stem}", total) as done:
                while block := answer.read(_BLOCK):
                    f.write(block)
                    got += len(block)
                    done(len(block), len(block))
    except urllib.error.HTTPError as exc:
        part.unlink(missing_ok=True)
        raise FetchError(f"{url}: the server answered {exc.code} {exc.reason}") from None
    except (urllib.error.URLError, OSError) as exc:
        part.unlink(missing_ok=True)
        reason = getattr(exc, "reason", exc)
        raise FetchError(f"{url}: the download failed: {reason}") from None
    if total is not None and got != total:
        part.unlink(missing_ok=True)
        raise FetchError(f"{url}: the download stopped short: {got} of {total} bytes")
    os.replace(part, out)
    return out


def unpack(archive, out, source=None):
    """Unpack the dataset's files from the zip ``archive`` into the new folder ``out``, checking it first
    (see the module's docstring); raises ``FetchError`` naming ``source`` (default: the archive)."""
    source = source or str(archive)
    try:
        with zipfile.ZipFile(archive) as z:
            bad = z.testzip()
            if bad is not None:
                raise FetchError(f"{source}: the zip is damaged (the member {bad!r} fails its checksum)")
            members = {}
            for info in z.infolist():
                path = PurePosixPath(info.filename)
                if path.is_absolute() or ".." in path.parts:
                    raise FetchError(f"{source}: the zip has a member outside its folder: {info.filename!r}")
                if not info.is_dir() and "__MACOSX" not in path.parts:
                    members[path] = info
            root = _layout_root(members, source)
            Path(out).mkdir()
            for name in LAYOUT:
                with z.open(members[root / name]) as src, open(Path(out) / name, "wb") as dst:
                    shutil.copyfileobj(src, dst)
    except zipfile.BadZipFile as exc:
        raise FetchError(f"{source}: not a zip file ({exc})") from None
    except (zipfile.LargeZipFile, EOFError, OSError) as exc:
        raise FetchError(f"{source}: the zip could not be read: {exc}") from None
    except (ValueError, zlib.error) as exc:  # a damaged member's stream
        raise FetchError(f"{source}: the zip is damaged: {exc}") from None
    return Path(out)


def _layout_root(members, source):
    """The folder of the zip (its root, or the one folder) that holds ``Barcodes.dat``, with every file
    of ``LAYOUT``; else ``FetchError`` naming what is missing."""
    roots = sorted({p.parent for p in members if p.name == "Barcodes.dat"}, key=lambda p: len(p.parts))
    if not roots:
        raise FetchError(f"{source}: the zip holds no Barcodes.dat: not a MRCLAM dataset")
    root = roots[0]
    missing = [name for name in LAYOUT if root / name not in members]
    if missing:
        raise FetchError(f"{source}: the zip lacks {', '.join(missing)} (a MRCLAM dataset holds {len(LAYOUT)} files)")
    return root
