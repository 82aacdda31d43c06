"""The package's layout as a contract (docs/architecture.md): no import circle, no library module
above the CLI, the torch boundary, few loose modules, one model table, tests that share helpers."""

from __future__ import annotations

import ast
import importlib.util
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import smnet_cli
from smnet_cli.specs import SPECS

from helpers.paths import REPO

SRC = Path(smnet_cli.__file__).resolve().parent
# packages that may import torch at the top; everything else must import with torch blocked
TORCH_PACKAGES = ("smnet_cli.models", "smnet_cli.training", "smnet_cli.solver.torch")
MAX_LOOSE = 6  # errors, interrupts, resources, atomic, log, specs: the layers below the packages
# the allowed arrows (docs/architecture.md): a package imports only packages on lower rows
LAYERS = [
    ["smnet_cli", "errors", "interrupts", "resources"],
    ["atomic", "log", "specs", "options"],
    ["io", "geometry", "devices"],
    ["preprocess", "structure", "ingest"],
    ["solver", "models"],
    ["sim", "runtime"],
    ["evaluation"],
    ["training"],
    ["cli"],
    ["__main__"],
]


def _modules() -> dict[str, Path]:
    out = {}
    for p in SRC.rglob("*.py"):
        parts = list(p.relative_to(SRC.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """smnet_cli modules `name` imports anywhere in its file (inside functions too)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, *([node.module] if node.module else [])])
            # `from pkg import mod` imports the module pkg.mod; `from mod import name` the module
            targets = [f"{base}.{a.name}" for a in node.names] + [base]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: _imports(m, p, set(mods)) for m, p in mods.items()}


def test_no_import_circle_counting_imports_inside_functions():
    graph = _graph()
    # imports inside functions count: invert reaches the closed loop only from inside a function
    assert "smnet_cli.solver.closed_loop" in graph["smnet_cli.runtime.invert"]
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert circles == []


def _top(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def test_packages_import_only_the_layers_below():
    rank = {name: i for i, row in enumerate(LAYERS) for name in row}
    up = sorted(
        f"{m} -> {t}"
        for m, deps in _graph().items()
        for t in deps
        if _top(t) != _top(m) and rank[_top(t)] >= rank[_top(m)] and _top(t) != "smnet_cli"
    )
    assert up == []


def test_no_library_module_imports_the_cli():
    above = {
        m: sorted(t for t in deps if t == "smnet_cli.cli" or t.startswith("smnet_cli.cli."))
        for m, deps in _graph().items()
        if not (m.startswith("smnet_cli.cli") or m == "smnet_cli.__main__")
    }
    assert {m: d for m, d in above.items() if d} == {}


def _torch_free_modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages([str(SRC)], "smnet_cli.")]
    return sorted(
        n
        for n in ["smnet_cli", *names]
        if n != "smnet_cli.__main__"
        and not any(n == p or n.startswith(p + ".") for p in TORCH_PACKAGES)
    )


def test_torch_free_packages_import_with_torch_blocked():
    mods = _torch_free_modules()
    assert "smnet_cli.evaluation.report" in mods and "smnet_cli.training.loop" not in mods
    assert "smnet_cli.options.train" in mods and "smnet_cli.cli.train" in mods
    script = (
        "import importlib, sys\n"
        "sys.modules['torch'] = None  # any `import torch` now raises ImportError\n"
        f"for name in {mods!r}:\n"
        "    importlib.import_module(name)\n"
        "from smnet_cli.errors import MissingDependencyError\n"
        "for name in ('smnet_cli.training.loop', 'smnet_cli.models.registry'):\n"
        "    try:\n"
        "        importlib.import_module(name)\n"
        "    except MissingDependencyError as err:\n"
        "        assert err.hint == \"pip install 'smnet-cli[train]'\", err.hint\n"
        "    else:\n"
        "        raise AssertionError(name + ' imported without torch')\n"
    )
    _python(script)


def _python(script: str) -> str:
    """Run `script` in a fresh interpreter on this source tree; its stdout (it must succeed)."""
    env = {**os.environ, "PYTHONPATH": str(SRC.parent)}
    r = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


def test_the_command_line_starts_without_the_numeric_libraries():
    """Every command module is imported when `smnet` starts (`--help`, a usage error): its options
    come from `smnet_cli.options`, and numpy, scipy, h5py, onnxruntime and torch wait until a
    command runs."""
    script = (
        "import sys\n"
        "import smnet_cli.cli.app\n"
        "heavy = {'numpy', 'scipy', 'h5py', 'onnxruntime', 'torch', 'matplotlib', 'trimesh'}\n"
        "print(sorted(heavy & {m.split('.')[0] for m in sys.modules}))\n"
    )
    out = _python(script).strip()
    assert out == "[]", f"imported when smnet starts: {out}"


def test_few_loose_modules_beside_the_packages():
    loose = sorted(p.stem for p in SRC.glob("*.py") if p.stem not in ("__init__", "__main__"))
    assert len(loose) <= MAX_LOOSE, loose


def test_every_package_is_in_the_architecture_page():
    page = (REPO / "docs" / "architecture.md").read_text()
    packages = sorted(p.parent.name for p in SRC.glob("*/__init__.py"))
    assert [p for p in packages if f"`{p}/`" not in page] == []


def _defines(module: str, attr: str) -> bool:
    """Whether `module`'s source defines `attr`, found without importing it (no torch needed)."""
    spec = importlib.util.find_spec(module.rpartition(".")[0]) if "." in module else None
    base = Path(spec.submodule_search_locations[0]) if spec else SRC.parent
    path = base / (module.rpartition(".")[2] + ".py")
    if not path.exists():
        path = base / module.rpartition(".")[2] / "__init__.py"
    tree = ast.parse(path.read_text())
    return any(
        getattr(n, "name", None) == attr
        or (isinstance(n, ast.Assign) and any(getattr(t, "id", None) == attr for t in n.targets))
        for n in tree.body
    )


def test_one_model_table_names_a_builder_and_a_structure_for_each_model():
    from smnet_cli import structure

    assert {"smnet", "smnet-s", "anchored", "pointnet2", "kpconv", "mlp"} <= set(SPECS)
    for name, spec in SPECS.items():
        module, _, func = spec.builder.partition(":")
        assert module.startswith("smnet_cli.models.") and _defines(module, func), name
        assert callable(structure._module(name).compute), name
        assert spec.defaults, name


def test_test_modules_do_not_import_each_other():
    tests = Path(__file__).resolve().parent
    bad = []
    for p in tests.rglob("*.py"):
        if "fixtures" in p.parts:
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom | ast.Import):
                names = [node.module or ""] if isinstance(node, ast.ImportFrom) else []
                names += [a.name for a in node.names] if isinstance(node, ast.Import) else []
                bad += [f"{p.name}: {n}" for n in names if n.startswith(("test_", "conftest"))]
    assert bad == []
