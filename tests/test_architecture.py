"""The package's shape: no import circle, at most 10 modules at its top, and no compiled path that dispatches on a component's type."""

import ast
from pathlib import Path

import biotrack
from conftest import imports_of

PACKAGE = Path(biotrack.__file__).resolve().parent
COMPILED_PATHS = ["sim/batch.py", "sim/cycle.py", "online/compiled.py", "control/compiled.py", "plants/compiled.py"]


def _module_name(path):
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules():
    return {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _imports(name, path, modules, inside_functions=False):
    """The package's modules that ``name`` imports at its top level, and with ``inside_functions`` in its
    functions too (lazy imports: a circle through them is a circle all the same). ``from p import m`` is
    an import of p.m where that is a module, else of p."""
    out = set()
    for target, names, _ in imports_of(name, path, inside_functions):
        out.update({f"{target}.{n}" if f"{target}.{n}" in modules else target for n in names} if names else {target})
    return {m for m in out if m in modules and m != name}


def _circles(graph):
    """Each import circle of ``graph`` {module: modules it imports}, as the path that closes it."""
    state, circles = {}, []

    def visit(node, trail):
        state[node] = "open"
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                circles.append(trail[trail.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, trail + [nxt])
        state[node] = "done"

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    return circles


def _defined(path):
    """The names a module's file defines at its top (assignments, functions, classes, imports; those under a
    top-level ``if`` or ``try`` too: biotrack's lazy names are imported under ``if TYPE_CHECKING``)."""
    names, body = set(), list(ast.parse(path.read_text()).body)
    while body:
        node = body.pop()
        if isinstance(node, ast.If | ast.Try):
            body += node.body + node.orelse + getattr(node, "finalbody", []) + [n for h in getattr(node, "handlers", []) for n in h.body]
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            for target in node.targets if isinstance(node, ast.Assign) else [node.target]:
                names.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
        elif isinstance(node, ast.Import | ast.ImportFrom):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
    return names


def test_every_import_of_the_package_names_a_module_or_name_that_is_there():
    """Inside functions too (a moved module's lazy imports are found by no import at the top)."""
    modules = _modules()
    wrong = []
    for name, path in sorted(modules.items()):
        for target, names, line in imports_of(name, path, inside_functions=True):
            if target.split(".")[0] != "biotrack":
                continue
            if target not in modules:
                wrong.append(f"{name}:{line} imports {target}, no module of the package")
                continue
            wrong += [f"{name}:{line} imports {n} from {target}, which has no such name" for n in names
                      if f"{target}.{n}" not in modules and n != "*" and n not in _defined(modules[target])]
    assert not wrong, "\n".join(wrong)


def test_no_import_circle():
    modules = _modules()
    circles = _circles({name: _imports(name, path, modules) for name, path in modules.items()})
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)


ALLOWED_CIRCLES = {
    frozenset({"biotrack._jit", "biotrack.runtime.interrupts"}):
        "the compile notice (_jit) lets Ctrl-C end a compile (interrupts.ExitOnInterrupt), and the process pool "
        "(interrupts.run_in_processes) shares the notice's flag with its workers (_jit.share_compile_notice, "
        "imported inside the pool's functions)",
}
"""The one circle through imports inside functions left, and why."""


def test_no_import_circle_counting_the_imports_inside_functions_but_those_allowed():
    modules = _modules()
    circles = _circles({name: _imports(name, path, modules, inside_functions=True) for name, path in modules.items()})
    left = [c for c in circles if frozenset(c) not in ALLOWED_CIRCLES]
    assert not left, "import circles (imports inside functions counted): " + "; ".join(" -> ".join(c) for c in left)


MAX_TOP_LEVEL_MODULES = 10
"""Modules at the top of the package (``__init__.py`` and ``__main__.py`` counted): the rest live in the
subpackage that says what they are (issue 25)."""


def test_at_most_ten_modules_at_the_top_of_the_package():
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(top) <= MAX_TOP_LEVEL_MODULES, (f"{len(top)} modules at the top of the package, at most {MAX_TOP_LEVEL_MODULES}: "
                                               f"{', '.join(top)}; move one into the subpackage it belongs to")


def test_no_compiled_path_dispatches_on_type_or_reads_private_attributes():
    for rel in COMPILED_PATHS:
        tree = ast.parse((PACKAGE / rel).read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("type", "isinstance"):
                raise AssertionError(f"{rel}:{node.lineno} dispatches on {node.func.id}(...)")
            if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
                owner = node.value.id if isinstance(node.value, ast.Name) else None
                assert owner in ("self", "cls"), f"{rel}:{node.lineno} reads the private attribute {node.attr} of {owner or 'an object'}"


def test_a_moved_module_is_still_found_by_its_old_name():
    import importlib
    import warnings

    for old, new in biotrack._MOVED.items():
        biotrack.__dict__.pop(old, None)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            module = getattr(biotrack, old)
        assert module is importlib.import_module(new, "biotrack"), old
        assert any(issubclass(w.category, DeprecationWarning) and f"biotrack{new}" in str(w.message) for w in caught), old
