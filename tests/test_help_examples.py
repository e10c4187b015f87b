"""Every example in every ``jerboa-lab COMMAND --help`` runs to completion (with the robot hopping).

The examples are read from the help texts themselves (lines starting ``jerboa-lab``, with ``\\``
continuations joined, ``# comments`` dropped, ``&&`` chains run in order), so a new example is tested
the day it is written: an example no rule below knows fails the test. Each runs in its own
temporary folder holding the inputs the examples name (run.mcap, capture.asc, logs/, ...),
made once from the simulator; durations are bounded (``--duration``/``--seconds`` at most a few
seconds, envelope runs at 2 s a point, fidelity at 8 s) and servers get a free port; an output an
example writes is removed from its folder first, and ``> FILE`` redirects stdout. Live commands (demo,
dashboard, sim on a bus) run with ``--duration`` and must exit 0; the socketcand clients
(dashboard, record, calibrate) run against a simulated robot served on a free port. Every
``sim -o FILE`` example is checked in its ground truth: strides hopped and no fall.

Skipped, each with its reason in the test report (pytest -rs):
- examples on a real interface (socketcan:can0, pcan:...): no CAN hardware in CI;
- ``--dask tcp://...``: needs a Dask scheduler running at that address;
- ``jerboa-lab bench``: runs the benchmarks and rewrites docs/benchmarks.md (benchmarks are
  run on purpose, never from the tests).
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import pytest

from jerboa_lab.cli import COMMANDS, main
from tests.machine_lock import machine_lock

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
MAX_S = 3.0
"""Longest simulated/recorded duration an example is allowed here (s)."""
CAPS = {"envelope": 2.0, "fidelity": 8.0}
"""Other caps: envelope seconds a point; fidelity needs 8 s (3 s settling + strides to fit)."""
OUTPUT_FLAGS = ("-o", "--output", "--rrd", "--record", "--safe-json")

SKIPS: list[tuple[str, str]] = [
    (r"socketcan:|pcan:", "needs CAN hardware (a real interface); no bus in CI"),
    (r"--dask tcp://", "needs a Dask scheduler running at that address"),
    (r"^bench\b", "runs every benchmark and rewrites docs/benchmarks.md: benchmarks are run on "
                  "purpose (bench/run.py), never from the tests"),
]  # fmt: skip
CLIENTS = r"socketcand:127\.0\.0\.1:(\d+)"
"""Examples that connect to a served simulated robot: the test serves one on a free port."""


def help_text(command: str) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as ei:
        main([command, "--help"])
    assert ei.value.code == 0
    return out.getvalue()


def examples(text: str) -> list[str]:
    """The ``jerboa-lab ...`` commands of a help text, without the program name."""
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        i += 1
        if not line.startswith("jerboa-lab "):
            continue
        while line.endswith("\\") and i < len(lines):
            line = line[:-1].rstrip() + " " + lines[i].strip()
            i += 1
        line = re.sub(r"\s+#.*$", "", line)  # a trailing comment
        parts = [p.strip() for p in line.split("&&")]  # a chain runs in order, in one folder
        if all(p.startswith("jerboa-lab ") for p in parts):
            out.append(" && ".join(p[len("jerboa-lab ") :] for p in parts))
    return out


ALL = sorted({(c, e) for c in COMMANDS for e in examples(help_text(c))}, key=str)


def test_every_command_has_examples_and_every_example_a_rule():
    """Every command shows how to use it, and each example is run below or skipped by a rule
    (SKIPS) with its reason: there is no third way."""
    with_examples = {c for c, _ in ALL}
    assert with_examples == set(COMMANDS), set(COMMANDS) - with_examples
    assert all(p.split()[0] in COMMANDS for _, e in ALL for p in e.split(" && "))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cli(args: list[str], cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess:
    # TMPDIR: what a command writes to the temporary directory by default (the demo's
    # recording) stays in the example's own folder, not in the machine's /tmp
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TMPDIR": str(cwd)}
    return subprocess.run(
        [sys.executable, "-m", "jerboa_lab", *args],
        cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env,
    )  # fmt: skip


def _ok(r: subprocess.CompletedProcess) -> None:
    assert r.returncode == 0, f"exit {r.returncode}\n{r.stderr[-3000:]}"


@pytest.fixture(scope="module", autouse=True)
def _shared_machine(tmp_path_factory) -> Iterator[None]:
    """The examples keep the machine busy: a test marked ``exclusive`` waits until they end."""
    with machine_lock(tmp_path_factory, exclusive=False):
        yield


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """Every input file an example names, made once from the simulator."""
    d = tmp_path_factory.mktemp("inputs")
    sims = [["sim", "--body", body, "--duration", "3", "-o", name, "--no-progress"]
            for body, name in (("planar", "run.mcap"), ("point-mass", "point-mass.mcap"),
                               ("vertical", "vertical.mcap"), ("planar", "planar.mcap"))]  # fmt: skip
    sims.append(["sim", "--still", "--duration", "5", "-o", "fixture.mcap", "--no-progress"])
    sims.append(["profile", "--export", "exported"])
    with ThreadPoolExecutor(max_workers=3) as pool:  # independent commands: three at a time
        for r in list(pool.map(lambda a: _cli(a, d), sims)):
            _ok(r)
        shutil.copy(d / "run.mcap", d / "session.mcap")
        data = (d / "run.mcap").read_bytes()  # a recording cut short, as by a killed recorder
        (d / "killed.mcap").write_bytes(data[: int(len(data) * 0.6)])
        converts = [
            ["convert", "run.mcap", "-o", "run.log"],
            ["convert", "run.mcap", "-o", "capture.asc"],
        ]
        for r in list(pool.map(lambda a: _cli(a, d), converts)):
            _ok(r)
    shutil.copy(d / "fixture.mcap", d / "still.mcap")  # sim --help's calibrate line reads it
    for sub in ("logs", "day2", "archive/2026"):
        (d / sub).mkdir(parents=True)
    shutil.copy(d / "run.mcap", d / "logs" / "run.mcap")
    shutil.copy(d / "vertical.mcap", d / "logs" / "vertical.mcap")
    shutil.copy(d / "run.log", d / "archive" / "2026" / "run.log")
    shutil.copy(d / "point-mass.mcap", d / "day2" / "run.mcap")
    shutil.copy(ROOT / "examples" / "decoded-signals.mcap", d / "bag.mcap")
    shutil.copy(ROOT / "examples" / "mapping-decoded.toml", d / "map.toml")
    toml = next((d / "exported").glob("*.toml"))
    for f in (d / "exported").iterdir():
        shutil.copy(f, d / (("my-robot" + f.suffix) if f == toml else f.name))
    from tests.analysis.test_inertia_cli import hang_log

    with ThreadPoolExecutor(max_workers=1) as pool:
        # the catalog's query examples read the lab's catalog (built beside the hanging log)
        catalog = ["catalog", "logs/", "-o", "lab.duckdb", "--no-progress"]
        cat = pool.submit(_cli, catalog, d) if "catalog" in COMMANDS else None
        hang_log(d / "hang.log", seconds=14.0)
        _ok(_cli(["convert", "hang.log", "-o", "hang.mcap"], d))
        if cat is not None:
            _ok(cat.result())
    return d


def _bounded(args: list[str], port: int) -> list[str]:
    """Durations capped at MAX_S (or CAPS), fixed ports replaced by ``port``."""
    out = list(args)
    cmd = out[0]
    for flag in ("--duration", "--seconds"):
        if flag in out:
            i = out.index(flag) + 1
            cap = CAPS.get(cmd, MAX_S)
            out[i] = f"{min(float(out[i]), cap):g}"
    live = cmd in ("demo", "dashboard") or (cmd == "sim" and "-o" not in out)
    if live and "--duration" not in out:
        out += ["--duration", f"{MAX_S:g}"]
    if cmd in ("demo", "dashboard"):
        if "--port" in out:
            out[out.index("--port") + 1] = str(_free_port())
        else:
            out += ["--port", str(_free_port())]
    out = [re.sub(r"127\.0\.0\.1:\d+", f"127.0.0.1:{port}", a) for a in out]
    return out


def _skip_reason(example: str) -> str | None:
    return next((reason for pattern, reason in SKIPS if re.search(pattern, example)), None)


@pytest.fixture(scope="module")
def runs(request, inputs, tmp_path_factory) -> Iterator[dict[str, Future]]:
    """The selected, runnable examples started at once on three worker threads (each runs its
    commands as subprocesses; many wait on real time, so three at a time keep both cores busy):
    the tests below each wait for their own and report it, one result per example (the module's
    wall time on 2 cores: 186 s one at a time, 114 s two, 94 s three)."""
    chosen = [
        (item.callspec.params["command"], item.callspec.params["example"])
        for item in request.session.items
        if item.originalname == "test_help_example_runs" and hasattr(item, "callspec")
    ]
    with ThreadPoolExecutor(max_workers=3) as pool:
        futures = {
            example: pool.submit(
                _run_example, inputs, tmp_path_factory.mktemp("example"), command, example
            )
            for command, example in chosen
            if _skip_reason(example) is None
        }
        try:
            yield futures
        finally:
            for f in futures.values():
                f.cancel()


@pytest.mark.parametrize("command,example", ALL, ids=[e for _, e in ALL])
def test_help_example_runs(runs, command, example):
    reason = _skip_reason(example)
    if reason is not None:
        pytest.skip(f"{command} --help example '{example}': {reason}")
    runs[example].result()  # re-raises the example's failure here, under its own name


def _run_example(inputs: Path, tmp_path: Path, command: str, example: str) -> None:
    """Run one example (a chain of commands) in ``tmp_path``; raise AssertionError on failure."""
    for f in inputs.iterdir():  # the inputs, fresh for each example
        (shutil.copytree if f.is_dir() else shutil.copy)(f, tmp_path / f.name)
    port = _free_port()
    server = None
    if re.search(CLIENTS, example) and not example.startswith("sim "):
        # a simulated robot served for the client: hopping, or (calibrate) disarmed and lying
        # still on the ground once it has collapsed there
        armed = [] if example.startswith("calibrate") else ["--armed", "--no-heartbeat"]
        server = subprocess.Popen(
            [sys.executable, "-m", "jerboa_lab", "sim", "--serve", f"127.0.0.1:{port}",
             *armed, "--duration", "90"],
            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )  # fmt: skip
        _wait_for_port(port, server)
        if not armed:
            time.sleep(4.0)  # it falls over and comes to rest first
    try:
        for part in example.split(" && "):
            args = shlex.split(part)
            stdout_to = None
            if ">" in args:  # a shell redirection of stdout
                i = args.index(">")
                args, stdout_to = args[:i], args[i + 1]
            for flag in OUTPUT_FLAGS:  # an output the example writes is not one of the inputs
                if flag in args:
                    out = tmp_path / args[args.index(flag) + 1]
                    # the catalog writes its Parquet copy beside the DuckDB file
                    extra = [out.with_suffix(".parquet")] if out.suffix == ".duckdb" else []
                    for o in (out, *extra):
                        if o.is_dir():
                            shutil.rmtree(o)
                        elif o.exists():
                            o.unlink()
            r = _cli(_bounded(args, port), tmp_path)
            _ok(r)
            if stdout_to:
                (tmp_path / stdout_to).write_text(r.stdout)
            if args[0] == "sim" and "-o" in args:
                _check_hopping(tmp_path / args[args.index("-o") + 1], still="--still" in args)
    finally:
        if server is not None:
            server.terminate()
            server.wait(timeout=30)


def _wait_for_port(port: int, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise AssertionError(f"the simulated robot did not serve on port {port}")


def _check_hopping(path: Path, still: bool) -> None:
    """The file's ground truth: a hopping robot (strides, no fall), or a still one at rest."""
    from jerboa_lab.sim2d.tofile import load_ground_truth

    if still:  # --still: the calibration pose, the robot held still on purpose
        return
    truth = load_ground_truth(path)
    assert "fall" not in set(truth["events"]["kind"]), f"{path.name}: the robot fell"
    duration = float(truth["state"]["t_s"].iloc[-1])
    assert duration > 0.9 * MAX_S, f"{path.name}: only {duration:.1f} s"
    # hopping: a stride every 0.25 s or so (stance ~0.11 s, flight ~0.13 s); at least one per 0.4 s
    assert len(truth["strides"]) >= 2.5 * duration - 2, (path.name, len(truth["strides"]))
