"""Write rig-layout.json, the Foxglove layout for rig's live runs, replays and logs, with
foxglove-sdk's layout builder (so the file follows the app's own schema), and the same layout as
rig-layout-lichtblick.json in the format of Lichtblick (the open-source Foxglove Studio's format:
panels by id in configById, a binary split tree), which does not read the builder's format:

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
LEGEND = "left"  # beside the plot: a floating legend hides the start of short plots


def series(value: str, label: str, color: str) -> fl.PlotSeries:
    return fl.PlotSeries(value=value, label=label, color=color, timestamp_method="receiveTime", enabled=True)


def plot(title: str, *paths: fl.PlotSeries) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(legend_display=LEGEND, paths=list(paths)))


def parameter_plot(name: str, unit: str) -> fl.PlotPanel:
    return plot(f"{name} ({unit}): estimated vs expected",
                series(f"/estimate.params.{name}", f"{name} estimated", ESTIMATED),
                series(f"/expected.params.{name}", f"{name} expected", EXPECTED))


def stack(panels: list) -> fl.SplitContainer:
    return fl.SplitContainer(direction="column", items=[fl.SplitItem(content=p) for p in panels])


def stage_plot(axis: int, name: str, unit: str) -> fl.PlotPanel:
    return plot(f"stage {name} ({unit}): commanded vs actual",
                series(f"/stage/command.position[{axis}]", f"{name} commanded", EXPECTED),
                series(f"/stage/actual.position[{axis}]", f"{name} actual", ESTIMATED))


def layout() -> fl.Layout:
    image = fl.ImagePanel(title="camera: tracked (green), expected (orange), estimated velocity (blue)",
                          config=fl.ImageConfig(image_mode=fl.ImageModeConfig(
                              image_topic="/camera/image", calibration_topic="/camera/calibration",
                              annotations={"/camera/annotations": fl.ImageAnnotationSettings(visible=True)})))
    parameters = stack([parameter_plot("b1", "px/s"), parameter_plot("b2", "px/s"),
                        parameter_plot("omega", "rad/s")])
    affine = stack([parameter_plot(f"a{i}", "1/s") for i in range(1, 5)])
    stage = stack([stage_plot(0, "x", "m"), stage_plot(1, "y", "m"), stage_plot(3, "yaw", "rad")])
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


LICHTBLICK_TITLE = "lichtblickPanelTitle"  # the config key Lichtblick reads a panel's title from
LICHTBLICK_TYPES = {"Log": "RosOut"}  # the builder's panel types that Lichtblick names otherwise


def lichtblick_layout(sdk: dict) -> dict:
    """The builder's layout (its JSON, as a dict) in Lichtblick's format. A split of n items
    becomes a chain of two-way splits keeping the proportions; tabs become a Tab panel whose tabs
    hold their own split trees; every panel gets an id of its type and its place in the file."""
    config_by_id: dict[str, dict] = {}

    def node(content: dict):
        if content["type"] == "split":
            return split(content["direction"], content["items"])
        if content["type"] == "tabs":
            tabs = [{"title": tab["title"], "layout": node(tab["content"])} for tab in content["tabs"]]
            return panel("Tab", {"activeTabIdx": content.get("selectedTabIndex", 0), "tabs": tabs})
        if content["type"] == "panel":
            config = dict(content.get("config", {}))
            if "title" in content:
                config[LICHTBLICK_TITLE] = content["title"]
            return panel(LICHTBLICK_TYPES.get(content["panelType"], content["panelType"]), config)
        raise ValueError(f"no Lichtblick form for a {content['type']!r} container")

    def split(direction: str, items: list[dict]):
        if len(items) == 1:
            return node(items[0]["content"])
        total = sum(item["proportion"] for item in items)
        return {"direction": direction, "first": node(items[0]["content"]),
                "second": split(direction, items[1:]), "splitPercentage": round(100 * items[0]["proportion"] / total, 3)}

    def panel(panel_type: str, config: dict) -> str:
        panel_id = f"{panel_type}!rig{len(config_by_id)}"
        config_by_id[panel_id] = config
        return panel_id

    tree = node(sdk["content"])
    return {"configById": config_by_id, "layout": tree, "globalVariables": sdk.get("variables", {}),
            "userNodes": {}, "playbackConfig": {"speed": 1}}


if __name__ == "__main__":
    import json

    made = json.loads(layout().to_json())
    for name, data in [("rig-layout.json", made), ("rig-layout-lichtblick.json", lichtblick_layout(made))]:
        out = Path(__file__).with_name(name)
        out.write_text(json.dumps(data, indent=1) + "\n")
        print(f"layout: {out}")
