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
