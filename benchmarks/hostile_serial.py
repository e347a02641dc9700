"""Hostile serial streams (issue 10, finding 10) for ``bench_hostile.py``: one second of the worst of each kind.

    python benchmarks/bench_hostile.py --only hostile_serial

A second of the link at its baud rate (X4 128000, RVR 115200), parsed in
64-byte reads the way the drivers read, the X4's packets assembled into
revolutions. Streams come from ``tests/hostile/serial_attacks.py``.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.hostile import serial_attacks as attacks

X4, RVR = attacks.X4_SECOND, attacks.RVR_SECOND


def cases() -> list[tuple[str, object]]:
    streams = {
        "x4: start packet, then no other": (attacks.x4_outcome, attacks.x4_lost_start(X4)),
        "x4: longest packets, bad checksums": (attacks.x4_outcome, attacks.x4_false_headers(X4)),
        "x4: sync-word flood": (attacks.x4_outcome, attacks.x4_sync_flood(X4)),
        "rvr: frames over 512 B, split": (attacks.rvr_outcome, attacks.rvr_long_frames(RVR)),
        "rvr: SOP, then never an EOP": (attacks.rvr_outcome, attacks.rvr_unterminated(RVR)),
        "rvr: SOP flood": (attacks.rvr_outcome, attacks.rvr_sop_flood(RVR)),
    }
    return [(name, functools.partial(run, stream)) for name, (run, stream) in streams.items()]
