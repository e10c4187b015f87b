"""The Foxglove layout shipped as docs/foxglove-layout.json: the dashboard's plots, the robot in
the 3D panel, the experiment log and the latest stride row.

Built with foxglove-sdk's typed layout classes (``foxglove.layouts``), so the file is what the
SDK's layout schema says a layout is, and regenerated (``python -m
jerboa_lab.exports.foxglove_layout > docs/foxglove-layout.json``) rather than edited by hand; a
test checks the shipped file equals :func:`layout_json` and that every plotted path is a field of
its channel. docs/foxglove.md says which panel shows what.
"""

from __future__ import annotations

from typing import Any

from jerboa_lab.exports.foxglove import (
    LOG_TOPIC,
    SCENE_TOPIC,
    STRIDES_TOPIC,
    TELEMETRY_TOPIC,
    TEMPLATE_TOPIC,
)

# (panel title, [(channel, field, legend label)]): the dashboard's time series first.
PLOTS: tuple[tuple[str, tuple[tuple[str, str, str], ...]], ...] = (
    ("hip height z [m]", ((TELEMETRY_TOPIC, "z_m", "z"),)),
    ("leg angle theta_s vs command [rad]", (
        (TELEMETRY_TOPIC, "theta_s_rad", "theta_s"),
        (TELEMETRY_TOPIC, "td_angle_cmd_rad", "touchdown angle command"),
    )),
    ("pitch phi1 and tail phi2 [rad]", (
        (TELEMETRY_TOPIC, "phi1_rad", "phi1"),
        (TELEMETRY_TOPIC, "phi2_rad", "phi2"),
    )),
    ("hip torque [N*m]", (
        (TELEMETRY_TOPIC, "tau_hip_nm", "measured"),
        (TELEMETRY_TOPIC, "tau_hip_cmd_nm", "commanded"),
    )),
    ("tail torque [N*m]", (
        (TELEMETRY_TOPIC, "tau_tail_nm", "measured"),
        (TELEMETRY_TOPIC, "tau_tail_cmd_nm", "commanded"),
    )),
    ("forward speed and leg length", (
        (TELEMETRY_TOPIC, "xdot_mps", "xdot [m/s]"),
        (TELEMETRY_TOPIC, "leg_length_m", "leg length [m]"),
    )),
    ("leg-frame velocity w [m/s]", (
        (TEMPLATE_TOPIC, "w_tan_mps", "w_tan"),
        (TEMPLATE_TOPIC, "w_rad_mps", "w_rad"),
    )),
    ("attitude a [kg*m^2*rad]", (
        (TEMPLATE_TOPIC, "a1_kgm2rad", "a1 (pitch)"),
        (TEMPLATE_TOPIC, "a2_kgm2rad", "a2 (shape)"),
    )),
    ("vertical template x (stance) [m]", (
        (TEMPLATE_TOPIC, "x1_m", "x1 = chi"),
        (TEMPLATE_TOPIC, "x2_m", "x2 = chidot/omega"),
    )),
    ("per stride: kappa, w at touchdown", (
        (STRIDES_TOPIC, "kappa", "kappa"),
        (STRIDES_TOPIC, "w_rad", "w_rad at TD [m/s]"),
        (STRIDES_TOPIC, "w_tan", "w_tan at TD [m/s]"),
    )),
    ("per stride: apex height [m]", ((STRIDES_TOPIC, "apex_z", "apex z"),)),
)  # fmt: skip


def plotted_paths() -> list[tuple[str, str]]:
    """(channel, field) of every plotted series (what the layout test checks)."""
    return [(topic, fld) for _, series in PLOTS for topic, fld, _ in series]


def layout() -> Any:
    """The layout as a ``foxglove.layouts.Layout``."""
    import foxglove.layouts as fl

    def plot(title: str, series: tuple[tuple[str, str, str], ...]) -> Any:
        paths = [fl.PlotSeries(value=f"{topic}.{fld}", label=label) for topic, fld, label in series]
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=paths, show_legend=True))

    three_d = fl.ThreeDeePanel(
        title="robot on its boom (world > boom > body > leg > toe, tail)",
        config=fl.ThreeDeeConfig(
            follow_tf="body",
            follow_mode="follow-position",
            camera_state=fl.ThreeDeeCameraState(distance=1.2, phi=70.0, theta_offset=180.0),
            topics={SCENE_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        ),
    )
    log_panel = fl.LogPanel(title="experiment log", config=fl.LogConfig(topic_to_render=LOG_TOPIC))
    raw = fl.RawMessagesPanel(
        title="latest stride (stride table row)",
        config=fl.RawMessagesConfig(topic_path=STRIDES_TOPIC),
    )
    live = [plot(t, s) for t, s in PLOTS[:6]]
    template = [plot(t, s) for t, s in PLOTS[6:]]

    def column(panels: list[Any]) -> Any:
        return fl.SplitContainer(
            direction="column", items=[fl.SplitItem(content=p) for p in panels]
        )

    left = fl.SplitContainer(
        direction="column",
        items=[fl.SplitItem(proportion=2, content=three_d), fl.SplitItem(content=log_panel)],
    )
    tabs = fl.TabContainer(
        tabs=[
            fl.TabItem(title="time series", content=column(live)),
            fl.TabItem(title="template and strides", content=column([*template, raw])),
        ]
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=1, content=left),
                fl.SplitItem(proportion=1.4, content=tabs),
            ],
        )
    )


# The SDK's panel names -> the panel types in the app's layout files ("3D!id", "RosOut!id").
APP_PANEL_TYPES = {"ThreeDee": "3D", "Log": "RosOut"}


def _mosaic(node: dict[str, Any], by_id: dict[str, Any]) -> Any:
    """The app's layout tree (binary splits of panel ids) of one node of the SDK's layout."""
    kind = node.get("type")
    if kind == "split":
        items = node["items"]
        first = _mosaic(items[0]["content"], by_id)
        if len(items) == 1:
            return first
        rest = {"type": "split", "direction": node["direction"], "items": items[1:]}
        total = sum(float(i.get("proportion", 1)) for i in items)
        return {
            "direction": node["direction"],
            "first": first,
            "second": _mosaic(rest, by_id),
            "splitPercentage": round(100.0 * float(items[0].get("proportion", 1)) / total, 3),
        }
    if kind == "tabs":
        pid = f"Tab!{len(by_id) + 1}"
        by_id[pid] = {}  # reserve the id before the children take theirs
        tabs = [{"title": t["title"], "layout": _mosaic(t["content"], by_id)} for t in node["tabs"]]
        by_id[pid] = {"activeTabIdx": node.get("selectedTabIndex", 0), "tabs": tabs}
        return pid
    kind = APP_PANEL_TYPES.get(node["panelType"], node["panelType"])
    pid = f"{kind}!{len(by_id) + 1}"
    cfg = dict(node.get("config") or {})
    if kind == "Plot":  # the app's own exports spell these out
        cfg["paths"] = [
            {"enabled": True, "timestampMethod": "receiveTime", **p} for p in cfg["paths"]
        ]
    if node.get("title"):
        cfg["foxglovePanelTitle"] = node["title"]
    by_id[pid] = cfg
    return pid


def app_layout() -> dict[str, Any]:
    """The layout in the JSON the Foxglove app exports and imports ("Import from file..."):
    ``configById`` (each panel's config, as the SDK's typed classes write it) and ``layout``
    (the tree of splits), built from :func:`layout`."""
    import json

    sdk = json.loads(layout().to_json())
    by_id: dict[str, Any] = {}
    tree = _mosaic(sdk["content"], by_id)
    return {
        "configById": by_id,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": tree,
    }


def layout_json() -> str:
    """The layout file's text (indented JSON, newline-terminated)."""
    import json

    return json.dumps(app_layout(), indent=1, sort_keys=True) + "\n"


if __name__ == "__main__":
    import sys

    sys.stdout.write(layout_json())
