"""The live view (`--serve`): addresses, what the state holds, read-only endpoints, no secrets, the robot's drivers.

The browser test of the page on a running `graphslam sim thesis-1` is in
``test_live_view_browser.py``.
"""

from __future__ import annotations

import base64
import json
import threading
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from typer.testing import CliRunner

from cli.app import app
from hardware.robot_config import RobotConfig
from hardware.runtime import RobotRuntime
from node.live_state import PNG_LONG_SIDE
from node.live_view import LiveView, parse_address
from sim.runner import run
from tests.tiny_swarm import tiny_spec


def _get(url: str) -> tuple[int, str, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=10) as response:
            return response.status, response.headers["Content-Type"], response.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.headers["Content-Type"], exc.read()


def _request(url: str, method: str) -> int:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, data=b"{}", method=method), timeout=10) as response:
            return response.status
    except urllib.error.HTTPError as exc:
        return exc.code


@pytest.mark.parametrize(
    "text, address",
    [("8080", ("127.0.0.1", 8080)), ("0.0.0.0:9000", ("0.0.0.0", 9000)), ("[::1]:80", ("::1", 80)),
     ("localhost:0", ("localhost", 0))],
)
def test_addresses_bind_loopback_unless_a_host_is_named(text, address):
    assert parse_address(text) == address


@pytest.mark.parametrize("text", ["", "http", "host:", "70000", ":80", "a:b:80", "8080/x"])
def test_bad_addresses_are_one_line_errors(text):
    with pytest.raises(ValueError, match=r"^--serve .*expected \[HOST:\]PORT"):
        parse_address(text)


def test_the_cli_reports_a_bad_or_busy_address_in_one_line(tmp_path):
    for address, message in (("nonsense", "expected [HOST:]PORT"), (None, "cannot serve the live view")):
        with LiveView() as busy:  # a port someone already serves on
            port = address or str(busy.url.rsplit(":", 1)[1].strip("/"))
            result = CliRunner().invoke(app, ["sim", "thesis-1", "--out", str(tmp_path), "--serve", port])
        assert result.exit_code == 2
        assert result.output.startswith("error: ") and message in result.output and result.output.count("\n") == 1


def test_the_state_after_a_run_is_the_runs_own_result_and_maps_render(tmp_path):
    with LiveView(title="tiny").start() as view:
        result = run(tiny_spec(tmp_path, robots=3), seed=1, view=view)
        view.finish()
        status, kind, body = _get(view.url + "state.json")
        assert status == 200 and kind == "application/json"
        state = json.loads(body)
        assert state["finished"] and state["progress"] == {"done": 300, "total": 300}
        (run_state,) = state["runs"]
        assert run_state["title"] == "tiny seed 1" and run_state["finished"] and run_state["step"] == 300
        assert [r["name"] for r in run_state["robots"]] == [r.name for r in result.robots]
        decisions = sum(len(r.protocol["decisions"]) for r in result.robots)
        assert decisions >= 2 and run_state["decisions_total"] == decisions
        shown = run_state["decisions"]
        assert [d["stamp"] for d in shown] == sorted(d["stamp"] for d in shown)
        assert all(d["accepted"] == (d["rmsd"] is None or d["rmsd"] >= 8.0) for d in shown)
        for robot, robot_state in zip(result.robots, run_state["robots"]):
            assert robot_state["protocol"]["accepted"] == robot.protocol["accepted"]
            assert robot_state["trajectory"][-1] == pytest.approx(robot.estimate.poses[-1, :2], abs=1e-3)
            for kind, image in (("local", robot.local_map), ("global", robot.global_map)):
                status, content, png = _get(view.url + robot_state["maps"][kind])
                assert status == 200 and content == "image/png"
                bgr = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
                scale = bgr.shape[1] // image.width  # whole cells, upscaled to PNG_LONG_SIDE
                assert bgr.shape[1] == image.width * scale and scale * max(image.width, image.height) >= PNG_LONG_SIDE
                cells = bgr[: image.height * scale : scale, :: scale]
                same = (cells == image.pixels[..., None]).all(axis=2)  # the map's own grey, cell for cell ...
                assert 0.9 < same.mean() < 1.0  # ... except under the trajectory drawn in colour


def test_a_swarm_replay_shows_its_robots_and_ends_finished(tmp_path):
    from sim.record import Recording
    from sim.replay import replay

    spec = tiny_spec(tmp_path, steps=150)
    recording = Recording(spec, tmp_path / "rec")
    run(spec, 1, recording)
    recording.close()
    logs = [tmp_path / "rec" / "rvr0.clf", tmp_path / "rec" / "rvr1.clf"]
    with LiveView().start() as view:
        summary = replay(logs, tmp_path / "out", scenario=str(tmp_path / "tiny.yaml"), view=view)
        (state,) = json.loads(_get(view.url + "state.json")[2])["runs"]
    assert state["title"] == "replay of rvr0, rvr1" and state["finished"]
    assert state["step"] == sum(r["scans"] for r in summary["robots"].values()) == 300 and state["unit"] == "scans"
    for robot in state["robots"]:
        assert robot["protocol"]["accepted"] == summary["robots"][robot["name"]]["protocol"]["accepted"]
        assert robot["maps"]["local"] is not None


def test_every_endpoint_is_read_only_and_unknown_ones_are_404():
    with LiveView().start() as view:
        assert view.url.startswith("http://127.0.0.1:")  # loopback unless a host is named
        before = _get(view.url + "state.json")[2]
        for method in ("POST", "PUT", "DELETE", "PATCH"):
            for path in ("", "state.json", "map/0/0/local.png"):
                assert _request(view.url + path, method) == 501
        for path in ("nothing", "map/0/0/local.png", "map/9/9/global.png", "map/0/0/secret.png", "../pyproject.toml"):
            assert _get(view.url + path)[0] == 404
        assert _get(view.url + "state.json")[2] == before
        page = _get(view.url)
        assert page[0] == 200 and page[1].startswith("text/html") and b"state.json" in page[2]


def _signing_settings(tmp_path, scheme: str) -> tuple[dict, list[bytes]]:
    """Protocol settings with a shared HMAC key or an Ed25519 key file, and the byte strings that must never be served."""
    if scheme == "hmac":
        key = "hmac-swarm-secret-5d41402abc4b2a76"
        return {"key": key}, [key.encode()]
    private = Ed25519PrivateKey.generate()
    key_file = tmp_path / "robot-0-private-key.pem"
    pem = private.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    key_file.write_bytes(pem)
    public = private.public_key().public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    settings = {"signing_key_file": str(key_file), "public_keys": {0: base64.b64encode(public).decode()}}
    return settings, [str(key_file).encode(), key_file.name.encode(), pem.splitlines()[1]]


@pytest.mark.parametrize("scheme", ["hmac", "ed25519"])
def test_a_robot_shows_its_drivers_and_scan_rate_and_never_its_keys(tmp_path, scheme):
    from exchange import InProcessBus

    signing, secrets = _signing_settings(tmp_path, scheme)
    config = RobotConfig.model_validate({
        "robot": {"id": 0, "initial_pose": [0.5, 0.5, 0.0]},
        "lidar": {"port": str(tmp_path / "no-x4")},
        "rvr": {"port": str(tmp_path / "no-rvr")},
        "camera": {"mode": "always", "detect_interval_s": 0.1},
        "protocol": {"swarm_ids": [0, 1], **signing},
        "reconnect": {"initial_s": 0.05, "max_s": 0.2},
        "output": {"directory": str(tmp_path / "out")},
    })
    with LiveView(title="robot 0").start() as view, open(tmp_path / "status.txt", "w") as status_stream:
        runtime = RobotRuntime(config, transport=InProcessBus().endpoint(0), view=view)
        robot = threading.Thread(target=runtime.run, kwargs={"duration_s": 1.5, "status_stream": status_stream})
        robot.start()
        body = _get(view.url + "state.json")[2]
        running = json.loads(body)["runs"][0]
        assert not running["finished"] and running["devices"] == {"lidar": False, "rvr": False}
        assert running["scan_rate_hz"] == 0.0 and running["robots"][0]["name"] == "robot 0"
        robot.join(timeout=20)
        responses = [body] + [_get(view.url + path)[2] for path in ("", "state.json", "map/0/0/local.png", "x")]
        assert json.loads(responses[2])["runs"][0]["finished"]
    for response in responses:
        for secret in secrets:
            assert secret not in response
