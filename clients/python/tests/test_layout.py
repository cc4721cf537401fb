"""The package's layout: no import circles (lazy imports included), the top level runs without
torch, every module is named in the package's docstring, and no module is too long to read."""

import ast
import os
import pathlib
import subprocess
import sys

import envopt

PACKAGE = pathlib.Path(envopt.__file__).resolve().parent
# Subpackages that need the torch extra; the top-level modules that only re-export learn's modules
# (the commands, and the two modules that were at the top level before learn/).
NEEDS_TORCH = ("learn", "torchrl", "benchmarl")
LEARN_ALIASES = ("train", "evaluate", "export", "report", "energy", "seeds", "models", "config")
MAX_LINES = 550


def modules() -> dict[str, pathlib.Path]:
    """Every module of the package by dotted name (a package by its own name)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def import_graph() -> dict[str, set[str]]:
    """Module → the package's modules it imports anywhere in its code (in functions too).

    ``import a.b.c`` and ``from a.b.c import x`` import ``a.b.c`` and the packages on the way
    (``a.b``), except the packages that hold the importing module itself: those ran before it.
    ``from a.b import c`` with ``c`` a submodule imports ``a.b.c``; with ``c`` a name defined in
    ``a/b/__init__.py`` it imports ``a.b`` (even when ``a.b`` holds the importer: its ``__init__``
    must then have run to the point that defines ``c``)."""
    mods = modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, path in mods.items():
        package = m if path.name == "__init__.py" else m.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found = [(a.name, False) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in mods]
                found = [(s, False) for s in subs] + [(target, len(subs) < len(node.names))]
            else:
                continue
            for name, takes_names in found:
                chunks = name.split(".")
                for k in range(1, len(chunks) + 1):
                    t = ".".join(chunks[:k])
                    holds_m = (m + ".").startswith(t + ".")
                    if t in mods and t != m and (not holds_m or (k == len(chunks) and takes_names)):
                        graph[m].add(t)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles_lazy_imports_included():
    graph = import_graph()
    assert sum(len(e) for e in graph.values()) > 100, "the import graph is suspiciously small: is the parser finding the imports?"
    assert "envopt.learn.checkpoint" in graph["envopt.policy"], "the lazy import in PolicyFile.from_checkpoint must count"
    found = cycles(graph)
    assert not found, "import circles: " + "; ".join(" ↔ ".join(c) for c in found)


def test_the_cycle_finder_finds_a_lazy_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def torch_free_modules() -> list[str]:
    out = []
    for name in modules():
        parts = name.split(".")
        if len(parts) > 1 and (parts[1] in NEEDS_TORCH or (len(parts) == 2 and parts[1] in LEARN_ALIASES)):
            continue
        if parts[-1] == "__main__":  # runs its command when imported; its package is imported instead
            continue
        out.append(name)
    return out


def test_the_top_level_imports_without_torch():
    names = torch_free_modules()
    assert {"envopt", "envopt.policy", "envopt.worker", "envopt.decentralized.worker", "envopt.layout", "envopt.connection"} <= set(names)
    code = (
        "import importlib, sys\n"
        "sys.modules['torch'] = None  # any import of torch raises ImportError\n"
        "failed = []\n"
        f"for name in {names!r}:\n"
        "    try:\n"
        "        importlib.import_module(name)\n"
        "    except Exception as e:\n"
        "        failed.append(f'{name}: {type(e).__name__}: {e}')\n"
        "print('\\n'.join(failed))\n"
        "sys.exit(1 if failed else 0)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(PACKAGE.parent), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, f"modules that need torch outside {NEEDS_TORCH}:\n{out.stdout}{out.stderr}"


def test_learn_aliases_are_the_top_level_modules_that_import_learn():
    """Only the command aliases import envopt.learn at import time; the rest of the top level
    imports it lazily (in a function), if at all."""
    eager = set()
    for name, path in modules().items():
        if name.count(".") != 1:
            continue
        for node in ast.parse(path.read_text()).body:  # module level only
            if isinstance(node, ast.ImportFrom) and node.level == 1 and (node.module or "").split(".")[0] == "learn":
                eager.add(name.split(".")[1])
    assert eager == set(LEARN_ALIASES)


def test_every_module_is_named_in_the_package_docstring():
    doc = envopt.__doc__ or ""
    missing = [name for name in modules() if name != "envopt" and f"``{name.removeprefix('envopt.')}``" not in doc]
    assert not missing, f"modules not named (as ``name`` relative to envopt) in envopt/__init__.py's docstring: {missing}"
    for package in NEEDS_TORCH:
        line = next(x for x in doc.splitlines() if x.startswith(f"- ``{package}``"))
        assert "torch" in line, f"the docstring's line on {package} does not say that it needs torch: {line!r}"


def test_no_module_is_over_the_line_limit():
    long = {name: n for name, path in modules().items() if (n := len(path.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"
