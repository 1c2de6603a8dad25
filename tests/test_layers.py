"""The import layers (issue 28): every module imports only its own package and the floors below
it, no files import each other round a loop, and no private name (``_x``) is used across packages.

The imports are read with ``ast``, nothing is executed, and every import counts: a function's lazy
import as much as one at the top of a file. ``LAYERS`` is the one declaration of the order; the
checker functions are tested on a bad synthetic tree too, so that a broken rule cannot pass quietly.
"""

from __future__ import annotations

import ast
import fnmatch
import os
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Bottom to top. A module may import its own package and the packages of lower floors; packages
# that share a floor (the suites and the model) may not import each other.
LAYERS = (
    ("runtime",),             # compile cache, XLA flags, atomic writes, provenance, the commands' shared helpers
    ("envs", "cogvla_jax"),   # the MJX suites; the model
    ("configs",),             # the named configs (over the model's config types)
    ("train",),               # data, trainer, checkpoints, the converter (train/convert/)
    ("eval",),                # evaluation, serving, real LIBERO
    ("bench",),               # benchmarks of what is below
    ("cli",),                 # the `cogvla` entry point: assembles each package's cli.py
)


def find_modules(root: str, packages) -> dict[str, str]:
    """{dotted module name: path} of every .py file under ``packages`` (``pkg/__init__.py`` is ``pkg``)."""
    out = {}
    for pkg in packages:
        for d, dirs, files in os.walk(os.path.join(root, pkg)):
            dirs[:] = sorted(x for x in dirs if x != "__pycache__")
            for f in sorted(files):
                if f.endswith(".py"):
                    parts = os.path.relpath(os.path.join(d, f), root)[:-3].split(os.sep)
                    out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = os.path.join(d, f)
    return out


def _known(name: str, modules) -> str | None:
    """The module ``name`` is, or the innermost module of ours holding it (None: not ours)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def imports(module: str, path: str, modules) -> list[tuple[str, int, str, str | None]]:
    """Every import of ours in the file, wherever it stands: (imported module, line, the statement,
    the name taken from that module by ``from m import name``, None when a module itself is taken)."""
    tree = ast.parse(open(path).read(), path)
    is_pkg = os.path.basename(path) == "__init__.py"
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if (target := _known(a.name, modules)) is not None:
                    out.append((target, node.lineno, f"import {a.name}", None))
        elif isinstance(node, ast.ImportFrom):
            if node.level:           # relative: from the package (``module`` itself for an __init__)
                base = module.split(".")[: len(module.split(".")) - node.level + is_pkg]
                src = ".".join(base + ([node.module] if node.module else []))
            else:
                src = node.module
            text = f"from {'.' * node.level}{node.module or ''} import {', '.join(a.name for a in node.names)}"
            for a in node.names:
                sub = f"{src}.{a.name}"
                if sub in modules:   # ``from pkg import submodule``: the submodule is what is imported
                    out.append((sub, node.lineno, text, None))
                elif (target := _known(src, modules)) is not None:
                    out.append((target, node.lineno, text, a.name))
    return out


def private_attributes(module: str, path: str, modules) -> list[tuple[str, int, str]]:
    """``m._name`` where ``m`` is bound to a module of another package: (that module, line, the name)."""
    tree = ast.parse(open(path).read(), path)
    top = module.split(".")[0]
    bound = {}                       # local name -> the module of another package it stands for
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:     # `import a.b` binds a; `import a.b as n` binds n to a.b
                name, full = (a.asname, a.name) if a.asname else (a.name.split(".")[0],) * 2
                if full in modules and full.split(".")[0] != top:
                    bound[name] = full
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            for a in node.names:     # relative imports stay in the package
                full = f"{node.module}.{a.name}"
                if full in modules and full.split(".")[0] != top:
                    bound[a.asname or a.name] = full
    return [(bound[n.value.id], n.lineno, n.attr) for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id in bound
            and n.attr.startswith("_") and not n.attr.startswith("__")]


def import_graph(root: str, layers=LAYERS) -> tuple[dict, dict]:
    """({module: [(imported module, line, statement, name)]}, {module: path}) over every declared package."""
    modules = find_modules(root, [p for floor in layers for p in floor])
    return {m: imports(m, p, modules) for m, p in modules.items()}, modules


def upward_imports(graph: dict, paths: dict, layers=LAYERS) -> list[str]:
    """One message per import of a module on the same floor's other package or on a higher floor."""
    floor = {pkg: i for i, f in enumerate(layers) for pkg in f}
    bad = []
    for m, edges in sorted(graph.items()):
        for target, line, text, _ in edges:
            a, b = m.split(".")[0], target.split(".")[0]
            if a != b and floor[b] >= floor[a]:
                where = "the same floor as" if floor[b] == floor[a] else "a higher floor than"
                bad.append(f"{paths.get(m, m)}:{line}: `{text}` imports {target}, on {where} {a} "
                           f"(layers, bottom to top: {' < '.join('/'.join(f) for f in layers)})")
    return bad


def private_imports(graph: dict, paths: dict) -> list[str]:
    """One message per private name (``_x``) imported from another package's module."""
    return [f"{paths.get(m, m)}:{line}: `{text}` takes the private {name} from {target}, another package's; "
            f"give what is shared a public name"
            for m, edges in sorted(graph.items()) for target, line, text, name in edges
            if name and name.startswith("_") and not name.startswith("__") and target.split(".")[0] != m.split(".")[0]]


def import_cycles(graph: dict) -> list[list[str]]:
    """One cycle of modules ([a, b, ..., a]) for each group of files that import each other (Tarjan's
    strongly connected components; a file importing itself counts too)."""
    succ = {m: sorted({t for t, *_ in edges if t in graph}) for m, edges in graph.items()}
    index, low, stack, on, groups = {}, {}, [], set(), []

    def visit(v):                      # iterative Tarjan, so that a deep graph never hits the recursion limit
        work = [(v, iter(succ[v]))]
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        while work:
            u, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[u])
                if low[u] == index[u]:
                    group = set()
                    while True:
                        x = stack.pop()
                        on.discard(x)
                        group.add(x)
                        if x == u:
                            break
                    if len(group) > 1 or u in succ[u]:
                        groups.append(group)
            elif w not in index:
                index[w] = low[w] = len(index)
                stack.append(w)
                on.add(w)
                work.append((w, iter(succ[w])))
            elif w in on:
                low[u] = min(low[u], index[w])

    for v in sorted(succ):
        if v not in index:
            visit(v)
    cycles = []
    for group in groups:              # a shortest way back to the group's first module, through the group
        start = min(group)
        prev, frontier = {start: None}, [start]
        while frontier and start not in [w for u in frontier for w in succ[u]]:
            nxt = []
            for u in frontier:
                for w in succ[u]:
                    if w in group and w not in prev:
                        prev[w] = u
                        nxt.append(w)
            frontier = nxt
        last = next(u for u in frontier if start in succ[u])
        path = [last]
        while prev[path[-1]] is not None:
            path.append(prev[path[-1]])
        cycles.append(path[::-1] + [start])
    return sorted(cycles)


def describe_cycle(cycle: list[str], graph: dict, paths: dict) -> str:
    """``a -> b -> a`` with the file and line of each import."""
    hops = [f"{paths.get(a, a)}:{next(line for t, line, *_ in graph[a] if t == b)} imports {b}"
            for a, b in zip(cycle, cycle[1:])]
    return " -> ".join(cycle) + "\n    " + "\n    ".join(hops)


# ----------------------------------------------------------------------------- the project

def test_every_package_is_on_a_floor():
    """A new top-level package must be placed in LAYERS (else its imports would go unchecked), and
    every layer's package is one that pyproject.toml installs."""
    declared = {p for floor in LAYERS for p in floor}
    packages = {d for d in os.listdir(ROOT) if os.path.isfile(os.path.join(ROOT, d, "__init__.py"))}
    assert packages == declared, f"packages not in LAYERS: {sorted(packages - declared)}; " \
                                 f"in LAYERS but missing: {sorted(declared - packages)}"
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        include = tomllib.load(f)["tool"]["setuptools"]["packages"]["find"]["include"]
    assert all(any(fnmatch.fnmatch(p, pat) for pat in include) for p in declared), (include, sorted(declared))


def test_imports_only_go_down():
    graph, paths = import_graph(ROOT)
    assert len(graph) > 50                        # the tree was found
    bad = upward_imports(graph, paths)
    assert not bad, "imports from a higher layer (or a sibling on the same floor):\n" + "\n".join(bad)


def test_no_import_cycles():
    graph, paths = import_graph(ROOT)
    cycles = import_cycles(graph)
    assert not cycles, "files that import each other:\n" + "\n".join(describe_cycle(c, graph, paths) for c in cycles)


def test_no_private_names_across_packages():
    graph, paths = import_graph(ROOT)
    bad = private_imports(graph, paths)
    modules = find_modules(ROOT, [p for floor in LAYERS for p in floor])
    bad += [f"{modules[m]}:{line}: uses {target}.{name}, another package's private name"
            for m in sorted(modules) for target, line, name in private_attributes(m, modules[m], modules)]
    assert not bad, "\n".join(bad)


# ----------------------------------------------------------------------------- the checker itself

def test_checker_on_a_bad_graph():
    """A hand-made graph with every kind of fault: each is found, and a clean graph passes."""
    layers = (("base",), ("left", "right"), ("top",))
    graph = {
        "base.util": [("top.app", 7, "from top.app import main", "main")],          # upward, two floors
        "left.a": [("right.b", 3, "import right.b", None)],                          # a sibling on its floor
        "right.b": [("right.c", 2, "from right import c", None)],
        "right.c": [("right.d", 9, "from right.d import y", "y")],
        "right.d": [("right.b", 5, "import right.b", None)],                         # b -> c -> d -> b
        "top.app": [("left.a", 1, "from left.a import _helper", "_helper"),          # a private name
                    ("top.app", 2, "import top.app", None)],                          # itself
    }
    paths = {m: m.replace(".", "/") + ".py" for m in graph}
    up = upward_imports(graph, paths, layers)
    assert len(up) == 2
    assert up[0].startswith("base/util.py:7: `from top.app import main` imports top.app, on a higher floor than base")
    assert up[1].startswith("left/a.py:3: `import right.b` imports right.b, on the same floor as left")
    assert import_cycles(graph) == [["right.b", "right.c", "right.d", "right.b"], ["top.app", "top.app"]]
    assert "right/d.py:5 imports right.b" in describe_cycle(import_cycles(graph)[0], graph, paths)
    assert private_imports(graph, paths) == [
        "top/app.py:1: `from left.a import _helper` takes the private _helper from left.a, another package's; "
        "give what is shared a public name"]
    clean = {"top.app": [("left.a", 1, "from left.a import f", "f")], "left.a": [("base.util", 2, "import base.util", None)],
             "base.util": []}
    assert upward_imports(clean, {}, layers) == [] and import_cycles(clean) == [] and private_imports(clean, {}) == []


def test_checker_reads_every_form_of_import(tmp_path):
    """Relative, lazy (in a function), ``from pkg import submodule`` and ``import a.b.c`` imports, and
    a private attribute of an imported module, are all read from source as the project's are."""
    files = {
        "base/__init__.py": "",
        "base/util.py": "def _p():\n    pass\n",
        "low/__init__.py": "from . import a\n",
        "low/a.py": "from .b import x\n",
        "low/b.py": "def f():\n    from low import a\n    import high.deep.mod\nx = 1\n",
        "high/__init__.py": "",
        "high/deep/__init__.py": "",
        "high/deep/mod.py": "from base import util\nimport base.util as u\nu._p()\nutil._p()\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    layers = (("base",), ("low",), ("high",))
    graph, paths = import_graph(str(tmp_path), layers)
    assert {m: sorted(t for t, *_ in e) for m, e in graph.items()} == {
        "base": [], "base.util": [], "low": ["low.a"], "low.a": ["low.b"], "low.b": ["high.deep.mod", "low.a"],
        "high": [], "high.deep": [], "high.deep.mod": ["base.util", "base.util"]}
    up = upward_imports(graph, paths, layers)
    assert len(up) == 1 and up[0].startswith(f"{tmp_path}/low/b.py:3: `import high.deep.mod` imports high.deep.mod")
    assert import_cycles(graph) == [["low.a", "low.b", "low.a"]]
    assert sorted(private_attributes("high.deep.mod", paths["high.deep.mod"], paths)) == [("base.util", 3, "_p"),
                                                                                          ("base.util", 4, "_p")]
