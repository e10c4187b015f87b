"""Run ``jerboa-lab`` from another checkout: ``JERBOA_TREE=DIR python bench/tree_entry.py ARGS``.

For A/B benchmarks against an older commit (``git worktree add /tmp/old COMMIT``). Putting the
old tree first on ``PYTHONPATH`` is not enough: an editable install (``pip install -e .``, as the
README's) maps ``jerboa_lab`` to this working tree through a finder that runs before
``sys.path`` is searched, so both arms of such an A/B run the same code. This entry removes that
finder, puts ``DIR`` first and refuses to run if ``jerboa_lab`` still comes from elsewhere.
Child processes started with ``-m jerboa_lab`` (the demo's simulated robot) run this tree's code.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

TREE = Path(os.environ["JERBOA_TREE"]).resolve()
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
sys.path.insert(0, str(TREE))
for name in [m for m in sys.modules if m == "jerboa_lab" or m.startswith("jerboa_lab.")]:
    del sys.modules[name]
import jerboa_lab  # noqa: E402

if not Path(jerboa_lab.__file__).resolve().is_relative_to(TREE):
    sys.exit(f"tree_entry: jerboa_lab comes from {jerboa_lab.__file__}, not {TREE}")

if __name__ == "__main__":  # (a spawned worker imports this module too: it must not start)
    from jerboa_lab.cli import main

    sys.exit(main(sys.argv[1:]))
