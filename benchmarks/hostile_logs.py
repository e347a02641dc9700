"""Hostile logs (issue 10, finding 9) for ``bench_hostile.py``: the worst of each kind, read as `graphslam map` reads.

    python benchmarks/bench_hostile.py --only hostile_logs

The inputs are built by ``tests/hostile/log_attacks.py`` into a folder of the
temp dir on the first call and reused after (compressing the 2 GiB bz2 bomb
takes about 15 s). Readers run with their default caps.
"""

from __future__ import annotations

import functools
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.hostile import log_attacks as attacks

MIB, GIB = 1 << 20, 1 << 30
BUILDS = {
    "carmen: FLASER with one beam": lambda d: attacks.one_beam_log(d / "one-beam.clf"),
    "carmen: 100 MiB line in 99 KiB gzip": lambda d: attacks.long_line_log(d / "long-line.clf.gz", 100 * MIB),
    "ros1: 1.5 KiB bz2 chunk → 2 GiB, index": lambda d: attacks.bomb_bag(d / "bomb.bag", 2 * GIB),
    "ros1: 1.5 KiB bz2 chunk → 2 GiB, walker": lambda d: attacks.bomb_bag(d / "bomb.bag", 2 * GIB, indexed=False),
    "ros1: record stating 4 GiB": lambda d: attacks.damaged_length_bag(d / "length.bag"),
    "ros1: corrupt lz4 chunk": lambda d: attacks.corrupt_lz4_bag(d / "lz4.bag"),
    "ros2: sqlite3 page header damaged": lambda d: attacks.corrupt_sqlite_bag(d / "bag"),
    "ros2: mcap record stating 2^62 B": lambda d: attacks.huge_record_mcap(d / "bag"),
}


def cases() -> list[tuple[str, object]]:
    root = Path(tempfile.gettempdir()) / "graphslam-hostile-logs"
    out = []
    for k, (name, build) in enumerate(BUILDS.items()):
        built = root / f"{k}.path"  # written last: the input is complete
        if not built.exists():
            folder = root / str(k)
            folder.mkdir(parents=True, exist_ok=True)
            built.write_text(str(build(folder)))
        out.append((name, functools.partial(attacks.outcome, Path(built.read_text()))))
    return out
