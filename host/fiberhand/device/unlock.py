"""The station's side of the factory unlock (firmware/device/unlock.hpp).

A station holds one station key; each device holds only its own secret,
derived from the station key and its glove id when the device is
provisioned, so one device's secret unlocks no other device. To unlock, the
station answers the device's random challenge with
HMAC-SHA256(device secret, "fiberhand-unlock-v1" | glove id | challenge).
"""

from __future__ import annotations

import hashlib
import hmac
from pathlib import Path

from fiberhand.device.calibration import GLOVE_ID_BYTES

SECRET_BYTES = 32
_SECRET_LABEL = b"fiberhand-device-secret-v1"
_UNLOCK_LABEL = b"fiberhand-unlock-v1"


def read_key(path: Path) -> bytes:
    """A key file: 64 hex digits (whitespace ignored); ValueError in words otherwise."""
    try:
        text = "".join(path.read_text().split())
        key = bytes.fromhex(text)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"{path}: not a key file (64 hex digits): {exc}") from exc
    if len(key) != SECRET_BYTES:
        raise ValueError(f"{path}: a key is 32 bytes (64 hex digits), this holds {len(key)}")
    return key


def _glove(glove_id: bytes) -> bytes:
    if len(glove_id) > GLOVE_ID_BYTES:
        raise ValueError(f"glove id longer than {GLOVE_ID_BYTES} bytes")
    return glove_id.ljust(GLOVE_ID_BYTES, b"\x00")


def device_secret(station_key: bytes, glove_id: bytes) -> bytes:
    """The secret a device is provisioned with (fiberhand-fw-sim --secret-file)."""
    return hmac.new(station_key, _SECRET_LABEL + _glove(glove_id), hashlib.sha256).digest()


def unlock_response(secret: bytes, glove_id: bytes, challenge: bytes) -> bytes:
    return hmac.new(secret, _UNLOCK_LABEL + _glove(glove_id) + challenge, hashlib.sha256).digest()
