"""What both serial drivers do with their port: open it, read what it has, let go of it."""

from __future__ import annotations

import threading

import serial


def open_port(url: str, baudrate: int, timeout: float, error: type[Exception], name: str, dtr: bool | None = None) -> serial.SerialBase:
    """The port at ``url`` (a device or a pyserial URL), opened; ``error`` names ``name`` when it cannot be.

    ``dtr``: the line's state from the moment the port opens (pyserial would raise it).
    """
    try:
        ser = serial.serial_for_url(url, do_not_open=True)
        ser.baudrate = baudrate
        ser.timeout = timeout
        if dtr is not None:
            ser.dtr = dtr
        ser.open()
    except (serial.SerialException, OSError, ValueError) as exc:
        raise error(f"cannot open {name} port {url}: {exc}") from exc
    return ser


def read_chunk(ser: serial.SerialBase, closing: threading.Event, error: type[Exception], name: str, url: str) -> bytes | None:
    """What the port has (b"" after a read timeout); None when the driver is closing it under the reader."""
    try:
        return ser.read(ser.in_waiting or 1)
    except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
        if closing.is_set():
            return None
        raise error(f"{name} link lost on {url}: {exc}") from exc


def send_last_words(ser: serial.SerialBase, goodbye: bytes) -> None:
    """Wake a reader blocked in ``read()``, then send the closing commands if the link still takes them."""
    if hasattr(ser, "cancel_read"):  # POSIX ports
        ser.cancel_read()
    try:
        ser.write(goodbye)
        ser.flush()
    except (serial.SerialException, OSError):
        pass  # the link is gone: nothing more to tell the device
