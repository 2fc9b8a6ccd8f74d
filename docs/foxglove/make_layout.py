"""Write rig-layout.json, the Foxglove layout for rig's live runs, replays and logs, with
foxglove-sdk's layout builder (so the file follows the app's own schema):

    .venv/bin/python docs/foxglove/make_layout.py

Left: the camera image with the live overlay, seen through the log's camera (/camera/calibration,
a pinhole exact on the sample plane: stage-frame 3D content lands where the calibration puts it). Right, in tabs: one plot per parameter of estimated
against expected (translation, rotation and rigid models; the affine a1..a4 on their own tab),
commanded against actual stage position, and the quality topic beside the events log.
"""
from __future__ import annotations

from pathlib import Path

import foxglove.layouts as fl

ESTIMATED, EXPECTED = "#33ccff", "#ff8c00"


def parameter_plot(name: str, unit: str) -> fl.PlotPanel:
    return fl.PlotPanel(title=f"{name} ({unit}): estimated vs expected", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=f"/estimate.params.{name}", label=f"{name} estimated", color=ESTIMATED,
                      timestamp_method="receiveTime"),
        fl.PlotSeries(value=f"/expected.params.{name}", label=f"{name} expected", color=EXPECTED,
                      timestamp_method="receiveTime"),
    ]))


def stack(panels: list) -> fl.SplitContainer:
    return fl.SplitContainer(direction="column", items=[fl.SplitItem(content=p) for p in panels])


def stage_plot(axis: int, name: str) -> fl.PlotPanel:
    return fl.PlotPanel(title=f"stage {name} (m): commanded vs actual", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=f"/stage/command.position[{axis}]", label=f"{name} commanded", color=EXPECTED,
                      timestamp_method="receiveTime"),
        fl.PlotSeries(value=f"/stage/actual.position[{axis}]", label=f"{name} actual", color=ESTIMATED,
                      timestamp_method="receiveTime"),
    ]))


def layout() -> fl.Layout:
    image = fl.ImagePanel(title="camera: tracked (green), expected (orange), estimated velocity (blue)",
                          config=fl.ImageConfig(image_mode=fl.ImageModeConfig(
                              image_topic="/camera/image", calibration_topic="/camera/calibration",
                              annotations={"/camera/annotations": fl.ImageAnnotationSettings(visible=True)})))
    parameters = stack([parameter_plot("b1", "px/s"), parameter_plot("b2", "px/s"),
                        parameter_plot("omega", "rad/s")])
    affine = stack([parameter_plot(f"a{i}", "1/s") for i in range(1, 5)])
    stage = stack([stage_plot(0, "x"), stage_plot(1, "y"), stage_plot(3, "yaw")])
    quality = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=fl.RawMessagesPanel(
            title="quality: frame rate, drops, running RMSE, tracking",
            config=fl.RawMessagesConfig(topic_path="/rig/quality", expansion="all"))),
        fl.SplitItem(proportion=2, content=fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render="/events"))),
    ])
    tabs = fl.TabContainer(tabs=[
        fl.TabItem(title="estimated vs expected", content=parameters),
        fl.TabItem(title="affine a1-a4", content=affine),
        fl.TabItem(title="stage", content=stage),
    ])
    right = fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=3, content=tabs),
                                                         fl.SplitItem(proportion=2, content=quality)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=image), fl.SplitItem(proportion=1, content=right)]))


if __name__ == "__main__":
    import json

    out = Path(__file__).with_name("rig-layout.json")
    out.write_text(json.dumps(json.loads(layout().to_json()), indent=1) + "\n")
    print(f"layout: {out}")
