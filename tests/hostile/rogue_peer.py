"""A rogue peer on a swarm's Zenoh key expressions, for the hostile end-to-end test.

It listens on ``--listen`` (the robots list it among their endpoints), records
the first map and pose message robot ``--record`` sends, and then obeys one
command per line on stdin, answering ``done COMMAND N`` (N messages sent):

    replay     the recorded messages again, on their sender's key expressions
    geometry   a pose of robot ``--as`` beside ``--near``, then maps of absurd but finite geometry from it
    forge      maps claiming 100 ids outside the swarm, and one claiming robot 0 on robot ``--as``'s key

It knows the swarm's HMAC key: a compromised member, the strongest rogue an
HMAC swarm faces (docs/security.md).

    python -m tests.hostile.rogue_peer --swarm e2e --key K --listen tcp/127.0.0.1:PORT --record 1 --as 2
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import numpy as np
import zenoh

from exchange.codec import encode
from exchange.messages import MapMessage, PoseMessage
from exchange.zenoh_transport import key_expression
from occupancy import FREE, OCCUPIED, MapImage

#: (resolution, origin x, origin y) of each hostile map: finite, decodable, and no map of this swarm
ABSURD_GEOMETRY = [(0.05, 1e6, 1e6), (1e308, 0.0, 0.0), (1e-3, 0.0, 0.0), (0.05, 1000.0, -1000.0), (0.05, -300.0, 300.0)]


class Rogue:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        config = zenoh.Config()
        config.insert_json5("mode", json.dumps("peer"))
        config.insert_json5("listen/endpoints", json.dumps([args.listen]))
        config.insert_json5("scouting/multicast/enabled", json.dumps(False))
        self.session = zenoh.open(config)
        self.recorded: dict[str, bytes] = {}
        self.complete = threading.Event()
        self._epoch = time.time_ns() // 1000
        self._seq = 0
        for kind in ("map", "pose"):
            self.session.declare_subscriber(key_expression(args.swarm, args.record, kind), self._recorder(kind))

    def _recorder(self, kind: str):
        def on_sample(sample: zenoh.Sample) -> None:
            self.recorded.setdefault(kind, sample.payload.to_bytes())
            if len(self.recorded) == 2:
                self.complete.set()

        return on_sample

    def put(self, robot: int, kind: str, data: bytes) -> None:
        self.session.put(key_expression(self.args.swarm, robot, kind), data)

    def _signed(self, message_type, source: int, *fields) -> bytes:
        self._seq += 1
        message = message_type(source, self._seq, time.monotonic(), *fields, self.args.swarm, self._epoch)
        return encode(message, self.args.key)

    def replay(self) -> int:
        for kind, data in self.recorded.items():
            self.put(self.args.record, kind, data)
        return len(self.recorded)

    def geometry(self) -> int:
        me = self.args.as_
        x, y = self.args.near
        self.put(me, "pose", self._signed(PoseMessage, me, x, y, 0.0))
        time.sleep(0.3)  # the pose first: the maps must pass the distance rule and reach the geometry checks
        pixels = np.full((20, 20), FREE, np.uint8)
        pixels[0] = OCCUPIED
        for resolution, ox, oy in ABSURD_GEOMETRY:
            self.put(me, "map", self._signed(MapMessage, me, MapImage(pixels, resolution, ox, oy)))
        return 1 + len(ABSURD_GEOMETRY)

    def forge(self) -> int:
        image = MapImage(np.full((20, 20), FREE, np.uint8), 0.05, 0.0, 0.0)
        for forged in range(1000, 1100):
            self.put(forged, "map", self._signed(MapMessage, forged, image))
        self.put(self.args.as_, "map", self._signed(MapMessage, 0, image))
        return 101


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m tests.hostile.rogue_peer", description=__doc__.split("\n\n")[0])
    parser.add_argument("--swarm", required=True)
    parser.add_argument("--key", required=True, help="the swarm's HMAC key")
    parser.add_argument("--listen", required=True)
    parser.add_argument("--record", type=int, required=True, help="robot whose first messages are recorded")
    parser.add_argument("--as", dest="as_", type=int, required=True, help="swarm id the rogue sends as")
    parser.add_argument("--near", type=lambda s: tuple(float(v) for v in s.split(",")), default=(0.0, 0.0))
    args = parser.parse_args()
    rogue = Rogue(args)
    print("listening", flush=True)
    rogue.complete.wait()
    print("recorded", flush=True)
    commands = {"replay": rogue.replay, "geometry": rogue.geometry, "forge": rogue.forge}
    for line in sys.stdin:
        command = line.strip()
        if command in commands:
            print(f"done {command} {commands[command]()}", flush=True)
    rogue.session.close()


if __name__ == "__main__":
    main()
