"""The robot's camera in the runtime: its detector, the detector's supervised link, and what each pass learns.

``camera.mode`` picks the detector: ``oakd`` (``hardware.oakd``, red LEDs and
stereo depth), ``fake`` (``hardware.camera_link``, the fake camera of the fake
devices), ``always`` (a stand-in that sees a robot every ``detect_interval_s``,
without a position) or ``never``. Each pass, ``take()`` says whether a robot was
in view since the last pass (the protocol then publishes ``G``) and hands over
the sightings with a position, attributed by the identity rule of
``hardware.detection`` (``camera.identity``).
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Sequence

from common.types import Sighting
from hardware.detection import sole_peer
from hardware.robot_config import CameraSection, ReconnectConfig
from hardware.supervision import DeviceLink, detection_stream


class CameraFeed:
    def __init__(self, config: CameraSection, reconnect: ReconnectConfig, stop: threading.Event, own_id: int,
                 swarm_ids: Sequence[int] | None) -> None:
        self.config = config
        self._own_id, self._swarm_ids = own_id, swarm_ids
        self._next_stub = -math.inf
        self.detector, error = self._detector()
        self.link = None
        if self.detector is not None:
            d, c = self.detector, config
            self.link = DeviceLink(
                "camera", d.open, lambda: detection_stream(d, c.detect_interval_s, c.stall_timeout_s, stop, error),
                d.close, (error,), reconnect, stop, 16,
            )

    def _detector(self):
        """The detector object and its error type (None, None for the stand-ins); depthai loads only for ``oakd``."""
        if self.config.mode == "oakd":
            from hardware.oakd import OakdConfig, OakdDetector, OakdError

            return OakdDetector(OakdConfig.model_validate(self.config.oakd)), OakdError
        if self.config.mode == "fake":
            from hardware.camera_link import CameraLink, CameraLinkError

            return CameraLink(self.config.link), CameraLinkError
        return None, None

    def take(self, now: float, heard: Sequence[int]) -> tuple[int, bool, list[Sighting]]:
        """``(detections, robot in view, sightings)`` since the last pass; ``heard``: the peers whose pose came."""
        if self.link is not None:
            detections = self.link.drain()
            who = sole_peer(self._own_id, self._swarm_ids, heard) if self.config.identity == "sole_peer" else None
            sightings = [dataclasses.replace(d.sighting, robot_id=who) for d in detections if d.sighting is not None]
            return len(detections), any(d.robot_seen for d in detections), sightings
        if self.config.mode == "always" and now >= self._next_stub:
            self._next_stub = now + self.config.detect_interval_s
            return 1, True, []
        return 0, False, []

    def stats(self) -> dict | None:
        """The detector's own counters (frames, bad frames, sightings, ...), if it has a detector."""
        return None if self.detector is None else self.detector.stats()

    def close(self) -> None:
        if self.detector is not None:
            self.detector.close()
