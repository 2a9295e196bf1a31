"""The Foxglove layout in the repository (foxglove/coop-load.json): what `offboard.live.layout`
builds, and every topic, field and service it names is one the live view serves."""

from __future__ import annotations

import json
import re
from pathlib import Path

from offboard.live.channels import SCENE_TOPIC, TF_TOPIC
from offboard.live.layout import build_layout, panel_ids
from offboard.live.scene import SERIES_SCHEMAS

REPO = Path(__file__).resolve().parents[1]
SERVICES = {"swing_on", "swing_off", "swing", "land", "abort", "status"}


def test_committed_layout_is_the_built_one():
    committed = json.loads((REPO / "foxglove" / "coop-load.json").read_text())
    assert committed == json.loads(json.dumps(build_layout())), \
        "regenerate: python -m offboard.live.layout > foxglove/coop-load.json"


def _field_exists(schema: dict, path: list[str]) -> bool:
    node = schema
    for part in path:
        name = re.sub(r"\[\d+\]$", "", part)
        props = node.get("properties") or {}
        if name not in props:
            return False
        node = props[name]
        if part.endswith("]"):
            node = node.get("items", {})
    return True


def test_layout_names_only_what_the_live_view_serves():
    layout = build_layout()
    ids = panel_ids(layout["layout"])
    assert sorted(ids) == sorted(layout["configById"])  # every panel placed, none missing
    kinds = {i.split("!")[0] for i in ids}
    assert {"3D", "Plot", "CallService", "Parameters"} <= kinds
    scene = layout["configById"]["3D!scene"]
    assert set(scene["topics"]) == {SCENE_TOPIC, TF_TOPIC} and scene["followTf"] == "world"
    buttons = {c["serviceName"] for k, c in layout["configById"].items()
               if k.startswith("CallService!")}
    assert buttons == {"swing_on", "swing_off", "land", "abort"} and buttons <= SERVICES
    paths = [p["value"] for k, c in layout["configById"].items() if "paths" in c
             for p in c["paths"]]
    assert any(p.startswith("/swing.") for p in paths) and any(p.startswith("/tension.")
                                                               for p in paths)
    for p in paths:
        topic, _, rest = p.partition(".")
        assert topic in SERIES_SCHEMAS, p
        assert _field_exists(SERIES_SCHEMAS[topic], rest.split(".")), p
