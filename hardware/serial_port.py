"""What both serial drivers do when they let go of their port."""

from __future__ import annotations

import serial


def send_last_words(ser: serial.SerialBase, goodbye: bytes) -> None:
    """Wake a reader blocked in ``read()``, then send the closing commands if the link still takes them."""
    if hasattr(ser, "cancel_read"):  # POSIX ports
        ser.cancel_read()
    try:
        ser.write(goodbye)
        ser.flush()
    except (serial.SerialException, OSError):
        pass  # the link is gone: nothing more to tell the device
