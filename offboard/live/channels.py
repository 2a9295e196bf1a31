"""The channel set of a flight: the live view's foxglove Context and the flight log's file.

`FlightLog` (offboard.analysis.flightlog) owns the JSON record topics (/tick, /truth, /event,
...), its file (written by a thread of its own) and the live view's context. `SceneFeed` adds
the scene and the time series, to each at its own rate:

- the live view (when the log is mirrored to a live server): every tick the series, the
  whole scene (`scene.scene_update`: any message alone draws it all) at `scene_rate_hz` (25);
- the file: at the mission's `log.scene_rate_hz` (default 5 Hz of mission time) the series,
  /tf and the entities that move (`scene.scene_moving`: references and cables; the bodies
  and the load ride on /tf as frame-locked entities), each new piece of the load's trail
  once (`scene.trail_segments`, gone after `trail_s`: sending the whole trail again cost
  14 MB an hour), and the entities that do not move (`scene.scene_static`: bodies, load,
  geofence) at the start and every `STATIC_REPEAT_S` (a viewer that seeks into the log
  draws them within that). They are the log's non-essential records: a full queue drops
  them first.

Topics and schemas:
  /scene     foxglove.SceneUpdate (protobuf)      vehicles, cables, load, references, fence
  /tf        foxglove.FrameTransforms (protobuf)  world -> each vehicle, world -> load
  /swing /tension /setpoint /health /control   JSON, schemas in `scene.SERIES_SCHEMAS`
"""

from __future__ import annotations

import json
from collections import deque
from typing import Optional

from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from foxglove.messages import FrameTransforms, SceneUpdate

from ..analysis.flightlog import FlightLog, TopicSpec, clean
from .scene import (FrameView, SceneSetup, SERIES_SCHEMAS, frame_transforms, frame_view,
                    moving_entities, point3, scene_moving, scene_static, scene_update,
                    series, trail_segments)

SCENE_TOPIC, TF_TOPIC = "/scene", "/tf"
SERIES_TOPICS = tuple(SERIES_SCHEMAS)
LIVE_SCENE_RATE_HZ = 25.0
LOG_SCENE_RATE_HZ = 5.0  # the mission field log.scene_rate_hz's default
STATIC_REPEAT_S = 10.0


class SceneChannels:
    """The typed scene channels and the series channels on a FlightLog's live context."""

    def __init__(self, flog: FlightLog):
        self.flog = flog
        ctx = flog.context
        self.scene = SceneUpdateChannel(SCENE_TOPIC, context=ctx)
        self.tf = FrameTransformsChannel(TF_TOPIC, context=ctx)
        for topic, schema in SERIES_SCHEMAS.items():
            flog.channel(topic, schema)


class SceneFeed:
    """Turns each tick into the scene and the series, for the live view and the file.

    `on_tick(t_s, tick_payload, truth_payload)` once per control tick (rates of mission
    time, see the module). The load's path (and its reference's) over the last `trail_s`, a
    point every 1/`trail_rate_hz`. `skip_scene=True` (the loop is short of time) leaves the
    scene due this tick out and counts it in `skipped`."""

    def __init__(self, flog: FlightLog, setup: SceneSetup,
                 scene_rate_hz: float = LIVE_SCENE_RATE_HZ, trail_s: float = 20.0,
                 trail_rate_hz: float = 5.0, tension_source: str = "sim",
                 log_scene_rate_hz: float = LOG_SCENE_RATE_HZ):
        self.flog = flog
        self.setup = setup
        self.channels: Optional[SceneChannels] = None
        self.scene_period_s = 1.0 / scene_rate_hz
        self.log_period_s = 1.0 / log_scene_rate_hz if log_scene_rate_hz > 0 else None
        if flog.has_file and self.log_period_s is not None:
            flog.declare(SCENE_TOPIC, TopicSpec.of(SceneUpdate.get_schema()))
            flog.declare(TF_TOPIC, TopicSpec.of(FrameTransforms.get_schema()))
            for topic, schema in SERIES_SCHEMAS.items():
                flog.declare(topic, TopicSpec.json(topic, schema))
        self.tension_source = tension_source
        n = max(2, int(trail_s * trail_rate_hz))
        self.load_path: deque = deque(maxlen=n)
        self.ref_path: deque = deque(maxlen=n)
        self.trail_period_s = 1.0 / trail_rate_hz
        self._next_scene_t = self._next_trail_t = self._next_log_t = -1e18
        self._next_static_t = -1e18
        self.trail_s = trail_s
        self._log_load_pts: list = []  # the trail's points not yet in the log (and the last)
        self._log_ref_pts: list = []
        self._segments = 0
        self.skipped = 0
        self.scenes = 0  # live scenes
        self.log_scenes = 0
        self.last_view: Optional[FrameView] = None

    def _live(self) -> Optional[SceneChannels]:
        if self.channels is None and self.flog.mirror:
            self.channels = SceneChannels(self.flog)
        return self.channels

    def on_tick(self, t_s: float, tick: dict, truth: Optional[dict] = None,
                skip_scene: bool = False) -> None:
        view = frame_view(self.setup, t_s, tick, truth, self.tension_source)
        self.last_view = view
        live = self._live()
        to_file = (self.flog.has_file and self.log_period_s is not None
                   and t_s + 1e-9 >= self._next_log_t)
        ns = self.flog.log_time_ns(t_s)
        if live is not None or to_file:
            dec = self.flog.decimals
            for topic, payload in series(self.setup, view, tick).items():
                data = json.dumps(clean(payload, dec), separators=(",", ":")).encode()
                if live is not None:
                    self.flog.channel(topic).log(data, log_time=ns)
                if to_file:
                    self.flog.log_bytes(topic, t_s, data)
        live_due = live is not None and t_s + 1e-9 >= self._next_scene_t
        if not (live_due or to_file):
            return
        if skip_scene:
            self.skipped += 1
            return
        self._trail(t_s, view)
        moving = moving_entities(self.setup, view, ns)  # built once for both
        tf = frame_transforms(view, ns)
        if live_due:
            self._next_scene_t = t_s + self.scene_period_s
            live.scene.log(scene_update(self.setup, view, ns, self.load_path, self.ref_path,
                                        moving=moving), log_time=ns)
            live.tf.log(tf, log_time=ns)
            self.scenes += 1
        if to_file:
            self._log_scene(t_s, view, moving, tf, ns)

    def _trail(self, t_s: float, view: FrameView) -> None:
        if t_s + 1e-9 < self._next_trail_t:
            return
        self._next_trail_t = t_s + self.trail_period_s
        if view.load_m is not None:
            self.load_path.append(point3(view.load_m))
            self._log_load_pts.append(view.load_m)
        if view.load_ref_m is not None:
            self.ref_path.append(point3(view.load_ref_m))
            self._log_ref_pts.append(view.load_ref_m)

    def _log_scene(self, t_s: float, view: FrameView, moving: list, tf: FrameTransforms,
                   ns: int) -> None:
        """The file's scene of this instant: what moves, the trail's new piece, and now and
        then what does not."""
        flog = self.flog
        self._next_log_t = t_s + self.log_period_s
        if t_s + 1e-9 >= self._next_static_t:
            self._next_static_t = t_s + STATIC_REPEAT_S
            flog.log_bytes(SCENE_TOPIC, t_s, scene_static(self.setup, ns).encode())
        piece = trail_segments(ns, self._segments, self._log_load_pts, self._log_ref_pts,
                               self.trail_s)
        if piece:
            self._segments += 1
            self._log_load_pts = self._log_load_pts[-1:]  # the next piece starts here
            self._log_ref_pts = self._log_ref_pts[-1:]
        flog.log_bytes(SCENE_TOPIC, t_s, scene_moving(self.setup, view, ns,
                                                      moving + piece).encode())
        flog.log_bytes(TF_TOPIC, t_s, tf.encode())
        self.log_scenes += 1
