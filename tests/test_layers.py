"""The package layers of docs/architecture.md hold: no import reaches upwards or sideways."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "graphslam", "occupancy", "exchange", "node", "sim", "hardware", "cli")


def test_import_linter_contract_is_kept():
    pytest.importorskip("importlinter")
    lint = Path(sys.executable).with_name("lint-imports")
    done = subprocess.run([str(lint)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "0 broken" in done.stdout


@pytest.mark.parametrize(
    "package, forbidden",
    [
        ("common", PACKAGES[1:]),
        ("occupancy", ("graphslam", "exchange", "node", "sim", "hardware", "cli")),
        ("graphslam", ("exchange", "node", "sim", "hardware", "cli")),
        ("exchange", ("graphslam", "node", "sim", "hardware", "cli")),
        ("node", ("sim", "hardware", "cli")),
    ],
)
def test_importing_a_package_loads_nothing_above_it(package, forbidden):
    code = f"import sys, {package}; print(sorted({{m.split('.')[0] for m in sys.modules}}))"
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    loaded = set(eval(done.stdout))
    assert not loaded & set(forbidden), f"import {package} loaded {sorted(loaded & set(forbidden))}"
