"""The package's layers, read from the source: every module's imports (module level and inside functions) follow
the data flow, and the import graph has no cycle (docs/architecture.md, "The layout").

    core, config  ->  motion  ->  robot  ->  sim  ->  learn  ->  evaluation  ->  export  ->  apps      (then cli)

A module may import its own layer and the layers to its left, never one to its right. ``crossloco.kernels``
(kernels/) imports only Warp, the standard library and its own modules, and any layer may use it;
``crossloco.cli`` (cli/) may import everything and nothing imports it. No third-party tool: ``ast`` reads the
imports.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

# crossloco/<layer>/ in data-flow order; crossloco/config.py sits with core at the bottom
LAYERS = ("core", "motion", "robot", "sim", "learn", "evaluation", "export", "apps")
RANK = {name: i for i, name in enumerate(LAYERS)}
TOP_LEVEL = {"crossloco", "crossloco.config"}  # the only modules directly in crossloco/
SOURCES = {"crossloco": REPO / "crossloco", "crossloco.kernels": REPO / "kernels", "crossloco.cli": REPO / "cli"}


def read_modules(sources: dict[str, Path] = SOURCES) -> dict[str, tuple[Path, bool]]:
    """Module name -> (file, is a package's ``__init__``), for every ``.py`` file under each source folder."""
    modules = {}
    for package, folder in sources.items():
        for path in sorted(folder.rglob("*.py")):
            parts = path.relative_to(folder).with_suffix("").parts
            is_pkg = parts[-1] == "__init__"
            name = ".".join((package, *parts[:-1]) if is_pkg else (package, *parts))
            modules[name] = (path, is_pkg)
    return modules


def imports_of(name: str, path: Path, is_pkg: bool, known: set[str]) -> list[tuple[str, int]]:
    """(imported module, line) of every import in the file: relative imports resolved, and ``from pkg import mod``
    counted as importing ``pkg.mod`` when that is a module of ours."""
    found = []
    package = name if is_pkg else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            for a in node.names:
                sub = f"{module}.{a.name}"
                found.append((sub if sub in known else module, node.lineno))
    return found


def layer_of(module: str) -> str | None:
    """The layer of a crossloco module: "core" for config, a LAYERS name, "kernels", "cli", or None (the root)."""
    parts = module.split(".")
    if parts[0] != "crossloco" or module == "crossloco":
        return None
    if module == "crossloco.config":
        return "core"
    return parts[1]


def violations(sources: dict[str, Path] = SOURCES) -> list[str]:
    """Every import that breaks the layering, as 'file:line: module imports module (why)'."""
    modules = read_modules(sources)
    known = set(modules)
    stdlib = set(sys.stdlib_module_names)
    out = []
    for name, (path, is_pkg) in modules.items():
        where = layer_of(name)
        if name not in TOP_LEVEL and where not in ("kernels", "cli", *LAYERS):
            what = "module" if name.count(".") == 1 and not is_pkg else "folder"
            out.append(f"{path}: {what} {name} is in no layer (the layers: crossloco/{{{','.join(LAYERS)}}}/)")
            continue
        for target, line in imports_of(name, path, is_pkg, known):
            top = target.split(".")[0]
            at = f"{path.relative_to(REPO) if path.is_relative_to(REPO) else path}:{line}"
            if where == "kernels":
                if not (top in ("warp", "__future__") or top in stdlib or target.startswith("crossloco.kernels")):
                    out.append(f"{at}: {name} imports {target} (kernels import only Warp, the standard library and "
                               "their own modules)")
                continue
            if top != "crossloco":
                continue
            theirs = layer_of(target)
            if theirs == "cli" and where != "cli":
                out.append(f"{at}: {name} imports {target} (nothing below the command line imports it)")
            if where in RANK and theirs in RANK and RANK[theirs] > RANK[where]:
                out.append(f"{at}: {name} ({where}) imports {target} ({theirs}), a later layer")
            # config reads its files with core's bounded reader; core never reads config, so the two cannot cycle
            if name == "crossloco.config" and target not in ("crossloco", "crossloco.config") and theirs != "core":
                out.append(f"{at}: crossloco.config imports {target} (config imports nothing of crossloco but core)")
            if name.startswith("crossloco.core") and target == "crossloco.config":
                out.append(f"{at}: {name} imports crossloco.config (core sits below config)")
    return out


def cycles(sources: dict[str, Path] = SOURCES) -> list[list[str]]:
    """The import graph's strongly connected components of more than one module (or a module importing itself)."""
    modules = read_modules(sources)
    known = set(modules)
    graph = {name: sorted({t for t, _ in imports_of(name, path, is_pkg, known) if t in known and t != name})
             for name, (path, is_pkg) in modules.items()}
    index, low, stack, on_stack, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):  # Tarjan's algorithm
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(graph)))
    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_every_module_imports_only_its_own_layer_and_earlier_ones():
    assert violations() == []


def test_the_import_graph_has_no_cycle():
    assert cycles() == []


def test_every_layer_is_a_package_with_modules():
    for name in LAYERS:
        folder = REPO / "crossloco" / name
        assert (folder / "__init__.py").is_file(), name
        assert len(list(folder.glob("*.py"))) > 1, name
    flat = sorted(p.name for p in (REPO / "crossloco").glob("*.py"))
    assert flat == ["__init__.py", "config.py"], flat


def test_the_checker_catches_an_upward_import_a_cycle_and_a_kernel_import(tmp_path):
    """The rules above fail on a violation: a fake package with one of each."""
    pkg = tmp_path / "crossloco"
    for layer in ("core", "motion", "sim", "learn"):
        (pkg / layer).mkdir(parents=True)
        (pkg / layer / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "config.py").write_text("")
    (pkg / "motion" / "clip.py").write_text("def f():\n    from crossloco.sim.env import Env  # upward, in a function\n")
    (pkg / "sim" / "env.py").write_text("from ..core import io\nfrom crossloco.motion import clip\n")
    (pkg / "core" / "io.py").write_text("")
    (pkg / "learn" / "a.py").write_text("from . import b\n")
    (pkg / "learn" / "b.py").write_text("from .a import x\n")
    (pkg / "flat.py").write_text("")
    kernels = tmp_path / "kernels"
    kernels.mkdir()
    (kernels / "__init__.py").write_text("")
    (kernels / "k.py").write_text("import math\nimport warp as wp\nimport numpy as np\nfrom .common import f\n")
    sources = {"crossloco": pkg, "crossloco.kernels": kernels}
    found = violations(sources)
    assert any("crossloco.motion.clip (motion) imports crossloco.sim.env (sim)" in v for v in found), found
    assert any("crossloco.kernels.k imports numpy" in v for v in found), found
    assert any("module crossloco.flat is in no layer" in v for v in found), found
    assert len(found) == 3, found
    assert sorted(cycles(sources)) == [["crossloco.learn.a", "crossloco.learn.b"],
                                       ["crossloco.motion.clip", "crossloco.sim.env"]]


def test_importing_the_package_loads_neither_warp_nor_torch():
    code = "import sys, crossloco, crossloco.config; print(sorted({'warp', 'torch', 'newton'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_the_kernels_compile_in_the_sizes_the_python_layers_define():
    """kernels/ depends on Warp alone, so it keeps its own copy of the pose sizes; they must agree."""
    from crossloco.kernels import motion as motion_k
    from crossloco.motion import human
    from crossloco.sim.motion_library import X_H_DIM

    assert (motion_k.P_H_DIM, motion_k.FRAME_DIM) == (human.P_H_DIM, human.FRAME_DIM) == (23, 47)
    assert X_H_DIM == 4 * human.FRAME_DIM == 188


@pytest.mark.parametrize("name", ["_quiet_warp", "_cuda_driver_loadable", "_init_without_driver_notice",
                                  "_NO_DRIVER_NOTICE", "__version__"])
def test_the_root_package_keeps_its_names(name):
    import crossloco

    assert getattr(crossloco, name) is not None


def test_pyproject_installs_every_subpackage_and_its_data():
    """A non-editable install gets every layer and every data file (robot descriptions, the player's page): each
    package folder is in ``[tool.setuptools] packages`` and each non-Python file matches its package-data globs."""
    import fnmatch
    import tomllib

    tool = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {"crossloco": REPO / "crossloco", **{k: REPO / v for k, v in tool["package-dir"].items()}}
    packages = set(tool["packages"])
    found = {"crossloco." + ".".join(p.parent.relative_to(REPO / "crossloco").parts) if p.parent != REPO / "crossloco"
             else "crossloco" for p in (REPO / "crossloco").rglob("__init__.py")}
    assert found <= packages, sorted(found - packages)
    data = tool["package-data"]
    for package in packages:
        folder = folders.get(package, REPO / package.replace(".", "/"))
        for path in folder.rglob("*"):
            if path.is_file() and path.suffix not in (".py", ".pyc") and "__pycache__" not in path.parts:
                owner = max((p for p in packages if (folders.get(p, REPO / p.replace(".", "/")) in path.parents)),
                            key=lambda p: len(folders.get(p, REPO / p.replace(".", "/")).parts))
                rel = path.relative_to(folders.get(owner, REPO / owner.replace(".", "/"))).as_posix()
                assert any(fnmatch.fnmatch(rel, g) for g in data.get(owner, [])), f"{path}: not package data of {owner}"
