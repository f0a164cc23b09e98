"""The numerical core never imports the web application or its libraries (DESIGN.md)."""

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
