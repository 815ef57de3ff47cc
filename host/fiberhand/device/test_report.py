"""`device info` and `device log` in words, and an older firmware's replies: fields
it does not send read as "unknown", a command it lacks is refused in words."""

from __future__ import annotations

from typing import Any, cast

import pytest

from fiberhand.device import report
from fiberhand.device.framing import FrameReader, encode_frame
from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb


def old_info() -> Any:
    """What firmware 0.1.0 sent: only DeviceInfo's first seven fields."""
    return pb.DeviceInfo(hardware_version="FH-MCU rev A", firmware_version="0.1.0",
                         glove_id=b"FH-L1-0042".ljust(16, b"\x00"),
                         handedness=pb.HANDEDNESS_LEFT, build_id="x86-sim",
                         calibration_schema=1, link_max_payload=4096)


def test_an_older_firmwares_info_says_unknown_for_what_it_does_not_send() -> None:
    lines = report.info_lines(old_info())
    assert lines[0] == "glove FH-L1-0042 (left)"
    assert "firmware 0.1.0, build x86-sim" in lines
    assert "calibration: unknown (this firmware does not report it)" in lines
    assert "boot unknown (as the event log counts them)" in lines
    assert not any("factory" in line for line in lines)
    bare = report.info_lines(pb.DeviceInfo())
    assert bare[:3] == ["glove unknown (unknown)", "hardware unknown",
                        "firmware unknown, build unknown"]


def test_info_in_words_for_each_calibration_state() -> None:
    digest = bytes(range(32))
    loaded = pb.DeviceInfo(calibration_state=pb.CALIBRATION_STATE_LOADED, calibration_sequence=3,
                           calibration_bytes=18400, calibration_sha256=digest,
                           factory_sha256=bytes(32), boot=7)
    lines = report.info_lines(loaded)
    assert f"calibration: loaded, sequence 3, 18400 bytes, sha256 {digest.hex()}" in lines
    assert f"factory part sha256 {bytes(32).hex()}" in lines
    assert "boot 7 (as the event log counts them)" in lines
    empty = report.info_lines(pb.DeviceInfo(calibration_state=pb.CALIBRATION_STATE_EMPTY))
    assert "calibration: none" in empty
    unusable = report.info_lines(pb.DeviceInfo(calibration_state=pb.CALIBRATION_STATE_UNUSABLE,
                                               calibration_sequence=2, calibration_bytes=10))
    assert ("calibration: stored but unusable by this firmware, sequence 2, 10 bytes, "
            "sha256 unknown") in unusable
    assert any("device log" in line for line in unusable)
    # The stored record's own digest: verified, a record from before digests (still
    # used), one that fails; an older firmware (0) says unknown; a newer value its number.
    for value, words in ((pb.CALIBRATION_INTEGRITY_VERIFIED, "digest verified"),
                         (pb.CALIBRATION_INTEGRITY_NO_DIGEST, "no digest (a record stored "
                          "before records carried one; still in use)"),
                         (pb.CALIBRATION_INTEGRITY_MISMATCH, "digest does not match the "
                          "stored bytes (the record is not used)"),
                         (0, "unknown"), (7, "integrity 7")):
        info = pb.DeviceInfo(calibration_state=pb.CALIBRATION_STATE_LOADED,
                             calibration_integrity=cast(Any, value))
        assert f"calibration record digest: {words}" in report.info_lines(info)
    assert not any("record digest" in line for line in empty)
    # A state a newer firmware may add: its number, not an exception.
    assert "calibration: state 9, sequence 0, 0 bytes, sha256 unknown" in report.info_lines(
        pb.DeviceInfo(calibration_state=cast(Any, 9)))


def test_event_lines() -> None:
    refused = pb.DeviceEvent(sequence=12, boot=3, uptime_ms=61_250,
                             kind=pb.EVENT_CALIBRATION_REFUSED, error=pb.ERROR_LOCKED,
                             message="factory calibration is write-protected",
                             calibration_bytes=100, calibration_sha256_prefix=bytes([0xab] * 16))
    assert report.event_line(refused) == (
        "    12  boot 3         61.250 s  calibration refused (ERROR_LOCKED): factory calibration "
        f"is write-protected; 100 bytes, sha256 {'ab' * 16}...")
    failed = pb.DeviceEvent(sequence=1, boot=1, uptime_ms=3_723_004, kind=pb.EVENT_UNLOCK_FAILED,
                            error=pb.ERROR_UNLOCK_FAILED, unlock_failures=2)
    line = report.event_line(failed)
    assert "1:02:03.004" in line and "2 of 5 wrong answers this boot" in line
    assert "event 42" in report.event_line(pb.DeviceEvent(sequence=2, kind=cast(Any, 42)))
    assert "error 99" in report.event_line(pb.DeviceEvent(sequence=3, kind=cast(Any, 3),
                                                        error=cast(Any, 99)))
    assert report.log_summary(pb.EventLog(), 0) == "this device keeps no event log"
    ram = pb.EventLog(next_sequence=4, first_sequence=1, capacity=10, persistent=False)
    assert "events 1..3 in RAM only" in report.log_summary(ram, 3)


class OldFirmwareLink:
    """A byte link to a firmware 0.1.0 device, in process: GetInfo answered with the
    old fields only, GetLog refused as unknown (as that firmware's Device::handle)."""

    def __init__(self) -> None:
        self.timeout = 0.0
        self._reader = FrameReader()
        self._out = bytearray()
        self._sequence = 0

    @property
    def in_waiting(self) -> int:
        return len(self._out)

    def write(self, data: bytes) -> int:
        for frame in self._reader.feed(bytes(data)):
            c = pb.Command.FromString(frame.payload)
            if c.WhichOneof("kind") == "get_info":
                reply = pb.Reply(id=c.id, info=old_info())
            else:
                reply = pb.Reply(id=c.id, error=pb.ERROR_UNKNOWN_COMMAND, message="unknown command")
            self._out += encode_frame(self._sequence, 2, reply.SerializeToString())
            self._sequence += 1
        return len(data)

    def read(self, n: int) -> bytes:
        data, self._out = bytes(self._out[:n]), self._out[n:]
        return data

    def close(self) -> None:
        pass


def test_the_cli_against_an_older_firmware(monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    import fiberhand.cli as cli

    monkeypatch.setattr(cli, "_usb_link", lambda selector: OldFirmwareLink())
    assert cli.main(["device", "--usb", "1209:0001", "info"]) == 0
    out = capsys.readouterr().out
    assert "calibration: unknown" in out and "firmware 0.1.0, build x86-sim" in out
    assert cli.main(["device", "--usb", "1209:0001", "--timeout", "1", "log"]) == 2
    err = capsys.readouterr().err
    assert "ERROR_UNKNOWN_COMMAND" in err and "this firmware keeps no event log" in err
