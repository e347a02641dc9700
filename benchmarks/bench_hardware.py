"""Driver decoding cost: X4 revolutions and RVR odometry notifications per second of CPU.

    python benchmarks/bench_hardware.py [--revolutions 2000] [--live-seconds 5]

1. X4 parser + revolution assembler on pre-encoded packets (500 samples a revolution,
   40 per packet, as an X4 at 10 Hz sends): scans/s decoded and CPU per scan, also as
   a share of one core at 10 Hz.
2. RVR parser + odometry decoder on locator/quaternion notifications.
3. Live: the driver reading a fake X4 (a separate process, on a pty) at 10 Hz; CPU of
   the reading process only, so the fake's own cost is not counted.
4. OAK-D detection on the host: red pixels, the largest blob and its position from an
   aligned 640×400 depth frame, per frame, also as a share of one core at the camera's 10 fps.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hardware import rvr
from hardware.ydlidar import (
    RevolutionAssembler,
    ScanPacketParser,
    X4Config,
    YdlidarX4,
    encode_scan_packet,
)

ROOT = Path(__file__).resolve().parents[1]


def x4_stream(revolutions: int, samples: int = 500, per_packet: int = 40) -> bytes:
    rng = np.random.default_rng(0)
    raw = np.arange(samples) * (360.0 / samples)
    out = bytearray()
    for _ in range(revolutions):
        d = rng.uniform(200.0, 8000.0, samples)
        out += encode_scan_packet(True, raw[0], raw[0], d[:1], 10.0)
        for i in range(1, samples, per_packet):
            j = min(i + per_packet, samples)
            out += encode_scan_packet(False, raw[i], raw[j - 1], d[i:j])
    out += encode_scan_packet(True, 0.0, 0.0, [1000.0], 10.0)  # closes the last revolution
    return bytes(out)


def bench_x4(revolutions: int) -> None:
    data = x4_stream(revolutions)
    parser, assembler = ScanPacketParser(), RevolutionAssembler(X4Config())
    chunk = 256  # a typical USB-serial read
    scans = 0
    t0 = time.process_time()
    for i in range(0, len(data), chunk):
        for packet in parser.feed(data[i : i + chunk]):
            scans += assembler.add(packet, 0.0) is not None
    cpu = time.process_time() - t0
    per_scan = cpu / scans
    print(f"X4 decode: {scans} scans in {cpu:.2f} s CPU -> {scans / cpu:.0f} scans/s, "
          f"{per_scan * 1e3:.3f} ms/scan = {per_scan / 0.1:.1%} of one core at 10 Hz")


def bench_rvr(samples: int) -> None:
    notes = bytearray()
    for k in range(samples):
        yaw = 0.001 * k
        for service, values in ((rvr.QUATERNION, (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))),
                                (rvr.LOCATOR, (0.001 * k, 0.002 * k))):
            payload = bytes([service.token]) + service.encode(values)
            notes += rvr.RvrPacket(0x18, 0x3D, 0xFF, payload, 0x08, None, 0x12).encode()
    parser, decoder = rvr.RvrPacketParser(), rvr.OdometryDecoder()
    t0 = time.process_time()
    n = 0
    for i in range(0, len(notes), 128):
        for packet in parser.feed(bytes(notes[i : i + 128])):
            n += decoder.add(packet, 0.0) is not None
    cpu = time.process_time() - t0
    print(f"RVR decode: {n} odometry samples in {cpu:.2f} s CPU -> {n / cpu:.0f} samples/s, "
          f"{cpu / n * 1e6:.1f} us/sample = {cpu / n / 0.05:.2%} of one core at 20 Hz")


def bench_live(seconds: float) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        link = str(Path(tmp) / "x4")
        fake = subprocess.Popen([sys.executable, "-m", "hardware.fakes", "x4", "--link", link],
                                cwd=ROOT, stdout=subprocess.PIPE, text=True)
        try:
            fake.stdout.readline()
            with YdlidarX4(X4Config(port=link, motor_spinup_s=0.0)) as lidar:
                scans = lidar.scans()
                next(scans)
                t0, c0, n = time.monotonic(), time.process_time(), 0
                for _ in scans:
                    n += 1
                    if time.monotonic() - t0 > seconds:
                        break
                wall, cpu = time.monotonic() - t0, time.process_time() - c0
                stats = lidar.stats
        finally:
            fake.terminate()
            fake.wait()
    print(f"X4 live over a pty: {n} scans in {wall:.1f} s ({n / wall:.1f} Hz), driver CPU {cpu / wall:.1%} of one core, "
          f"{cpu / n * 1e3:.2f} ms/scan; bad checksums {stats.bad_checksums}, discarded {stats.discarded_bytes} B")


def bench_detector(frames: int) -> None:
    from hardware.oakd import DetectorConfig, detect  # depthai loads here only

    rng = np.random.default_rng(0)
    colour = rng.integers(0, 120, (400, 640, 3), dtype=np.uint8)
    colour[180:230, 380:450] = (0, 0, 255)  # a robot's LEDs, 3500 px
    depth = rng.integers(300, 4000, (400, 640)).astype(np.uint16)
    depth[rng.random((400, 640)) < 0.2] = 0  # stereo holes
    config = DetectorConfig()
    t0 = time.process_time()
    sightings = sum(detect(colour, depth, config, 0.0).sighting is not None for _ in range(frames))
    per_frame = (time.process_time() - t0) / frames
    print(f"OAK-D detection with depth: {frames} frames ({sightings} sightings), {per_frame * 1e3:.2f} ms/frame "
          f"= {per_frame / 0.1:.1%} of one core at 10 fps")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--revolutions", type=int, default=2000)
    ap.add_argument("--rvr-samples", type=int, default=20000)
    ap.add_argument("--live-seconds", type=float, default=5.0, help="0 skips the live run")
    ap.add_argument("--detector-frames", type=int, default=300)
    args = ap.parse_args()
    bench_x4(args.revolutions)
    bench_rvr(args.rvr_samples)
    bench_detector(args.detector_frames)
    if args.live_seconds > 0:
        bench_live(args.live_seconds)


if __name__ == "__main__":
    main()
