"""The demo's simulated robot in a process of its own, reached over socketcand.

In one process the simulator shares the GIL with the ingest, the recorder and the dashboard, and
on a busy machine it falls behind real time (its frames then reach the page up to half a second
old, docs/benchmarks.md). As a child (``jerboa-lab sim --serve 127.0.0.1:0``) it has an
interpreter to itself and talks to the app over TCP, as a robot behind a socketcand daemon would.

The child holds its simulated time until the app's bus streams (``--await-client``: every frame
it sends is received), stops when its standard input closes (``--lifeline``: the demo exited or
was killed, even by kill -9) and runs in its own session (a Ctrl-C in the terminal reaches the
demo, which then stops the robot after the dashboard, in order).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from pathlib import Path

from jerboa_lab.errors import SourceError

_LISTENING = re.compile(r"socketcand (\S+):(\d+) \(channel (\w+)\)")
_QUIET = ("jerboa-lab: simulated ", "jerboa-lab: stopped after ")  # said by the demo itself


class RobotProcess:
    """``jerboa-lab sim --serve`` as a child; :attr:`channel` is the bus spec to open."""

    def __init__(
        self,
        body: str,
        *,
        profile: str | None = None,
        seed: int = 0,
        armed: bool = True,
        count_sent: bool = False,
    ) -> None:
        self._sent_path = (
            Path(tempfile.gettempdir(), f"jerboa-demo-sent-{os.getpid()}-{time.time_ns()}.json")
            if count_sent
            else None
        )
        self.cmd = [
            sys.executable, "-m", "jerboa_lab", "sim", "--serve", "127.0.0.1:0", "--body", body,
            "--seed", str(seed), "--lifeline", "--await-client",
            *(["--armed"] if armed else []),
            *(["--profile", profile] if profile else []),
            *(["--sent-json", str(self._sent_path)] if self._sent_path else []),
        ]  # fmt: skip
        self.proc: subprocess.Popen[bytes] | None = None
        self.channel = ""
        self._said: deque[str] = deque(maxlen=20)

    def start(self, timeout_s: float = 60.0) -> RobotProcess:
        """Start the child and wait until its server listens; SourceError if it cannot."""
        self.proc = subprocess.Popen(
            self.cmd,
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
        found: list[str] = []
        ready = threading.Event()

        def read() -> None:
            assert self.proc is not None and self.proc.stderr is not None
            for raw in self.proc.stderr:
                line = raw.decode(errors="replace").rstrip()
                self._said.append(line)
                m = _LISTENING.search(line) if not found else None
                if m:
                    found.append(f"socketcand:{m.group(1)}:{m.group(2)}:{m.group(3)}")
                    ready.set()
                elif line and not line.startswith(_QUIET):
                    print(f"simulated robot: {line}", file=sys.stderr)
            ready.set()  # the child ended

        threading.Thread(target=read, name="robot-stderr", daemon=True).start()
        end = time.monotonic() + timeout_s
        while not ready.wait(0.1):
            if time.monotonic() > end:
                self.stop()
                raise SourceError(f"the simulated robot did not start within {timeout_s:g} s")
        if not found:
            self.stop()
            said = "\n".join(self._said) or "(nothing)"
            raise SourceError(f"the simulated robot did not start; it said:\n{said}")
        self.channel = found[0]
        return self

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> None:
        """Close the lifeline and wait for the child (then terminate, then kill it)."""
        p = self.proc
        if p is None:
            return
        with contextlib.suppress(OSError):
            if p.stdin is not None:
                p.stdin.close()
        for escalate in (p.terminate, p.kill):
            try:
                p.wait(timeout_s)
                return
            except subprocess.TimeoutExpired:
                escalate()
        p.wait(timeout_s)

    def sent_report(self) -> dict:
        """After :meth:`stop` (with ``count_sent``): ``per_id`` (arbitration ID -> frames sent),
        ``frames_sent`` and ``send_errors``, as the child counted them; {} if it wrote none."""
        if self._sent_path is None or not self._sent_path.exists():
            return {}
        try:
            doc = json.loads(self._sent_path.read_text())
        finally:
            self._sent_path.unlink(missing_ok=True)
        doc["per_id"] = {int(k): int(v) for k, v in doc.get("per_id", {}).items()}
        return doc
