"""The simulator overlay: at each touchdown, predict the coming stride from the measured state.

The simulator (a ``predictor`` callable the CLI passes in: ``cli.simbridge.predict_stride``; the
web UI never imports ``sim2d``) is started from the measured touchdown state
with the gains in force; its ghost is drawn over the measured robot while the stride lasts, and
once the measured stride is in the stride table the per-stride error (measured − predicted apex
height, mean speed, κ and next TD angle) is plotted. Predictions run on one worker thread; a
touchdown arriving while the worker is busy is skipped rather than queued (the page stays live).
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from jerboa_lab.model.frames import Body
from jerboa_lab.model.profile import Profile

log = logging.getLogger(__name__)
MATCH_TOL_S = 0.01
KEEP = 50


@dataclass
class Prediction:
    t_td: float  # telemetry seconds of the measured touchdown
    x0: float  # measured hip x at the touchdown (the prediction's x is relative to it)
    t: np.ndarray
    truth: dict[str, np.ndarray]
    apex_z: float
    speed_mean: float
    kappa: float
    beta_next_td: float


def touchdowns(tel: Any) -> np.ndarray:
    """Sample indices where the robot's mode enters stance (from flight)."""
    mode = tel.columns["mode"]
    if len(mode) < 2:
        return np.zeros(0, np.int64)
    return np.flatnonzero((mode[1:] == 1) & (mode[:-1] == 2)) + 1


def state_at(tel: Any, i: int, profile: Profile) -> dict[str, Any]:
    """The measured state at sample ``i``, named as the simulator's TrueState fields (touchdown:
    toe on the ground), for the predictor."""
    c = tel.columns
    rho = profile.robot.leg_length_m
    th_s = float(c["theta1_rad"][i] + c["phi1_rad"][i])
    z = float(c["z_m"][i])
    theta2 = min(rho, z / math.cos(th_s)) if math.cos(th_s) > 0.1 else rho

    def f(name: str) -> float:
        v = float(c[name][i])
        return v if math.isfinite(v) else 0.0

    return dict(
        t=0.0,
        x=0.0,
        z=z,
        xdot=f("xdot_mps"),
        zdot=f("zdot_mps"),
        phi1=f("phi1_rad"),
        phi1dot=f("phi1dot_radps"),
        theta1=f("theta1_rad"),
        theta1dot=f("theta1dot_radps"),
        theta2=theta2,
        theta2dot=0.0,
        phi2=f("phi2_rad"),
        phi2dot=f("phi2dot_radps"),
        in_contact=True,
        toe_x=theta2 * math.sin(th_s),
    )


class Overlay:
    """Touchdown-triggered stride predictions and their errors against the measured strides."""

    def __init__(self, profile: Profile, predictor: Any) -> None:
        self.profile = profile
        self._predict = predictor
        self.predictions: list[Prediction] = []
        self._last_td = -math.inf
        self._busy = threading.Lock()
        self._lock = threading.Lock()
        self.failures = 0
        self.last_error: str | None = None

    def _predictor(self) -> Any:
        return self._predict

    def submit(self, tel: Any) -> bool:
        """Start a prediction for the newest unpredicted touchdown; False if none or busy."""
        tds = touchdowns(tel)
        if not tds.size:
            return False
        i = int(tds[-1])
        t_td = float(tel.t[i])
        if t_td <= self._last_td + 1e-6 or not self._busy.acquire(blocking=False):
            return False
        self._last_td = t_td
        from jerboa_lab.webui.template_panel import gains_in_force

        gains = gains_in_force(tel.slice(0, i + 1), self.profile)
        gains["leap"] = 0.0
        body_code = int(tel.columns["body"][i]) if "body" in tel.columns else -1
        body = Body(body_code) if body_code in (1, 2, 3) else Body.POINT_MASS
        state = state_at(tel, i, self.profile)
        x0 = float(tel.columns["x_m"][i])
        threading.Thread(target=self._run, args=(state, gains, body, t_td, x0), daemon=True).start()
        return True

    def _run(self, state: Any, gains: dict[str, float], body: Body, t_td: float, x0: float) -> None:
        try:
            run = self._predictor()(self.profile, state, gains, body)
            p = self._summarise(run, t_td, x0)
            with self._lock:
                self.predictions.append(p)
                del self.predictions[:-KEEP]
        except Exception as e:  # the page lives on without a ghost; the error is kept
            self.failures += 1
            self.last_error = f"{type(e).__name__}: {e}"
            log.debug("prediction failed: %s", e)
        finally:
            self._busy.release()

    @staticmethod
    def _summarise(run: Any, t_td: float, x0: float) -> Prediction:
        row = run.strides.iloc[0] if run.strides is not None and len(run.strides) else None
        tds = run.event_times("td")
        tr = run.truth
        beta_next = math.nan
        if tds.size >= 2:
            k = int(np.searchsorted(run.t, tds[-1]))
            k = min(k, len(run.t) - 1)
            beta_next = float(tr["theta1"][k] + tr["phi1"][k])

        def g(name: str) -> float:
            return float(row[name]) if row is not None and name in row else math.nan

        return Prediction(
            t_td, x0, run.t - run.t[0], tr, g("apex_z"), g("speed_mean"), g("kappa"), beta_next
        )

    def ghost(self, tel: Any) -> dict[str, float] | None:
        """The predicted robot at the newest telemetry time, while a prediction covers it."""
        with self._lock:
            p = self.predictions[-1] if self.predictions else None
        if p is None or not len(tel):
            return None
        dt = float(tel.t[-1]) - p.t_td
        if dt < 0 or dt > p.t[-1]:
            return None
        tr = p.truth

        def at(name: str) -> float:
            return float(np.interp(dt, p.t, tr[name]))

        return {
            "x_m": p.x0 + at("x") - float(tr["x"][0]),
            "z_m": at("z"),
            "theta1_rad": at("theta1"),
            "phi1_rad": at("phi1"),
            "phi2_rad": at("phi2"),
        }

    def errors(self, table: Any) -> dict[str, np.ndarray] | None:
        """Measured − predicted per stride, for the strides that have a prediction."""
        if table is None or not len(table):
            return None
        with self._lock:
            preds = list(self.predictions)
        if not preds:
            return None
        t_td = table["t_td"].to_numpy(float)
        out: dict[str, list[float]] = {
            k: [] for k in ("stride", "apex_z", "speed_mean", "kappa", "beta_td")
        }
        for p in preds:
            j = int(np.argmin(np.abs(t_td - p.t_td)))
            if abs(t_td[j] - p.t_td) > MATCH_TOL_S:
                continue
            r = table.iloc[j]
            nxt = table.iloc[j + 1]["beta_td"] if j + 1 < len(table) else math.nan
            out["stride"].append(float(r["stride"]))
            out["apex_z"].append(float(r["apex_z"]) - p.apex_z)
            out["speed_mean"].append(float(r["speed_mean"]) - p.speed_mean)
            out["kappa"].append(float(r["kappa"]) - p.kappa)
            out["beta_td"].append(float(nxt) - p.beta_next_td)
        return {k: np.asarray(v, float) for k, v in out.items()}
