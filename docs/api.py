"""Build the API reference of biotrack from its docstrings (pdoc, the extra ``biotrack[docs]``).

    python docs/api.py OUT_DIR

Every public module is documented (pdoc alone would stop at the names in ``biotrack.__all__``); a module
whose optional part is not installed is left out with a note.
"""

import importlib
import pkgutil
import sys
from pathlib import Path

import pdoc

import biotrack


def public_modules():
    names = ["biotrack"]
    for info in pkgutil.walk_packages(biotrack.__path__, "biotrack.", onerror=lambda name: None):
        if any(part.startswith("_") for part in info.name.split(".")):
            continue
        try:
            importlib.import_module(info.name)
        except ImportError as exc:  # e.g. the ROS 2 node without rclpy
            print(f"left out {info.name}: {exc}", file=sys.stderr)
            continue
        names.append(info.name)
    return names


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python docs/api.py OUT_DIR")
    modules = public_modules()
    pdoc.pdoc(*modules, output_directory=Path(sys.argv[1]))
    print(f"{len(modules)} modules documented in {sys.argv[1]}")
