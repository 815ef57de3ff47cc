"""The device's identity, calibration state and event log in words
(``fiberhand device info`` and ``fiberhand device log``).

Replies from an older firmware lack the newer fields: proto3 reads them as
zero or empty, which these say as "unknown" rather than as a value, and an
enum value this host does not know (a newer firmware's) is shown as its
number, never an exception.
"""

from __future__ import annotations

from typing import Any, cast

UNKNOWN = "unknown"

#: CalibrationState (device.proto) in words; 0 is an older firmware's silence.
CALIBRATION_STATES = {1: "none", 2: "loaded", 3: "stored but unusable by this firmware"}

#: CalibrationIntegrity (device.proto) in words: what the stored record's own digest says.
CALIBRATION_INTEGRITY = {
    1: "digest verified",
    2: "no digest (a record stored before records carried one; still in use)",
    3: "digest does not match the stored bytes (the record is not used)",
}

#: EventKind (device.proto) in words.
EVENT_KINDS = {1: "boot", 2: "calibration written", 3: "calibration refused", 4: "unlocked",
               5: "unlock failed", 6: "reset"}

#: The device refuses challenges after this many wrong answers a boot
#: (firmware/device/unlock.hpp kMaxUnlockFailures).
MAX_UNLOCK_FAILURES = 5


def _text(value: str) -> str:
    return value if value else UNKNOWN


def _error_name(code: int) -> str:
    from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb

    try:
        return str(pb.ErrorCode.Name(cast(Any, code)))
    except ValueError:
        return f"error {code}"


def _calibration_words(state: int, sequence: int, size: int, sha256: bytes) -> str:
    if state == 0:
        return "unknown (this firmware does not report it)"
    words = CALIBRATION_STATES.get(state, f"state {state}")
    if state == 1:
        return words
    parts = [words, f"sequence {sequence}", f"{size} bytes",
             f"sha256 {sha256.hex()}" if sha256 else f"sha256 {UNKNOWN}"]
    return ", ".join(parts)


def integrity_words(value: int) -> str:
    """DeviceInfo.calibration_integrity in words; 0 is an older firmware's (or no record)."""
    return CALIBRATION_INTEGRITY.get(value, f"integrity {value}" if value else UNKNOWN)


def info_lines(info: Any) -> list[str]:
    """Every field of a DeviceInfo, one line each (the glove first)."""
    glove = bytes(info.glove_id).rstrip(b"\x00").decode(errors="replace")
    hand = {1: "right", 2: "left"}.get(info.handedness, UNKNOWN)
    lines = [
        f"glove {_text(glove)} ({hand})",
        f"hardware {_text(info.hardware_version)}",
        f"firmware {_text(info.firmware_version)}, build {_text(info.build_id)}",
        "calibration: " + _calibration_words(info.calibration_state, info.calibration_sequence,
                                             info.calibration_bytes,
                                             bytes(info.calibration_sha256)),
    ]
    if info.calibration_state in (2, 3):
        lines.append(f"calibration record digest: {integrity_words(info.calibration_integrity)}")
    if info.factory_sha256:
        lines.append(f"factory part sha256 {bytes(info.factory_sha256).hex()}")
    if info.calibration_state == 3:
        lines.append("(`fiberhand device log` says why the stored calibration is refused)")
    lines.append(f"calibration schema {info.calibration_schema or UNKNOWN}, link payload "
                 f"{info.link_max_payload or UNKNOWN} bytes")
    lines.append(f"boot {info.boot or UNKNOWN} (as the event log counts them)")
    return lines


def uptime_text(ms: int) -> str:
    """Milliseconds since boot: seconds under an hour, else h:mm:ss.mmm."""
    if ms < 3_600_000:
        return f"{ms / 1000:.3f} s"
    s, milli = divmod(ms, 1000)
    h, rest = divmod(s, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}.{milli:03d}"


def event_line(e: Any) -> str:
    """One DeviceEvent: sequence, boot, uptime, what happened and its details."""
    what = EVENT_KINDS.get(e.kind, f"event {e.kind}")
    if e.error:
        what += f" ({_error_name(e.error)})"
    if e.message:
        what += f": {e.message}"
    details = []
    if e.calibration_sequence:
        details.append(f"sequence {e.calibration_sequence}")
    if e.calibration_bytes:
        details.append(f"{e.calibration_bytes} bytes")
    if e.calibration_sha256_prefix:
        details.append(f"sha256 {bytes(e.calibration_sha256_prefix).hex()}...")
    if e.kind == 5:
        details.append(f"{e.unlock_failures} of {MAX_UNLOCK_FAILURES} wrong answers this boot")
    tail = "; " + ", ".join(details) if details else ""
    return f"{e.sequence:>6}  boot {e.boot:<4} {uptime_text(e.uptime_ms):>13}  {what}{tail}"


def log_summary(log: Any, shown: int) -> str:
    """What the log keeps, after its events (the last EventLog reply's fields)."""
    if not log.capacity:
        return "this device keeps no event log"
    where = ("in flash, kept across power cuts" if log.persistent
             else "in RAM only: lost at every power cut or restart")
    kept = (f"events {log.first_sequence}..{log.next_sequence - 1}"
            if log.next_sequence > log.first_sequence else "no events")
    return (f"{shown} events shown; the device keeps {kept} {where} (a ring of at least "
            f"{log.capacity}; older events are overwritten)")
