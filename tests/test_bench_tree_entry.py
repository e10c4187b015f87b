"""bench/tree_entry.py runs the checkout it is given, not the installed (or editable) one."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_tree_entry_runs_the_other_checkout(tmp_path):
    cli = tmp_path / "jerboa_lab" / "cli"
    cli.mkdir(parents=True)
    (tmp_path / "jerboa_lab" / "__init__.py").write_text("")
    (cli / "__init__.py").write_text(
        "import jerboa_lab\n"
        "def main(argv):\n"
        "    print('other tree', jerboa_lab.__file__, *argv)\n"
        "    return 0\n"
    )
    env = {**os.environ, "JERBOA_TREE": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "tree_entry.py"), "demo", "--x"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [
        "other",
        "tree",
        str(tmp_path / "jerboa_lab" / "__init__.py"),
        "demo",
        "--x",
    ]
