"""USB: the real `fiberhand device --usb` over real libusb, through the emulated
device of hil_tests/usb_emulator/ (umockdev; descriptors and control replies
from the firmware's code, bulk endpoints bridged to fiberhand-fw-sim),
against the same commands over TCP; libusb's own parsers as the oracle of
the descriptors; and the errors a person sees.

umockdev is not optional here: ``make test`` installs it, and without it
these tests fail saying so (they never skip).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import usb1

from fiberhand.device import calibration_record
from fiberhand.device import usb as usb_link
from fiberhand.device.simdevice import SimDevice
from fiberhand.device.usb import UsbError, UsbLink, UsbSelector
from fiberhand.firmware.replay import firmware_binary
from fiberhand.glove import load_glove
from fiberhand.handmodel import scale_hand
from fiberhand.registration import build_tunnel_tables
from fiberhand.simulator._synthetic import short_session
from fiberhand.simulator.sensor import ErrorModel

GLOVE_ID = "FH-L1-0007"
STATION_KEY = bytes(range(11, 43))
REPO = Path(__file__).resolve().parents[3]
EMULATOR = REPO / "hil_tests" / "usb_emulator" / "usb_emulator.py"
SYSTEM_PYTHON = "/usr/bin/python3"  # Debian's, where python3-gi lives
PRELOAD = "libumockdev-preload.so.0"
FIBERHAND = [sys.executable, "-m", "fiberhand"]
MS_OS_20_UUID = uuid.UUID("D8DD60DF-4589-4CC7-9CD2-659D9E648A9F")


def _require_umockdev() -> None:
    probe = subprocess.run(
        [SYSTEM_PYTHON, "-c", "import gi; gi.require_version('UMockdev', '1.0'); "
         "from gi.repository import UMockdev"], capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.fail("umockdev for /usr/bin/python3 is missing (Debian umockdev, "
                    "gir1.2-umockdev-1.0, python3-gi, libusb-1.0-0; `make test` installs "
                    f"them): {probe.stderr.strip()[-300:]}")


class Sim(SimDevice):
    """The x86 device for GLOVE_ID provisioned with STATION_KEY, whose key file is ``key``."""

    def __init__(self, flash: Path) -> None:
        super().__init__(flash, GLOVE_ID, STATION_KEY)
        self.key = flash.with_suffix(".key")
        self.key.write_text(STATION_KEY.hex())


class Emulator:
    """The emulated USB device in front of a Sim; ``env`` runs a program against it."""

    def __init__(self, sim: Sim, stats: Path, unplug_after: int | None = None) -> None:
        _require_umockdev()
        cmd = [SYSTEM_PYTHON, str(EMULATOR), "--connect", sim.address, "--serial", GLOVE_ID,
               "--lib", str(firmware_binary("libfh_usb_x86.so")), "--stats", str(stats)]
        if unplug_after is not None:
            cmd += ["--unplug-after-bytes", str(unplug_after)]
        self.stats_path = stats
        self.key = sim.key
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        assert line.startswith("UMOCKDEV_DIR="), f"emulator did not start: {line!r}"
        self.env = {**os.environ, "UMOCKDEV_DIR": line.strip().split("=", 1)[1],
                    "LD_PRELOAD": PRELOAD}

    def stop(self) -> dict[str, int]:
        self.proc.send_signal(signal.SIGTERM)
        assert self.proc.wait(timeout=10) == 0
        stats: dict[str, int] = json.loads(self.stats_path.read_text())
        return stats


@pytest.fixture
def usb_device(tmp_path: Path) -> Iterator[Emulator]:
    sim = Sim(tmp_path / "usb-flash.bin")
    emulator = Emulator(sim, tmp_path / "usb-stats.json")
    yield emulator
    if emulator.proc.poll() is None:
        emulator.stop()
    sim.stop()


def fiberhand(args: list[str],
              env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(FIBERHAND + args, capture_output=True, text=True, env=env,
                          cwd=REPO / "host", timeout=300)


@pytest.mark.emulator
def test_device_commands_over_emulated_usb_equal_tcp(tmp_path: Path,
                                                     usb_device: Emulator) -> None:
    glove = load_glove()
    tables = build_tunnel_tables(glove, 3)
    _, session = short_session(tmp_path / "s.mcap", ErrorModel(), 1.0, 21)
    meta = session.metadata
    calib = tmp_path / "calib.pb"
    calib.write_bytes(calibration_record(GLOVE_ID, tables,
                                         scale_hand(meta.hand_length_mm, meta.hand_breadth_mm),
                                         glove.hub.placement, meta.hand_length_mm,
                                         meta.hand_breadth_mm))

    def run_all(where: list[str], tag: str, env: dict[str, str] | None, key: Path) -> list[str]:
        outs = []
        for action in (["info"],
                       ["--quiet", "write-calib", str(calib), "--station-key", str(key)],
                       ["verify", str(calib)],
                       ["read-calib", str(tmp_path / f"{tag}.pb")],
                       ["--quiet", "replay", str(tmp_path / "s.mcap"), "--out",
                        str(tmp_path / f"{tag}.npz")]):
            r = fiberhand(["device", *where, *action], env)
            assert r.returncode == 0, f"{tag} {action}: {r.stderr}"
            # Paths and the link's own counts differ between the runs; the rest must not.
            outs.append(r.stdout.replace(tag, "X").split("; link:")[0])
        return outs

    over_usb = run_all(["--usb", "1209:0001"], "usb", usb_device.env, usb_device.key)
    stats = usb_device.stop()
    sim = Sim(tmp_path / "tcp-flash.bin")
    try:
        over_tcp = run_all(["--port", f"socket://{sim.address}"], "tcp", None, sim.key)
    finally:
        sim.stop()

    assert over_usb == over_tcp
    assert f"glove {GLOVE_ID}" in over_usb[0] and "verified" in over_usb[1]
    assert (tmp_path / "usb.pb").read_bytes() == calib.read_bytes() == (
        tmp_path / "tcp.pb").read_bytes()
    usb, tcp = np.load(tmp_path / "usb.npz"), np.load(tmp_path / "tcp.npz")
    assert sorted(usb.files) == sorted(tcp.files)
    for name in usb.files:
        np.testing.assert_array_equal(usb[name], tcp[name], err_msg=name)
    frames = int(session.has_wavelengths.sum())
    assert usb["theta"].shape[0] == frames and bool(usb["solved"].any())
    # What moved over the emulated USB: every command and reply frame crossed the
    # bulk endpoints, enumeration and strings the control endpoint.
    print(f"\nemulated USB: {stats}; replay frames {frames}")
    assert stats["frames_out"] >= frames + 4 and stats["frames_in"] >= stats["frames_out"]
    assert stats["control_transfers"] >= 5 and stats.get("unknown_ioctls", 0) == 0


# libusb's own parsers read the descriptors over control transfers (ctypes on
# libusb-1.0, independent of fiberhand.device.usb): the BOS descriptor and its
# capabilities, the USB 2.0 Extension, the configuration; then the MS OS 2.0
# vendor request with the code and length the platform capability names.
_LIBUSB_PROBE = r"""
import ctypes, json
import usb1
lib = ctypes.CDLL("libusb-1.0.so.0")
ctx = ctypes.c_void_p()
assert lib.libusb_init(ctypes.byref(ctx)) == 0
lib.libusb_open_device_with_vid_pid.restype = ctypes.c_void_p
handle = ctypes.c_void_p(lib.libusb_open_device_with_vid_pid(ctx, 0x1209, 0x0001))
assert handle.value
class Cap(ctypes.Structure):
    _fields_ = [("bLength", ctypes.c_uint8), ("bDescriptorType", ctypes.c_uint8),
                ("bDevCapabilityType", ctypes.c_uint8)]
class Bos(ctypes.Structure):
    _fields_ = [("bLength", ctypes.c_uint8), ("bDescriptorType", ctypes.c_uint8),
                ("wTotalLength", ctypes.c_uint16), ("bNumDeviceCaps", ctypes.c_uint8),
                ("dev_capability", ctypes.POINTER(Cap) * 8)]
class Usb2Ext(ctypes.Structure):
    _fields_ = [("bLength", ctypes.c_uint8), ("bDescriptorType", ctypes.c_uint8),
                ("bDevCapabilityType", ctypes.c_uint8), ("bmAttributes", ctypes.c_uint32)]
bos = ctypes.POINTER(Bos)()
assert lib.libusb_get_bos_descriptor(handle, ctypes.byref(bos)) == 0
caps = []
for i in range(bos.contents.bNumDeviceCaps):
    cap = bos.contents.dev_capability[i].contents
    raw = ctypes.string_at(ctypes.addressof(cap), cap.bLength)
    caps.append({"type": cap.bDevCapabilityType, "descriptor": cap.bDescriptorType,
                 "bytes": raw.hex()})
    if cap.bDevCapabilityType == 2:
        ext = ctypes.POINTER(Usb2Ext)()
        assert lib.libusb_get_usb_2_0_extension_descriptor(ctx, ctypes.byref(cap),
                                                           ctypes.byref(ext)) == 0
        caps[-1]["bmAttributes"] = ext.contents.bmAttributes
out = {"bos_total": bos.contents.wTotalLength, "caps": caps}
platform = bytes.fromhex(caps[1]["bytes"])
code, length = platform[26], int.from_bytes(platform[24:26], "little")
buf = ctypes.create_string_buffer(length)
n = lib.libusb_control_transfer(handle, 0xC0, code, 0, 7, buf, length, 1000)
out["ms_os_set"] = buf.raw[:n].hex()
out["stall_index_8"] = lib.libusb_control_transfer(handle, 0xC0, code, 0, 8, buf, length, 1000)
lib.libusb_close(handle)
lib.libusb_exit(ctx)
with usb1.USBContext() as c:
    d = c.getByVendorIDAndProductID(0x1209, 0x0001)
    s = next(d.iterSettings())
    out["speed"] = d.getDeviceSpeed()
    out["bcdUSB"] = d.getbcdUSB()
    out["strings"] = [d.getManufacturer(), d.getProduct(), d.getSerialNumber()]
    out["interface"] = [s.getClass(), s.getNumber(), s.getNumEndpoints()]
    out["endpoints"] = [[e.getAddress(), e.getAttributes(), e.getMaxPacketSize()] for e in s]
print(json.dumps(out))
"""


def _parse_ms_os_20(data: bytes) -> dict[str, Any]:
    """The MS OS 2.0 descriptor set by the specification's tables (header, features)."""
    word = lambda at: int.from_bytes(data[at:at + 2], "little")  # noqa: E731
    assert word(0) == 10 and word(2) == 0x00, "set header"
    assert int.from_bytes(data[4:8], "little") == 0x06030000
    assert word(8) == len(data), "wTotalLength"
    found: dict[str, Any] = {}
    at = 10
    while at < len(data):
        length, kind = word(at), word(at + 2)
        assert length >= 4 and at + length <= len(data)
        if kind == 0x03:
            assert length == 20
            found["compatible_id"] = data[at + 4:at + 12].rstrip(b"\x00").decode()
            found["sub_compatible_id"] = data[at + 12:at + 20]
        elif kind == 0x04:
            found["data_type"] = word(at + 4)
            name_length = word(at + 6)
            name = data[at + 8:at + 8 + name_length].decode("utf-16-le")
            data_length = word(at + 8 + name_length)
            value = data[at + 10 + name_length:at + 10 + name_length + data_length]
            assert 10 + name_length + data_length == length
            found[name.rstrip("\x00")] = value.decode("utf-16-le").split("\x00")
        else:
            raise AssertionError(f"unexpected MS OS 2.0 descriptor type {kind}")
        at += length
    return found


@pytest.mark.emulator
def test_libusb_parses_the_descriptors_bos_and_ms_os_20(usb_device: Emulator) -> None:
    r = subprocess.run([sys.executable, "-c", _LIBUSB_PROBE], capture_output=True, text=True,
                       env=usb_device.env, timeout=60)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["bos_total"] == 5 + 7 + 28
    assert [(c["descriptor"], c["type"]) for c in out["caps"]] == [(0x10, 0x02), (0x10, 0x05)]
    assert out["caps"][0]["bmAttributes"] == 0  # no LPM
    platform = bytes.fromhex(out["caps"][1]["bytes"])
    assert len(platform) == 28 and platform[3] == 0
    assert platform[4:20] == MS_OS_20_UUID.bytes_le
    assert int.from_bytes(platform[20:24], "little") == 0x06030000  # Windows 8.1
    ms_os = bytes.fromhex(out["ms_os_set"])
    assert len(ms_os) == int.from_bytes(platform[24:26], "little")
    parsed = _parse_ms_os_20(ms_os)
    assert parsed["compatible_id"] == "WINUSB" and parsed["sub_compatible_id"] == bytes(8)
    assert parsed["data_type"] == 7  # REG_MULTI_SZ
    guids = [g for g in parsed["DeviceInterfaceGUIDs"] if g]
    assert len(guids) == 1 and uuid.UUID(guids[0]).version == 4
    assert out["stall_index_8"] == usb1.ERROR_PIPE  # no alternate enumeration: STALL
    assert out["speed"] == usb1.SPEED_FULL and out["bcdUSB"] == 0x0210
    assert out["strings"] == ["fiberhand", "fiberhand glove link", GLOVE_ID]
    assert out["interface"] == [0xFF, 0, 2]
    assert out["endpoints"] == [[0x01, 0x02, 64], [0x81, 0x02, 64]]


@pytest.mark.emulator
def test_unplugged_mid_write_then_not_found(tmp_path: Path) -> None:
    calib = tmp_path / "calib.pb"
    glove = load_glove()
    calib.write_bytes(calibration_record(GLOVE_ID, build_tunnel_tables(glove, 3),
                                         scale_hand(190.0), glove.hub.placement, 190.0, 85.0))
    sim = Sim(tmp_path / "flash.bin")
    emulator = Emulator(sim, tmp_path / "stats.json", unplug_after=3000)
    try:
        r = fiberhand(["device", "--usb", "1209:0001", "--quiet", "write-calib", str(calib),
                       "--station-key", str(sim.key)], emulator.env)
        assert r.returncode == 2
        assert "was unplugged during a" in r.stderr and "1209:0001" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
        r = fiberhand(["device", "--usb", "1209:0001", "info"], emulator.env)
        assert r.returncode == 2
        assert "no USB device 1209:0001; present: none" in r.stderr, r.stderr
        stats = emulator.stop()
    finally:
        if emulator.proc.poll() is None:
            emulator.proc.kill()
        sim.stop()
    assert stats["unplugged"] == 1 and stats["bulk_out_bytes"] == 3000


@pytest.mark.emulator
def test_busy_interface_and_wrong_serial(usb_device: Emulator) -> None:
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from fiberhand.device.usb import UsbLink; "
         "link = UsbLink('1209:0001'); print('claimed', flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        env=usb_device.env)
    assert holder.stdout is not None and holder.stdin is not None
    try:
        assert holder.stdout.readline().strip() == "claimed"
        r = fiberhand(["device", "--usb", "1209:0001", "info"], usb_device.env)
        assert r.returncode == 2
        assert "interface 0 of 1209:0001 is busy" in r.stderr, r.stderr
    finally:
        holder.kill()  # no release: the emulated kernel drops a dead process's claim
        holder.wait(timeout=30)
    assert fiberhand(["device", "--usb", "1209:0001", "info"], usb_device.env).returncode == 0
    r = fiberhand(["device", "--usb", "1209:0001:FH-L1-9999", "info"], usb_device.env)
    assert r.returncode == 2
    assert (f"no USB device 1209:0001 (serial FH-L1-9999); present: 1209:0001 (serial "
            f"{GLOVE_ID})") in r.stderr, r.stderr
    r = fiberhand(["device", "--usb", "1209:0001", "--port", "socket://127.0.0.1:1", "info"])
    assert r.returncode == 2 and "not allowed with argument" in r.stderr


def test_selector_parsing() -> None:
    assert UsbSelector.parse("1209:0001") == UsbSelector(0x1209, 0x0001, None)
    assert UsbSelector.parse("1209:1:FH-L1-0007:x") == UsbSelector(0x1209, 1, "FH-L1-0007:x")
    assert str(UsbSelector(0x1209, 1, "A")) == "1209:0001 (serial A)"
    for bad in ("1209", "1209:", "12345:0001", "zz:0001", ""):
        with pytest.raises(ValueError, match="VID:PID"):
            UsbSelector.parse(bad)


class _FakeDevice:
    def __init__(self, error: type[usb1.USBError]) -> None:
        self.error = error

    def getVendorID(self) -> int:  # noqa: N802 (libusb1's names)
        return 0x1209

    def getProductID(self) -> int:  # noqa: N802
        return 0x0001

    def getBusNumber(self) -> int:  # noqa: N802
        return 3

    def getDeviceAddress(self) -> int:  # noqa: N802
        return 9

    def open(self) -> Any:
        raise self.error(self.error.value)


def test_permission_denied_says_what_to_do(monkeypatch: pytest.MonkeyPatch) -> None:
    """As root the emulated node cannot refuse an open, so libusb's error is injected."""

    class Context:
        def open(self) -> None: ...

        def close(self) -> None: ...

        def getDeviceIterator(self, skip_on_error: bool = False) -> list[Any]:  # noqa: N802
            return [_FakeDevice(usb1.USBErrorAccess)]

    monkeypatch.setattr(usb_link.usb1, "USBContext", Context)
    with pytest.raises(UsbError, match=r"permission denied opening 1209:0001 at bus 3 address 9 "
                                       r"\(/dev/bus/usb/003/009\): run as root or add a udev rule"):
        UsbLink("1209:0001")
