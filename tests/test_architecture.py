"""The one-way data flow of docs/architecture.md, checked on every import in the package.

sources -> ingest -> model (the canonical telemetry) -> analysis -> webui / CLI / exports, with
``templates`` (the paper's theory) used by all and ``sim2d`` a source like any robot that only the
CLI may import. Function-local (lazy) imports count too: they are still dependencies.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "jerboa_lab"

ALLOWED: dict[str, set[str]] = {
    "model": {"errors"},
    "templates": {"errors", "model"},
    "ingest": {"errors", "model"},
    "analysis": {"errors", "model", "templates"},
    "exports": {"errors", "model", "templates", "ingest", "analysis"},
    "webui": {"errors", "model", "templates", "ingest", "analysis"},
    "sim2d": {"errors", "model", "templates", "ingest"},
}
"""Which sibling subpackages each subpackage may import (``cli`` may import them all)."""


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        out.update(n.split(".")[1] for n in names if n.startswith("jerboa_lab."))
    return out


def test_every_subpackage_is_listed() -> None:
    subs = {p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()}
    assert subs - {"cli"} == set(ALLOWED), "a new subpackage needs its place in the data flow"


@pytest.mark.parametrize("sub", sorted(ALLOWED))
def test_no_subpackage_reaches_back_up_the_chain(sub: str) -> None:
    bad = {
        str(f.relative_to(ROOT.parent)): sorted(_imports(f) - ALLOWED[sub] - {sub})
        for f in (ROOT / sub).rglob("*.py")
    }
    bad = {f: m for f, m in bad.items() if m}
    assert not bad, f"{sub} may import only {sorted(ALLOWED[sub])}: {bad}"


def test_the_checker_sees_lazy_imports(tmp_path: Path) -> None:
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from jerboa_lab.sim2d.headless import simulate\n")
    assert _imports(f) == {"sim2d"}
