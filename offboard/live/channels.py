"""The channel set of a flight: one foxglove Context, shared by the log and the live server.

`FlightLog` (offboard.analysis.flightlog) owns the context and the JSON record topics (/tick,
/truth, /event, ...). `SceneChannels` adds the scene and the time series on the same context,
so a message logged once goes to every sink attached to it: the MCAP file, the WebSocket
server, or both. Topics and schemas:

  /scene     foxglove.SceneUpdate (protobuf)      vehicles, cables, load, references, fence
  /tf        foxglove.FrameTransforms (protobuf)  world -> each vehicle, world -> load
  /swing /tension /setpoint /health /control   JSON, schemas in `scene.SERIES_SCHEMAS`
"""

from __future__ import annotations

import json
from collections import deque
from typing import Optional

from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

from ..analysis.flightlog import FlightLog, clean
from .scene import (FrameView, SceneSetup, SERIES_SCHEMAS, frame_transforms, frame_view,
                    point3, scene_update, series)

SCENE_TOPIC, TF_TOPIC = "/scene", "/tf"
SERIES_TOPICS = tuple(SERIES_SCHEMAS)


class SceneChannels:
    """The typed scene channels and the series channels on a FlightLog's context."""

    def __init__(self, flog: FlightLog):
        self.flog = flog
        ctx = flog.context
        self.scene = SceneUpdateChannel(SCENE_TOPIC, context=ctx)
        self.tf = FrameTransformsChannel(TF_TOPIC, context=ctx)
        for topic, schema in SERIES_SCHEMAS.items():
            flog.channel(topic, schema)


class SceneFeed:
    """Turns each tick into the scene and the series on the flight's channels.

    `on_tick(t_s, tick_payload, truth_payload)` once per control tick: the series every tick,
    the scene and the frames at most `scene_rate_hz` (of mission time), the load's path (and
    its reference's) over the last `trail_s`, a point every 1/`trail_rate_hz`. `skip_scene=True` (the loop is short of time)
    leaves the scene of this tick out and counts it in `skipped`."""

    def __init__(self, flog: FlightLog, setup: SceneSetup, scene_rate_hz: float = 25.0,
                 trail_s: float = 20.0, trail_rate_hz: float = 5.0,
                 tension_source: str = "sim"):
        self.flog = flog
        self.setup = setup
        self.channels = SceneChannels(flog)
        self.scene_period_s = 1.0 / scene_rate_hz
        self.tension_source = tension_source
        n = max(2, int(trail_s * trail_rate_hz))
        self.load_path: deque = deque(maxlen=n)
        self.ref_path: deque = deque(maxlen=n)
        self.trail_period_s = 1.0 / trail_rate_hz
        self._next_scene_t = self._next_trail_t = -1e18
        self.skipped = 0
        self.scenes = 0
        self.last_view: Optional[FrameView] = None

    def on_tick(self, t_s: float, tick: dict, truth: Optional[dict] = None,
                skip_scene: bool = False) -> None:
        view = frame_view(self.setup, t_s, tick, truth, self.tension_source)
        self.last_view = view
        ns = self.flog.log_time_ns(t_s)
        for topic, payload in series(self.setup, view, tick).items():
            self.flog.channel(topic).log(json.dumps(clean(payload), separators=(",", ":")).encode(),
                                         log_time=ns)
        if t_s + 1e-9 < self._next_scene_t:
            return
        if skip_scene:
            self.skipped += 1
            return
        self._next_scene_t = t_s + self.scene_period_s
        if t_s + 1e-9 >= self._next_trail_t:
            self._next_trail_t = t_s + self.trail_period_s
            if view.load_m is not None:
                self.load_path.append(point3(view.load_m))
            if view.load_ref_m is not None:
                self.ref_path.append(point3(view.load_ref_m))
        self.channels.scene.log(scene_update(self.setup, view, ns, self.load_path,
                                             self.ref_path), log_time=ns)
        self.channels.tf.log(frame_transforms(view, ns), log_time=ns)
        self.scenes += 1
