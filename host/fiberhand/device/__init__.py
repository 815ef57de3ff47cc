"""The host's side of the device link (DESIGN.md "Device link and calibration store").

`framing`: frames on the link's byte stream (COBS, CRC-32, sequence numbers),
the layout of firmware/link/frame.hpp. `calibration`: the calibration record
the device stores (proto CalibrationRecord). `client`: `DeviceClient`, the
commands with retries (at most once, by the device's reply cache) and
streaming. `unlock`: the station's side of the factory unlock (station key ->
per-device secret -> HMAC answer to the device's challenge;
firmware/README.md "Factory unlock").
"""

from fiberhand.device.calibration import (
    Provenance,
    calibration_record,
    glove_id_bytes,
    with_user_part,
)
from fiberhand.device.framing import (
    MAX_PAYLOAD,
    Frame,
    FrameReader,
    LinkCounters,
    encode_frame,
)

__all__ = ["MAX_PAYLOAD", "Frame", "FrameReader", "LinkCounters", "Provenance",
           "calibration_record", "encode_frame", "glove_id_bytes", "with_user_part"]
