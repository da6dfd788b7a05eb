"""Architecture rules, checked on the source: the core never imports the user-facing layers, and there are no
import cycles between the package's modules (function-level imports included)."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "hybridctl"

#: The library: foundation, numeric core, the closed loop, robot data and the plug-in wings. It never imports the
#: layers above it.
CORE = ("hybridctl._validate", "hybridctl._version", "hybridctl.errors", "hybridctl._io", "hybridctl.protocol",
        "hybridctl.models", "hybridctl.perturbation", "hybridctl.trajectories", "hybridctl.disturbances",
        "hybridctl.metrics", "hybridctl.sizing", "hybridctl.design", "hybridctl.design_cache",
        "hybridctl.certificate", "hybridctl._kernels", "hybridctl._loop", "hybridctl.simulation", "hybridctl.batch",
        "hybridctl.results", "hybridctl.experiment", "hybridctl.robots", "hybridctl.controllers", "hybridctl.plants")
#: The studies wing and the faces.
UPPER = ("hybridctl.studies", "hybridctl.live", "hybridctl.viz", "hybridctl.plots", "hybridctl.cli",
         "hybridctl.__main__")
#: What may stand in the root of the package (foundation, numeric core, closed loop, robot data, faces): a new
#: root module is a decision, made here, not by accident.
ROOT_LIMIT = 25
#: The flat module paths of 0.1, removed in 0.2 (no shims: the package has one name for each thing).
REMOVED = ("hybridctl.ctc", "hybridctl.controller", "hybridctl.baselines", "hybridctl.network", "hybridctl.robust",
           "hybridctl.cli_replay")


def _modules() -> dict[str, Path]:
    out = {}
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _base(module: str, node: ast.ImportFrom, is_pkg: bool) -> str:
    """The absolute module an ``ImportFrom`` names (``from ..x import y`` in ``hybridctl.a.b`` -> ``hybridctl.x``)."""
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_pkg else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _resolve(module: str, node: ast.ImportFrom | ast.Import, is_pkg: bool) -> set[str]:
    names = set()
    if isinstance(node, ast.Import):
        return {a.name for a in node.names if a.name.startswith("hybridctl")}
    if node.level:
        base = module.split(".") if is_pkg else module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    if not target.startswith("hybridctl"):
        return names
    for alias in node.names:  # `from . import plants` names a submodule
        sub = f"{target}.{alias.name}"
        names.add(sub if sub in MODULES else target)
    return names


def imports_of(module: str) -> set[str]:
    """The hybridctl modules ``module`` imports anywhere in its source (module or function level)."""
    path = MODULES[module]
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found |= _resolve(module, node, path.name == "__init__.py")
    return {m for m in found if m != module and m in MODULES}


GRAPH = {m: imports_of(m) for m in MODULES if m != "hybridctl"}
#: Every edge, the root package's included.
ALL_EDGES = {m: imports_of(m) for m in MODULES}


def _in(module: str, prefixes) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


@pytest.mark.parametrize("module", sorted(m for m in GRAPH if _in(m, CORE)))
def test_core_never_imports_the_upper_layers(module):
    """Following every import, the core reaches none of the studies, viz, plots and cli."""
    seen, todo = set(), [module]
    while todo:
        m = todo.pop()
        for dep in GRAPH.get(m, ()):
            assert not _in(dep, UPPER), f"{module} reaches {dep} (through {m})"
            if dep not in seen:
                seen.add(dep)
                todo.append(dep)


def _reaches(module: str) -> set[str]:
    seen, todo = set(), [module]
    while todo:
        for dep in ALL_EDGES.get(todo.pop(), ()):
            if dep not in seen:
                seen.add(dep)
                todo.append(dep)
    return seen


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _in(m, ("hybridctl.plants", "hybridctl.controllers"))))
def test_the_plug_in_wings_take_values_not_robot_names(module):
    """Plants and controllers never reach the robot data (presets): they are handed models and numbers."""
    assert "hybridctl.robots" not in _reaches(module)


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected sets of more than one module (Tarjan): each is an import circle."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    """The import graph is acyclic, counting every import: module level, inside functions, and a package's
    imports of its own submodules (a parent importing its child closes a circle if the child imports back)."""
    assert _circles(ALL_EDGES) == []


def test_the_cycle_check_sees_a_circle_through_a_package():
    """The check is not blind to the edge that hid the 0.1 circle (a package re-exporting a submodule)."""
    toy = {"p": {"p.child"}, "p.child": {"q"}, "q": {"p"}}
    assert _circles(toy) == [["p", "p.child", "q"]]


def test_simulating_needs_no_viewer_and_no_plotting():
    """A whole run with meshcat and matplotlib blocked: the core imports neither, nor hybridctl.viz."""
    code = (
        "import sys\n"
        "for name in ('meshcat', 'matplotlib', 'ray'):\n"
        "    sys.modules[name] = None\n"
        "import hybridctl as hc\n"
        "nominal = hc.load_model('two_link')\n"
        "r = hc.simulate(nominal, hc.HybridController(nominal), hc.trajectories.paper_two_link(), T=0.05)\n"
        "assert 'hybridctl.viz' not in sys.modules and 'hybridctl.plots' not in sys.modules\n"
        "print('ok', r.l2())\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          cwd=PKG.parent)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("ok")


def test_every_docs_citation_resolves():
    """Every citation of docs/design.md with an anchor, in code, tests or reports, names one of its headings."""
    import re

    root = PKG.parent
    doc = (root / "docs" / "design.md").read_text()
    anchors = set()
    for heading in re.findall(r"^#+\s+(.*)$", doc, flags=re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        anchors.add(slug)
    anchors |= set(re.findall(r'<a id="([\w\-]+)"></a>', doc))  # explicit anchors: former headings kept resolving
    cited = set()
    for path in [*root.joinpath("hybridctl").rglob("*.py"), *root.joinpath("tests").rglob("*.py"), root / "README.md"]:
        cited |= set(re.findall(r"docs/design\.md#([\w\-]+)", path.read_text()))
    assert cited, "nothing cites docs/design.md"
    assert cited <= anchors, sorted(cited - anchors)


@pytest.mark.parametrize("old", REMOVED)
def test_the_old_flat_paths_are_gone(old):
    """0.2 removed the deprecation shims: importing an old path fails instead of warning."""
    import importlib

    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(old)


def test_every_module_has_a_layer():
    """Each module is in the library or above it: a new file is placed on purpose."""
    placed = [m for m in MODULES if m != "hybridctl" and not _in(m, CORE + UPPER)]
    assert not placed, placed


def test_the_root_holds_at_most_the_limit_and_no_study_machinery():
    """The root keeps the foundation, the numeric core, the closed loop, robot data and the faces."""
    root = sorted(p.name for p in PKG.iterdir() if p.is_file() and p.suffix == ".py")
    assert len(root) <= ROOT_LIMIT, root
    for name in ("runner", "scenarios", "campaign", "campaign_certificate", "tune", "reproduce", "check", "_worker",
                 "_preload", "_settings"):
        assert f"{name}.py" not in root, name


def _private_imports() -> list[tuple[str, str, str]]:
    """(importer, exporter, name) for every private name one module takes from another (an import or an
    attribute of an imported module), private modules of a sub-package taken from outside it included."""
    out = []
    for m, path in MODULES.items():
        tree = ast.parse(path.read_text())
        is_pkg = path.name == "__init__.py"
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                base = _base(m, node, is_pkg)
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    if sub in MODULES:  # a submodule: private only as a sub-package's own
                        aliases[a.asname or a.name] = sub
                        if a.name.startswith("_") and base != "hybridctl":
                            out.append((m, base, a.name))
                    elif a.name.startswith("_") and not a.name.startswith("__") and base in MODULES:
                        out.append((m, base, a.name))
                    elif base in MODULES and base.rpartition(".")[2].startswith("_") and base.count(".") > 1:
                        out.append((m, base.rpartition(".")[0], base.rpartition(".")[2]))  # a private module
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in MODULES:
                        aliases[a.asname or a.name] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                    and node.attr.startswith("_") and not node.attr.startswith("__")
                    and f"{aliases[node.value.id]}.{node.attr}" not in MODULES):
                out.append((m, aliases[node.value.id], node.attr))
    return out


def _package(module: str) -> str:
    return module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]


def test_no_private_name_crosses_a_module_border_outside_its_sub_package():
    """A private name (or a sub-package's private module) is used only inside its own sub-package; the root is not
    one: what root modules share they name publicly (``_loop.Lane``, ``_kernels.rk4_step``)."""
    crossing = sorted({(a, b, n) for a, b, n in _private_imports()
                       if a != b and not (_package(a) == _package(b) != "hybridctl")})
    assert not crossing, crossing


def test_no_module_is_shadowed_by_a_name_of_the_package():
    """One name, one thing: no attribute of ``hybridctl`` (or of a sub-package) has the name of a submodule unless
    it is that submodule (``hc.presets`` was a registry over the module ``hybridctl.robots``)."""
    import importlib

    shadowed = []
    for pkg in ("hybridctl", "hybridctl.controllers", "hybridctl.plants", "hybridctl.viz", "hybridctl.studies",
                "hybridctl.trajectories", "hybridctl.live"):
        mod = importlib.import_module(pkg)
        for name in getattr(mod, "__all__", ()):
            sub = f"{pkg}.{name}"
            if sub in MODULES and getattr(mod, name) is not importlib.import_module(sub):
                shadowed.append(sub)
        for sub in (m for m in MODULES if m.rpartition(".")[0] == pkg):
            attr = sub.rpartition(".")[2]
            if attr in vars(mod) and vars(mod)[attr] is not importlib.import_module(sub):
                shadowed.append(sub)
    assert not shadowed, shadowed


def test_every_module_is_in_the_package_map_and_the_readme_layout():
    """docs/design.md §5 and README's "Layout" name every module of the package (docs that cannot drift)."""
    root = PKG.parent
    design = (root / "docs" / "design.md").read_text()
    package_map = design[design.index("## 5. Package map"):design.index("## Anchors")]
    readme = (root / "README.md").read_text()
    layout = readme[readme.index("## Layout"):]
    layout = layout[:layout.index("\n## ", 4)] if "\n## " in layout[4:] else layout
    missing_map, missing_layout = [], []
    for m, path in sorted(MODULES.items()):
        rel = path.relative_to(PKG).as_posix()
        name = path.name
        if name == "__init__.py":
            if m == "hybridctl":
                if "`__init__.py`" not in package_map:
                    missing_map.append(rel)
                continue
            rel = rel[: -len("__init__.py")]  # a sub-package: "controllers/"
            name = rel
        if f"`{rel}`" not in package_map and not re.search(rf"[`,] ?`?{re.escape(name)}`", package_map):
            missing_map.append(rel)
        if f"`{name}`" not in layout and f"`{rel}`" not in layout:
            missing_layout.append(rel)
    assert not missing_map, f"docs/design.md's package map lacks {missing_map}"
    assert not missing_layout, f"README's Layout lacks {missing_layout}"
