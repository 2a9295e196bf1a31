"""The Foxglove layout of the live view: `foxglove/coop-load.json` in the repository.

Written in the file format the Foxglove app imports and exports (`configById` and a
`layout` tree of panel ids), each panel's configuration built with the SDK's own
`foxglove.layouts` models so the field names are the app's. `python -m offboard.live.layout`
prints it (the test checks that the committed file is this and that every topic, field and
service it names is one the live view serves).

Panels: the 3D scene (following the world frame, the grid on the floor); plots of the swing
per cable (and its largest), the tensions, the setpoints and the loop; swing control and the
task as state transitions; one button per service (swing on, swing off, land, abort); the
parameters (swing_control); the control state as raw message.
"""

from __future__ import annotations

import json
import sys

import foxglove.layouts as fl

from .channels import SCENE_TOPIC, TF_TOPIC

CABLES = 2  # plotted per cable/vehicle: the paper's pair (add [2], [3], ... for more)


def _cfg(model) -> dict:
    return json.loads(model.to_json())


def _plot(title: str, paths: list[tuple[str, str]], y_label: str) -> dict:
    return _cfg(fl.PlotConfig(
        paths=[fl.PlotSeries(value=v, label=label, enabled=True, timestamp_method="receiveTime")
               for v, label in paths],
        show_legend=True, legend_display="top", y_axis_label=y_label, is_synced=True,
        x_axis_val="timestamp")) | {"foxglovePanelTitle": title}


def _button(service: str, text: str, color: str, tooltip: str) -> dict:
    return _cfg(fl.ServiceCallConfig(service_name=service, request_payload="{}",
                                     layout="vertical", button_text=text, button_color=color,
                                     button_tooltip=tooltip, editing_mode=False,
                                     timeout_seconds=5)) | {"foxglovePanelTitle": text}


def build_layout() -> dict:
    per = range(CABLES)
    config = {
        "3D!scene": _cfg(fl.ThreeDeeConfig(
            follow_tf="world", follow_mode="follow-pose",
            camera_state=fl.ThreeDeeCameraState(distance=7.0, perspective=True, phi=55.0,
                                                theta_offset=35.0, target=[0.0, 0.0, 0.0],
                                                target_offset=[0.0, 0.0, 1.0],
                                                target_orientation=[0.0, 0.0, 0.0, 1.0],
                                                fovy=45.0, near=0.05, far=500.0),
            topics={SCENE_TOPIC: {"visible": True}, TF_TOPIC: {"visible": True}},
            layers={"grid": {"visible": True, "layerId": "foxglove.Grid", "frameId": "world",
                             "size": 6, "divisions": 12, "lineWidth": 1,
                             "color": "#248eff55", "position": [0, 0, 0],
                             "rotation": [0, 0, 0]}})) | {"foxglovePanelTitle": "scene"},
        "Plot!swing": _plot("swing per cable", [("/swing.max_swing_deg", "max")] + [
            (f"/swing.cables[{i}].swing_deg", f"cable {i + 1}") for i in per] + [
            (f"/swing.cables[{i}].angle_deg", f"cable {i + 1} from vertical") for i in per] + [
            (f"/swing.cables[{i}].ref_deg", f"cable {i + 1} reference") for i in per], "deg"),
        "Plot!tension": _plot("cable tension", [("/tension.nominal_n", "share of the weight")]
                              + [(f"/tension.cables[{i}].tension_n", f"cable {i + 1}")
                                 for i in per], "N"),
        "Plot!setpoint": _plot("setpoints", [
            (f"/setpoint.vehicles[{i}].{f}", f"{f.split('_')[0]} {i + 1}")
            for i in per for f in ("roll_deg", "pitch_deg")], "deg"),
        "Plot!health": _plot("loop and mocap", [
            ("/health.loop_late_ms", "loop late"),
            ("/health.mocap_age_ms[0].age_ms", "mocap age 1"),
            ("/health.mocap_age_ms[1].age_ms", "mocap age 2")], "ms"),
        "StateTransitions!control": _cfg(fl.StateTransitionsConfig(paths=[
            fl.StateTransitionsSeries(value="/control.swing_on", label="swing control"),
            fl.StateTransitionsSeries(value="/control.task", label="task")],
            is_synced=True)) | {"foxglovePanelTitle": "swing control and task"},
        "CallService!swing_on": _button("swing_on", "Swing ON", "#2e7d32",
                                        "swing control on at the next tick"),
        "CallService!swing_off": _button("swing_off", "Swing OFF", "#616161",
                                         "swing control off at the next tick"),
        "CallService!land": _button("land", "LAND", "#ef6c00", "land now, load first"),
        "CallService!abort": _button("abort", "ABORT", "#c62828",
                                     "hand every vehicle to PX4's LAND at once"),
        "Parameters!params": {"title": "parameters"},
        "RawMessages!control": _cfg(fl.RawMessagesConfig(topic_path="/control",
                                                         diff_enabled=False)),
    }
    buttons = {"first": {"first": "CallService!swing_on", "second": "CallService!swing_off",
                         "direction": "row"},
               "second": {"first": "CallService!land", "second": "CallService!abort",
                          "direction": "row"},
               "direction": "row"}
    side = {"first": {"first": "Plot!swing", "second": "Plot!tension", "direction": "column"},
            "second": {"first": {"first": "Plot!setpoint", "second": "Plot!health",
                                 "direction": "column"},
                       "second": {"first": "StateTransitions!control",
                                  "second": {"first": buttons,
                                             "second": {"first": "Parameters!params",
                                                        "second": "RawMessages!control",
                                                        "direction": "row"},
                                             "direction": "column", "splitPercentage": 40},
                                  "direction": "column", "splitPercentage": 35},
                       "direction": "column"},
            "direction": "column", "splitPercentage": 45}
    return {"configById": config, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0},
            "layout": {"first": "3D!scene", "second": side, "direction": "row",
                       "splitPercentage": 55}}


def panel_ids(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return panel_ids(node["first"]) + panel_ids(node["second"])


if __name__ == "__main__":
    json.dump(build_layout(), sys.stdout, indent=2)
    sys.stdout.write("\n")
