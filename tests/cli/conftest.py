"""Two different simulated runs under the same name in two folders, plus broken inputs."""

from __future__ import annotations

from pathlib import Path

import pytest

from jerboa_lab.cli import main

T0 = 1_765_000_000.0


def run_cli(capsys, *argv: object) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def sim(out: Path, body: str, seed: int, duration: float = 3.0, *extra: str) -> Path:
    rc = main(
        ["sim", "--body", body, "--duration", str(duration), "--seed", str(seed),
         "--start-time", str(T0), "-o", str(out), *extra]
    )  # fmt: skip
    assert rc == 0
    return out


@pytest.fixture(scope="package")
def runs(tmp_path_factory) -> dict[str, Path]:
    """``day1/run.mcap`` (point-mass) and ``day2/run.mcap`` (vertical): one name, two runs;
    ``alien.log`` (frames of no known ID) and ``bad.mcap`` (not an MCAP)."""
    d = tmp_path_factory.mktemp("runs")
    (d / "day1").mkdir()
    (d / "day2").mkdir()
    a = sim(d / "day1" / "run.mcap", "point-mass", 1)
    b = sim(d / "day2" / "run.mcap", "vertical", 2)
    alien = d / "alien.log"
    alien.write_text(
        "".join(
            f"({1_700_000_000 + 0.002 * i:.6f}) can0 7AB#0102030405060708\n" for i in range(500)
        )
    )
    bad = d / "bad.mcap"
    bad.write_bytes(b"this is not an mcap file")
    return {"a": a, "b": b, "alien": alien, "bad": bad, "root": d}
