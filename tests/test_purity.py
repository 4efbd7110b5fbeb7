"""The layout holds: engine/ is pure numerics plus the clocked loop, and imports form no cycle.

Read from the source with ``ast`` (nothing is imported): every ``import`` of every module, and
the calls that write files or print. README's layout section names each folder's one job.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "smaweb"
# engine/ may not reach the outside world: no I/O, processes, signals, sockets, UI, serial ...
FORBIDDEN = {"socket", "select", "serial", "viser", "multiprocessing", "subprocess", "signal",
             "csv", "pty", "tty", "os", "shutil", "tempfile", "io", "pathlib", "json"}  # fmt: skip
# ... and only loop.py (the engine thread) keeps time and threads (concurrent: its Futures)
CLOCKS = {"threading", "time", "concurrent"}
WRITES = {"open", "print"}  # the builtins (os.replace and the like need os, forbidden above)
PATH_WRITES = {"write_text", "write_bytes", "mkdir", "unlink", "touch", "rmdir"}


def modules() -> dict[str, ast.Module]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(rel.parts).removesuffix(".__init__")
        out[name] = ast.parse(path.read_text(), str(path))
    return out


def imports(name: str, tree: ast.Module) -> set[str]:
    """Absolute names of every module ``name`` imports (relative imports resolved)."""
    pkg = name.split(".") if name.endswith("__init__") else name.split(".")[:-1]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = pkg[: len(pkg) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names}  # "from . import x": module x
    return out


def test_engine_imports_no_io_and_only_loop_keeps_time():
    found = {}
    for name, tree in modules().items():
        if not name.startswith("smaweb.engine."):
            continue
        top = {m.split(".")[0] for m in imports(name, tree)}
        bad = top & (FORBIDDEN | (CLOCKS if name != "smaweb.engine.loop" else set()))
        if bad:
            found[name] = sorted(bad)
    assert found == {}


def test_engine_writes_no_files_and_prints_nothing():
    found = []
    for name, tree in modules().items():
        if not name.startswith("smaweb.engine."):
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                f = node.func
                builtin = isinstance(f, ast.Name) and f.id in WRITES
                if builtin or (isinstance(f, ast.Attribute) and f.attr in PATH_WRITES):
                    found.append(f"{name}:{node.lineno} {ast.unparse(f)}()")
    assert found == []


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle a depth-first search meets, as the list of modules around it."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    out: list[list[str]] = []

    def visit(n: str, path: list[str]) -> None:
        state[n] = 1
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                out.append(path[path.index(m) :] + [m])
            elif m not in state:
                visit(m, path + [m])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    return out


def test_no_import_cycle():
    trees = modules()
    graph = {n: {m for m in imports(n, t) if m in trees and m != n} for n, t in trees.items()}
    assert cycles(graph) == []


def test_the_checks_see_what_they_look_for():
    """The checker itself: a forbidden import, a print and a cycle in made-up source are found."""
    tree = ast.parse("import csv\nfrom ..rig import link\nprint('x')\n")
    assert {"csv", "smaweb.rig", "smaweb.rig.link"} <= imports("smaweb.engine.x", tree)
    calls = [n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call)]
    assert "print" in calls and "print" in WRITES
    # a cycle a -> b -> a in two made-up modules is found
    a, b = ast.parse("from . import b\n"), ast.parse("from . import a\n")
    graph = {"smaweb.engine.a": imports("smaweb.engine.a", a) & {"smaweb.engine.b"},
             "smaweb.engine.b": imports("smaweb.engine.b", b) & {"smaweb.engine.a"}}  # fmt: skip
    assert cycles(graph) == [["smaweb.engine.a", "smaweb.engine.b", "smaweb.engine.a"]]


def test_readme_layout_names_every_folder_of_the_package():
    readme = (PACKAGE.parent / "README.md").read_text()
    layout = readme.split("## Layout", 1)[1]
    folders = [p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != "__pycache__"]
    assert folders and all(f"smaweb/{f}/" in layout for f in folders), folders
    for path in PACKAGE.rglob("*.py"):
        if path.name != "__init__.py":
            assert path.stem in layout, f"{path} is not in README's layout section"
