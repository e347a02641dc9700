"""Which runs are already on disk, so that rerunning a batch skips them.

A run is done when its ``measures.json`` holds the key of the run asked for.
``measures.json`` is the last file a run writes, atomically (``sim.outputs``),
and its key is a hash of the scenario with every effective setting, the seed
and :data:`FORMAT`. A run killed before that file (Ctrl-C, a killed worker, a
full disk) leaves none, because a run removes the old one before it starts;
a run made with other settings or an older format has another key. Either way
it runs again.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from pathlib import Path

from sim.scenario import Scenario

#: The version of what a run writes: bump it when measures or run files change meaning.
FORMAT = 1
MEASURES = "measures.json"


def settings_digest(scenario: Scenario) -> str:
    """A hash of every setting of ``scenario`` (its name, world, pipeline and faults)."""
    text = json.dumps(scenario.model_dump(mode="json"), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def run_key(digest: str, seed: int) -> str:
    """The key of the run of the scenario with settings ``digest`` at ``seed``."""
    return hashlib.sha256(f"{FORMAT}:{digest}:{seed}".encode()).hexdigest()[:32]


def finished(folder: Path, key: str) -> dict | None:
    """The measures of the run in ``folder`` if it finished with ``key``, else None."""
    with contextlib.suppress(OSError, ValueError):
        measures = json.loads((folder / MEASURES).read_text())
        if isinstance(measures, dict) and measures.get("run_key") == key:
            return measures
    return None


def forget(folder: Path) -> None:
    """Remove the run's done mark before it (re)starts, so that a run killed now is not taken as done."""
    (folder / MEASURES).unlink(missing_ok=True)
