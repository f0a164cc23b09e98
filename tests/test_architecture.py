"""Imports go one way (docs/architecture.md): the numerical core never imports the web
application or its libraries, no module of backend/ is in an import circle, and each layer
imports only the layers below it."""

import ast
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / "backend" / "vsl"
FORBIDDEN = {"fastapi", "starlette", "sqlalchemy", "alembic", "viser", "uvicorn", "vsl_lab",
             "pydantic"}


def _imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    roots: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


def test_core_imports_no_web_code():
    files = sorted(CORE.rglob("*.py"))
    assert files, "backend/vsl has no modules"
    offenders = {str(f.relative_to(CORE)): sorted(_imported_roots(f) & FORBIDDEN) for f in files}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_core_modules_stay_small():
    too_long = {f.name: n for f in CORE.rglob("*.py")
                if (n := len(f.read_text(encoding="utf-8").splitlines())) > 400}
    assert too_long == {}


APP = Path(__file__).resolve().parents[1] / "backend" / "vsl_lab"


def _private_core_imports(path: Path) -> list[str]:
    """Imports of the core's private modules (``vsl._x``, ``from vsl import _x``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.startswith("vsl._")]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.startswith("vsl._"):
                found.append(node.module)
            elif node.module == "vsl":
                found += [f"vsl.{a.name}" for a in node.names if a.name.startswith("_")]
    return found


def test_the_app_uses_only_the_cores_public_modules():
    files = sorted(APP.rglob("*.py"))
    assert files
    offenders = {str(f.relative_to(APP)): imps for f in files if (imps := _private_core_imports(f))}
    assert offenders == {}


def test_the_private_import_check_can_fail(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from vsl import _sim_kernel as sk\nimport vsl._kernels\n"
                   "from vsl._jit import njit\n")
    assert _private_core_imports(bad) == ["vsl._sim_kernel", "vsl._kernels", "vsl._jit"]


# -- the import graph of backend/: no circles, each layer imports only those below ------------

BACKEND = Path(__file__).resolve().parents[1] / "backend"
LAYERS: list[tuple[str, tuple[str, ...]]] = [  # top to bottom, as in docs/architecture.md
    ("entry points", ("vsl_lab.cli", "vsl_lab.client")),
    ("api", ("vsl_lab.api",)),
    ("lab", ("vsl_lab.lab",)),
    ("viewer", ("vsl_lab.viewer",)),
    ("services", ("vsl_lab.services",)),
    ("rig", ("vsl_lab.rig",)),
    ("vocabulary", ("vsl_lab.schemas", "vsl_lab.filters", "vsl_lab.registry", "vsl_lab.sweeps",
                    "vsl_lab.sweep_design", "vsl_lab.specs")),
    ("db", ("vsl_lab.db",)),
    ("leaves", ("vsl_lab.errors", "vsl_lab.settings", "vsl_lab")),
    ("core", ("vsl",)),
]
"""A module may import modules of its own layer and of the layers below it, nothing above.
``vsl_lab`` alone (its ``__init__``) is a leaf; its submodules each belong to a named layer."""
KNOWN_CIRCLES: list[set[str]] = []
KNOWN_UPWARD: set[tuple[str, str]] = set()


def _modules(root: Path) -> dict[str, Path]:
    """Dotted name → file of every module under ``root`` (a package by its ``__init__``)."""
    found = {}
    for f in root.rglob("*.py"):
        parts = list(f.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if parts and parts[-1] != "__main__":
            found[".".join(parts)] = f
    return found


def import_graph(root: Path, *, in_functions: bool) -> dict[str, set[str]]:
    """Module → the modules under ``root`` it imports. Imports at module level count, those
    under ``if TYPE_CHECKING:`` included (a type is a dependency too); imports inside function
    bodies count only with ``in_functions``. ``from p import m`` names the module ``p.m`` when
    there is one, else ``p``."""
    modules = _modules(root)

    def resolve(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: list[str] = []
        stack: list[ast.AST] = [ast.parse(path.read_text(encoding="utf-8"))]
        while stack:
            node = stack.pop()
            if isinstance(node, ast.Import):
                targets += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parent = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                    base = f"{parent}.{base}" if base else parent
                targets += [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                            for a in node.names]
            if in_functions or not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                stack.extend(ast.iter_child_nodes(node))
        graph[name] = {t for t in map(resolve, targets) if t is not None and t != name}
    return graph


def circles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components with more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while (w := stack.pop()) != v:
                component.add(w)
            component.add(v)
            if len(component) > 1:
                found.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def layer_of(module: str) -> int:
    """Index in ``LAYERS`` of the layer ``module`` belongs to (its longest listed prefix)."""
    best: tuple[int, int] | None = None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            exact_only = p == "vsl_lab"
            if module == p or (not exact_only and module.startswith(p + ".")):
                if best is None or len(p) > best[1]:
                    best = (i, len(p))
    if best is None:
        raise AssertionError(f"{module} is in no layer: add it to LAYERS and "
                             "docs/architecture.md")
    return best[0]


def upward_imports(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    return {(a, b) for a, targets in graph.items() for b in targets
            if layer_of(b) < layer_of(a)}


def _unknown_circles(found: list[set[str]]) -> list[list[str]]:
    return [sorted(c) for c in found if not any(c <= known for known in KNOWN_CIRCLES)]


def test_no_import_circles_at_module_level():
    assert _unknown_circles(circles(import_graph(BACKEND, in_functions=False))) == []


def test_no_circle_is_closed_by_an_import_inside_a_function():
    """An import moved into a function to dodge a circle is still the circle."""
    assert _unknown_circles(circles(import_graph(BACKEND, in_functions=True))) == []


def test_every_module_is_in_a_layer():
    for module in import_graph(BACKEND, in_functions=False):
        layer_of(module)


def test_layers_import_only_downward():
    """Inside functions too: a lazy import upward is still a dependency upward."""
    upward = upward_imports(import_graph(BACKEND, in_functions=True)) - KNOWN_UPWARD
    named = sorted(f"{a} ({LAYERS[layer_of(a)][0]}) imports {b} ({LAYERS[layer_of(b)][0]})"
                   for a, b in upward)
    assert named == []


def test_the_layers_are_the_documented_ones():
    doc = (BACKEND.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    for name, prefixes in LAYERS:
        assert f"**{name}**" in doc, f"docs/architecture.md does not describe the {name} layer"
        for p in prefixes:
            assert f"`{p}" in doc, f"docs/architecture.md does not place {p}"


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        f = tmp_path / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    return tmp_path


def test_the_graph_checks_can_fail(tmp_path):
    root = _tree(tmp_path, {
        "vsl/__init__.py": "",
        "vsl/sim.py": "def run():\n    from vsl.stepper import S\n",  # dodged in a function
        "vsl/stepper.py": "from vsl import sim\n",
        "vsl_lab/__init__.py": "",
        "vsl_lab/lab.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                          "    from vsl_lab.viewer import server\n",
        "vsl_lab/viewer/__init__.py": "from .server import Viewer\n",
        "vsl_lab/viewer/server.py": "from ..lab import Lab\nimport vsl_lab.settings\n",
        "vsl_lab/settings.py": "def f():\n    from vsl_lab.services.artifacts import x\n",
        "vsl_lab/services/__init__.py": "",
        "vsl_lab/services/artifacts.py": "import numpy\nimport vsl.sim\n",
    })
    module_level = import_graph(root, in_functions=False)
    everything = import_graph(root, in_functions=True)
    assert module_level["vsl_lab.viewer"] == {"vsl_lab.viewer.server"}
    assert module_level["vsl_lab.viewer.server"] == {"vsl_lab.lab", "vsl_lab.settings"}
    assert module_level["vsl_lab.services.artifacts"] == {"vsl.sim"}
    assert circles(module_level) == [{"vsl_lab.lab", "vsl_lab.viewer.server"}]
    assert sorted(map(sorted, circles(everything))) == [
        ["vsl.sim", "vsl.stepper"], ["vsl_lab.lab", "vsl_lab.viewer.server"]]
    assert upward_imports(module_level) == {("vsl_lab.viewer.server", "vsl_lab.lab")}
    assert upward_imports(everything) == {("vsl_lab.viewer.server", "vsl_lab.lab"),
                                          ("vsl_lab.settings", "vsl_lab.services.artifacts")}


def test_a_process_that_serves_the_app_does_not_import_the_heavy_scipy_parts():
    """``scipy.stats`` and ``scipy.signal`` cost ~0.8 s of CPU to import, in every server,
    worker and CLI process the suite and a lab start; only a Latin hypercube design and the
    CFC filter use them, and they import them where they are used (issue 22). So do
    ``scipy.optimize`` (0.2 s: the identification's least squares, two one-off root finds)
    and ``scipy.linalg`` (0.2 s: one observer discretisation that is not the default)."""
    import subprocess
    import sys

    code = ("import sys, vsl_lab.api.app, vsl_lab.cli.commands; print(sorted(m for m in "
            "sys.modules if m.startswith(('scipy.stats', 'scipy.signal', 'scipy.optimize', "
            "'scipy.linalg'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(APP.parent), "PATH": "/usr/bin:/bin"})
    assert out.stdout.strip() == "[]", out.stdout


def test_the_command_lines_client_commands_import_neither_the_database_nor_the_simulator():
    """``vsl-lab submit``, ``runs``, ``queue``, ``calibrate``, ``campaign`` talk to a server over
    HTTP: their process imports no SQLAlchemy (0.4 s of CPU: the registry once named the queue
    states through the models), no numba and no app (issue 22: hundreds of CLI calls in the
    suite, and every call a user makes)."""
    import subprocess
    import sys

    heavy = ("sqlalchemy", "numba", "fastapi", "scipy", "vsl", "vsl_lab.lab", "vsl_lab.db.models")
    code = ("import sys, vsl_lab.cli, vsl_lab.cli.remote, vsl_lab.cli.calibrate, "
            "vsl_lab.cli.campaign, vsl_lab.client; "
            f"print(sorted(m for m in {heavy!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(APP.parent), "PATH": "/usr/bin:/bin"})
    assert out.stdout.strip() == "[]", out.stdout
