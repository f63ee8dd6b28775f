"""Build the API reference of biotrack from its docstrings (pdoc, the extra ``biotrack[docs]``).

    python docs/api.py OUT_DIR

Every public module is documented (pdoc alone would stop at the names in ``biotrack.__all__``); a module
whose optional part is not installed is left out with a note. The docstrings write code as reStructuredText's
inline literals, ``code``; they are given to pdoc as Markdown's `code` (``literals`` below), since pdoc's
Markdown takes a double-backticked span that a line break cuts for text.
"""

import importlib
import pkgutil
import re
import sys
from pathlib import Path

import pdoc
import pdoc.docstrings

import biotrack

LITERAL = re.compile(r"(?<!`)``(?!`)((?:[^`\n]|\n(?![ \t]*\n))+?)(?<!`)``(?!`)")
"""An inline literal ``...``: no backtick inside, and within one paragraph (it may run over a line break)."""


def literals(docstring):
    """reST inline literals as Markdown code spans, on one line: ``a\n    b`` -> `a b`."""
    return LITERAL.sub(lambda m: "`" + " ".join(m.group(1).split()) + "`", docstring)


def _convert(convert):
    def with_literals(docstring, docformat, source_file):
        return convert(literals(docstring), docformat, source_file)
    return with_literals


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
    pdoc.docstrings.convert = _convert(pdoc.docstrings.convert)
    pdoc.pdoc(*modules, output_directory=Path(sys.argv[1]))
    print(f"{len(modules)} modules documented in {sys.argv[1]}")
