"""Message signatures: one shared HMAC key, or one Ed25519 key pair per robot.

HMAC-SHA256 proves that the sender holds the swarm's key, so any holder can
sign as any robot. Ed25519 proves which robot signed: each robot holds its own
private key, every robot's public key is listed in the swarm's configuration,
and a message is checked against the key listed for its header's source id,
so a robot's stolen key cannot impersonate the others (docs/security.md).
"""

from __future__ import annotations

import base64
import hashlib
import hmac
from pathlib import Path
from typing import Protocol

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import (
    Ed25519PrivateKey,
    Ed25519PublicKey,
)

from exchange.messages import DecodeError

FLAG_HMAC = 0x01
FLAG_ED25519 = 0x02


class Signing(Protocol):
    """A signature scheme: its header flag, its tag size, signing and checking."""

    flag: int
    tag_size: int

    def sign(self, body: bytes) -> bytes: ...

    def verify(self, source_id: int, body: bytes, tag: bytes) -> None:
        """Raise ``DecodeError`` unless ``tag`` is ``source_id``'s signature of ``body``."""


class HmacSigning:
    """HMAC-SHA256 with one key shared by the whole swarm."""

    flag = FLAG_HMAC
    tag_size = hashlib.sha256().digest_size

    def __init__(self, key: bytes | str) -> None:
        self._key = key.encode("utf-8") if isinstance(key, str) else bytes(key)
        if not self._key:
            raise ValueError("an HMAC key must not be empty")

    def sign(self, body: bytes) -> bytes:
        return hmac.new(self._key, body, hashlib.sha256).digest()

    def verify(self, source_id: int, body: bytes, tag: bytes) -> None:
        if not hmac.compare_digest(tag, self.sign(body)):
            raise DecodeError("bad_signature", f"source {source_id}")


class Ed25519Signing:
    """Ed25519: this robot's private key and every robot's public key."""

    flag = FLAG_ED25519
    tag_size = 64

    def __init__(self, private_key: Ed25519PrivateKey, public_keys: dict[int, Ed25519PublicKey]) -> None:
        self._private = private_key
        self._public = dict(public_keys)

    def check_identity(self, robot_id: int) -> None:
        """``ValueError`` unless the private key is the one listed for ``robot_id``."""
        listed = self._public.get(robot_id)
        if listed is None or public_key_text(listed) != public_key_text(self._private):
            raise ValueError(f"protocol.signing_key_file is not the key protocol.public_keys lists for robot {robot_id}")

    def sign(self, body: bytes) -> bytes:
        return self._private.sign(body)

    def verify(self, source_id: int, body: bytes, tag: bytes) -> None:
        public = self._public.get(source_id)
        if public is None:
            raise DecodeError("unknown_key", f"no public key listed for source {source_id}")
        try:
            public.verify(tag, body)
        except InvalidSignature:
            raise DecodeError("bad_signature", f"source {source_id}") from None


def signing_from(key: bytes | str | Signing | None) -> Signing | None:
    """A scheme from what callers pass: None (unsigned), an HMAC key, or a scheme."""
    if key is None or hasattr(key, "verify"):
        return key
    return HmacSigning(key)


def swarm_signing(
    key: str | None, signing_key_file: str | None, public_keys: dict[int, str] | None
) -> Signing | None:
    """The scheme a ``protocol`` section configures; ``ValueError`` (one line) for a half or double one."""
    if signing_key_file is None and public_keys is None:
        return None if key is None else HmacSigning(key)
    if key is not None:
        raise ValueError("protocol.key (one shared HMAC key) and Ed25519 keys exclude each other")
    if signing_key_file is None or not public_keys:
        raise ValueError("Ed25519 signing needs both protocol.signing_key_file and protocol.public_keys")
    parsed = {}
    for robot, text in public_keys.items():
        try:
            parsed[robot] = parse_public_key(text)
        except ValueError as exc:
            raise ValueError(f"protocol.public_keys[{robot}]: {exc}") from None
    return Ed25519Signing(load_private_key(signing_key_file), parsed)


def load_private_key(path: str | Path) -> Ed25519PrivateKey:
    """An Ed25519 private key from a PEM file (``openssl genpkey -algorithm ed25519``); ``ValueError`` if not one."""
    try:
        key = serialization.load_pem_private_key(Path(path).read_bytes(), password=None)
    except (OSError, ValueError, TypeError) as exc:
        raise ValueError(f"cannot read an Ed25519 private key from {path}: {exc}") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise ValueError(f"{path} holds a {type(key).__name__}, not an Ed25519 private key")  # noqa: TRY004 (a config error)
    return key


def parse_public_key(text: str) -> Ed25519PublicKey:
    """An Ed25519 public key from the base64 of its 32 raw bytes (:func:`public_key_text`)."""
    try:
        raw = base64.b64decode(text, validate=True)
        return Ed25519PublicKey.from_public_bytes(raw)
    except ValueError as exc:
        raise ValueError(f"not the base64 of a 32-byte Ed25519 public key: {exc}") from None


def public_key_text(key: Ed25519PrivateKey | Ed25519PublicKey) -> str:
    """The base64 form that ``protocol.public_keys`` lists."""
    public = key.public_key() if isinstance(key, Ed25519PrivateKey) else key
    raw = public.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return base64.b64encode(raw).decode("ascii")
