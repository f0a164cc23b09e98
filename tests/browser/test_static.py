"""The dashboard's static files: every ES module is preloaded by index.html (the browser fetches
them at once instead of import by import) and nothing comes from another origin."""

from __future__ import annotations

import re
from pathlib import Path

FRONT = Path(__file__).resolve().parents[2] / "frontend_static"


def test_index_preloads_every_module_and_loads_nothing_from_a_cdn():
    html = (FRONT / "index.html").read_text()
    preloaded = set(re.findall(r'<link rel="modulepreload" href="/static/([^"]+)">', html))
    modules = {str(p.relative_to(FRONT / "app")) for p in (FRONT / "app").rglob("*.js")}
    assert preloaded == modules - {"estop.js"}  # estop.js is a classic script, loaded first
    assert not re.search(r'(src|href)="(https?:)?//', html)
    for p in (FRONT / "app").rglob("*.js"):
        for spec in re.findall(r'^import .* from "([^"]+)";', p.read_text(), re.M):
            assert spec.startswith(("./", "../", "/vendor/")), (p, spec)
