#!/usr/bin/python3
"""The fiberhand glove as an emulated USB device, for real libusb under umockdev.

umockdev builds a sysfs and /dev tree (UMOCKDEV_DIR) that a program sees
through its preload library (LD_PRELOAD=libumockdev-preload.so.0); the
usbfs ioctls that libusb issues on /dev/bus/usb/001/002 come here over a
socket. This process answers them as the kernel's usbfs would for the
device (README.md beside this file):

- enumeration: sysfs ``descriptors`` (device + configuration descriptor, as
  the kernel caches them), busnum, devnum, speed 12 (full speed);
- control URBs: every SETUP packet goes to the firmware's own control
  handler (firmware/usb, through libfh_usb_x86.so), which also produced the
  descriptors above: one source of truth;
- bulk URBs on endpoints 0x01 / 0x81: bridged to a running fiberhand-fw-sim
  over its TCP socket (the link's byte stream, unchanged);
- claim and release of interface 0 (EBUSY while another process holds it),
  capabilities, discard, reap; ``--unplug-after-bytes N`` pulls the cable
  once N bulk OUT bytes have passed: in-flight URBs end with -ESHUTDOWN,
  later ioctls fail with ENODEV, and the device leaves sysfs.

Runs under Debian's /usr/bin/python3 (python3-gi, gir1.2-umockdev-1.0).
Prints ``UMOCKDEV_DIR=...`` when the device is plugged in; on SIGTERM it
writes its transfer counts as JSON to ``--stats`` and removes the testbed.
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import errno
import json
import shutil
import signal
import socket
import struct
import sys
import threading
from dataclasses import dataclass, field
from typing import Any

import gi

gi.require_version("UMockdev", "1.0")
from gi.repository import GLib, UMockdev  # noqa: E402


def _ioc(direction: int, nr: int, size: int) -> int:
    return direction << 30 | size << 16 | ord("U") << 8 | nr


# linux/usbdevice_fs.h on x86-64 (_IO = 0, _IOW = 1, _IOR = 2 in the direction bits).
SETCONFIGURATION = _ioc(2, 5, 4)
SUBMITURB = _ioc(2, 10, 56)
DISCARDURB = _ioc(0, 11, 0)
REAPURB = _ioc(1, 12, 8)
REAPURBNDELAY = _ioc(1, 13, 8)
CLAIMINTERFACE = _ioc(2, 15, 4)
RELEASEINTERFACE = _ioc(2, 16, 4)
CLEAR_HALT = _ioc(2, 21, 4)
GET_CAPABILITIES = _ioc(2, 26, 4)
CAP_ZERO_PACKET = 0x01
CAP_BULK_CONTINUATION = 0x02
CAP_NO_PACKET_SIZE_LIM = 0x04
CAP_REAP_AFTER_DISCONNECT = 0x10
URB_TYPE_CONTROL = 2
URB_TYPE_BULK = 3
# struct usbdevfs_urb: type u8 @0, endpoint u8 @1, status i32 @4, flags u32 @8,
# buffer ptr @16, buffer_length i32 @24, actual_length i32 @28; 56 bytes.
URB_BYTES = 56
BUS, DEVNUM = 1, 2
DEVNODE = f"/dev/bus/usb/{BUS:03d}/{DEVNUM:03d}"
SYSPATH = "/sys/devices/pci0000:00/usb1/1-1"
WAIT_S = 0.05  # a reap with nothing done waits this long before EAGAIN (no busy loop)


class Firmware:
    """firmware/usb's control handler (libfh_usb_x86.so) and the device state."""

    def __init__(self, lib: str, serial: str) -> None:
        self._lib = ctypes.CDLL(lib)
        self._lib.fh_usb_control.restype = ctypes.c_int
        self._lib.fh_usb_control.argtypes = [ctypes.c_char_p, ctypes.c_char_p,
                                             ctypes.POINTER(ctypes.c_uint8),
                                             ctypes.POINTER(ctypes.c_uint8),
                                             ctypes.c_char_p, ctypes.c_size_t]
        self._serial = serial.encode()
        # The kernel has addressed and configured the device before usbfs sees it.
        self.address = ctypes.c_uint8(0)
        self.configuration = ctypes.c_uint8(0)
        assert self.setup(bytes([0x00, 0x05, DEVNUM, 0, 0, 0, 0, 0])) == b""
        assert self.setup(bytes([0x00, 0x09, 1, 0, 0, 0, 0, 0])) == b""

    def setup(self, packet: bytes) -> bytes | None:
        """The data stage for one SETUP packet, or None for a STALL."""
        out = ctypes.create_string_buffer(256)
        n = self._lib.fh_usb_control(packet, self._serial, ctypes.byref(self.address),
                                     ctypes.byref(self.configuration), out, len(out))
        return None if n < 0 else out.raw[:n]

    def descriptor(self, kind: int, length: int = 0xFFFF) -> bytes:
        data = self.setup(struct.pack("<BBHHH", 0x80, 0x06, kind << 8, 0, length))
        assert data is not None, f"the firmware stalls descriptor {kind}"
        return data


@dataclass
class Urb:
    urb: Any  # UMockdev.IoctlData of the client's struct usbdevfs_urb
    buffer: Any  # UMockdev.IoctlData of its buffer (None when empty)
    kind: int
    endpoint: int
    length: int
    status: int = 0
    actual: int = 0

    def finish(self, status: int, data: bytes = b"", actual: int | None = None) -> None:
        if data:
            self.buffer.update(0, list(data))
        self.status = status
        self.actual = len(data) if actual is None else actual
        self.urb.update(4, list(struct.pack("<i", status)))
        self.urb.update(28, list(struct.pack("<i", self.actual)))


@dataclass
class ClientState:
    done: collections.deque[Urb] = field(default_factory=collections.deque)


class Device(UMockdev.IoctlBase):
    """usbfs for one device; ioctls arrive on umockdev's worker thread."""

    def __init__(self, firmware: Firmware, link: socket.socket, unplug_after: int | None,
                 testbed: UMockdev.Testbed) -> None:
        super().__init__()
        self.fw = firmware
        self.link = link
        self.testbed = testbed
        self.unplug_after = unplug_after
        self.cond = threading.Condition()
        self.in_bytes = bytearray()  # from the device (TCP), not yet in an IN URB
        self.pending_in: collections.deque[tuple[ClientState, Urb]] = collections.deque()
        self.clients: dict[Any, ClientState] = {}
        self.claimed_by: Any = None
        self.unplugged = False
        self.stats = collections.Counter[str]()
        threading.Thread(target=self._receive, daemon=True).start()

    # -------------------------------------------------------------- the link
    def _receive(self) -> None:
        while True:
            try:
                data = self.link.recv(65536)
            except OSError:
                data = b""
            with self.cond:
                if not data:  # the device process is gone: as if unplugged
                    self._unplug()
                    return
                self.in_bytes += data
                self.cond.notify_all()

    def _service(self) -> None:
        """Fill waiting IN URBs from the device's bytes (caller holds cond)."""
        while self.pending_in and self.in_bytes:
            state, urb = self.pending_in.popleft()
            chunk = bytes(self.in_bytes[: urb.length])
            del self.in_bytes[: len(chunk)]
            urb.finish(0, chunk)
            self.stats["bulk_in_transfers"] += 1
            self.stats["bulk_in_bytes"] += len(chunk)
            self.stats["frames_in"] += chunk.count(0)
            state.done.append(urb)

    def _unplug(self) -> None:
        if self.unplugged:
            return
        self.unplugged = True
        self.stats["unplugged"] = 1
        while self.pending_in:
            state, urb = self.pending_in.popleft()
            urb.finish(-errno.ESHUTDOWN)
            state.done.append(urb)
        self.cond.notify_all()
        GLib.idle_add(self._leave_sysfs)

    def _leave_sysfs(self) -> bool:
        self.testbed.remove_device(SYSPATH)  # sends the "remove" uevent too
        return False

    # -------------------------------------------------------------- usbfs
    def _sweep(self) -> None:
        """Forget processes that closed the device or exited: the kernel drops their
        claims and URBs (caller holds cond)."""
        for client in [c for c in self.clients if not c.get_connected()]:
            state = self.clients.pop(client)
            self.pending_in = collections.deque(p for p in self.pending_in if p[0] is not state)
            if self.claimed_by is client:
                self.claimed_by = None

    def do_handle_ioctl(self, client: UMockdev.IoctlClient) -> bool:
        request = client.get_request()
        arg = client.get_arg()
        with self.cond:
            self._sweep()
            state = self.clients.setdefault(client, ClientState())
            if request in (REAPURB, REAPURBNDELAY):
                self._reap(client, state, arg)
                return True
            if self.unplugged:
                client.complete(-1, errno.ENODEV)
                return True
            if request == GET_CAPABILITIES:
                caps = (CAP_ZERO_PACKET | CAP_BULK_CONTINUATION | CAP_NO_PACKET_SIZE_LIM
                        | CAP_REAP_AFTER_DISCONNECT)
                arg.resolve(0, 4).update(0, list(struct.pack("<I", caps)))
                client.complete(0, 0)
            elif request in (CLAIMINTERFACE, RELEASEINTERFACE):
                (number,) = struct.unpack("<I", bytes(arg.resolve(0, 4).retrieve()))
                if number != 0:
                    client.complete(-1, errno.ENOENT)
                elif request == RELEASEINTERFACE:
                    if self.claimed_by is client:
                        self.claimed_by = None
                        client.complete(0, 0)
                    else:
                        client.complete(-1, errno.EINVAL)
                elif self.claimed_by not in (None, client):
                    client.complete(-1, errno.EBUSY)
                else:
                    self.claimed_by = client
                    self.stats["claims"] += 1
                    client.complete(0, 0)
            elif request == SETCONFIGURATION:
                (value,) = struct.unpack("<i", bytes(arg.resolve(0, 4).retrieve()))
                ok = self.fw.setup(struct.pack("<BBHHH", 0x00, 0x09, value & 0xFFFF, 0, 0))
                client.complete(*((0, 0) if ok is not None else (-1, errno.EINVAL)))
            elif request == CLEAR_HALT:
                client.complete(0, 0)
            elif request == SUBMITURB:
                self._submit(client, state, arg)
            elif request == DISCARDURB:
                self._discard(client, state, arg)
            else:
                self.stats["unknown_ioctls"] += 1
                print(f"usb-emulator: ioctl {request:#x} not emulated", file=sys.stderr)
                client.complete(-1, errno.ENOTTY)
        return True

    def _submit(self, client: UMockdev.IoctlClient, state: ClientState, arg: Any) -> None:
        urb_data = arg.resolve(0, URB_BYTES)
        raw = bytes(urb_data.retrieve())
        kind, endpoint = raw[0], raw[1]
        (length,) = struct.unpack_from("<i", raw, 24)
        buffer: Any = urb_data.resolve(16, length) if length > 0 else None
        urb = Urb(urb_data, buffer, kind, endpoint, length)
        if kind == URB_TYPE_CONTROL:
            setup = bytes(buffer.retrieve()[:8]) if length >= 8 else b""
            reply = self.fw.setup(setup) if len(setup) == 8 else None
            self.stats["control_transfers"] += 1
            if reply is None:
                urb.finish(-errno.EPIPE)  # STALL
            else:
                if reply:
                    urb.buffer.update(8, list(reply))
                urb.finish(0, actual=len(reply))
            state.done.append(urb)
        elif kind == URB_TYPE_BULK and endpoint in (0x01, 0x81):
            if self.claimed_by not in (None, client):
                client.complete(-1, errno.EBUSY)
                return
            if endpoint == 0x81:
                self.pending_in.append((state, urb))
                self._service()
            else:
                self._bulk_out(state, urb, bytes(buffer.retrieve()) if buffer else b"")
        else:
            client.complete(-1, errno.ENOENT)  # no such endpoint
            return
        client.complete(0, 0)
        self.cond.notify_all()

    def _bulk_out(self, state: ClientState, urb: Urb, data: bytes) -> None:
        sent = self.stats["bulk_out_bytes"]
        cut = self.unplug_after is not None and sent + len(data) >= self.unplug_after
        if cut:
            assert self.unplug_after is not None
            data = data[: self.unplug_after - sent]
        self.link.sendall(data)
        self.stats["bulk_out_transfers"] += 1
        self.stats["bulk_out_bytes"] += len(data)
        self.stats["frames_out"] += data.count(0)
        state.done.append(urb)
        if cut:  # the cable comes out while this transfer is on the wire
            urb.finish(-errno.ESHUTDOWN, actual=len(data))
            self._unplug()
        else:
            urb.finish(0, actual=len(data))

    def _discard(self, client: UMockdev.IoctlClient, state: ClientState, arg: Any) -> None:
        (address,) = struct.unpack("<Q", bytes(arg.retrieve()))
        for i, (owner, urb) in enumerate(self.pending_in):
            if owner is state and urb.urb.client_addr == address:
                del self.pending_in[i]
                urb.finish(-errno.ENOENT)
                state.done.append(urb)
                client.complete(0, 0)
                return
        client.complete(-1, errno.EINVAL)  # already completed

    def _reap(self, client: UMockdev.IoctlClient, state: ClientState, arg: Any) -> None:
        self._service()
        if not state.done and not self.unplugged:
            self.cond.wait(WAIT_S)
            self._service()
        if not state.done:
            client.complete(-1, errno.ENODEV if self.unplugged else errno.EAGAIN)
            return
        urb = state.done.popleft()
        arg.resolve(0, 8).set_ptr(0, urb.urb)
        client.complete(0, 0)


def device_record(fw: Firmware) -> str:
    """The device for Testbed.add_from_string: sysfs and udev as the kernel has them."""
    device = fw.descriptor(1)
    configuration = fw.descriptor(2)
    vendor, product = struct.unpack_from("<HH", device, 8)
    lines = [f"P: {SYSPATH[len('/sys'):]}", f"N: {DEVNODE[len('/dev/'):]}",
             "E: SUBSYSTEM=usb", "E: DEVTYPE=usb_device", "E: DRIVER=usb",
             f"E: BUSNUM={BUS:03d}", f"E: DEVNUM={DEVNUM:03d}", f"E: DEVNAME={DEVNODE}",
             f"E: PRODUCT={vendor:x}/{product:x}/100",
             f"A: busnum={BUS}\\n", f"A: devnum={DEVNUM}\\n", "A: speed=12\\n",
             f"A: idVendor={vendor:04x}\\n", f"A: idProduct={product:04x}\\n",
             f"A: bConfigurationValue={fw.configuration.value}\\n",
             f"A: bNumConfigurations={device[17]}\\n",
             f"H: descriptors={(device + configuration).hex().upper()}"]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--connect", required=True, metavar="HOST:PORT",
                   help="the fiberhand-fw-sim to bridge the bulk endpoints to")
    p.add_argument("--serial", required=True, help="the glove id (the USB serial number)")
    p.add_argument("--lib", required=True, help="libfh_usb_x86.so (firmware build)")
    p.add_argument("--stats", default=None, help="write transfer counts (JSON) here on exit")
    p.add_argument("--unplug-after-bytes", type=int, default=None, metavar="N",
                   help="pull the cable once N bulk OUT bytes have gone to the device")
    args = p.parse_args(argv)
    host, _, port = args.connect.rpartition(":")
    link = socket.create_connection((host, int(port)))
    fw = Firmware(args.lib, args.serial)
    testbed = UMockdev.Testbed.new()
    device = Device(fw, link, args.unplug_after_bytes, testbed)
    # The handler first, so the node answers as soon as it appears.
    assert testbed.attach_ioctl(DEVNODE, device)
    testbed.add_from_string(device_record(fw))
    loop = GLib.MainLoop()
    GLib.unix_signal_add(GLib.PRIORITY_DEFAULT, signal.SIGTERM, loop.quit)
    GLib.unix_signal_add(GLib.PRIORITY_DEFAULT, signal.SIGINT, loop.quit)
    print(f"UMOCKDEV_DIR={testbed.get_root_dir()}", flush=True)
    loop.run()
    if args.stats:
        with device.cond, open(args.stats, "w") as f:
            json.dump(dict(device.stats), f, sort_keys=True)
    link.close()
    shutil.rmtree(testbed.get_root_dir(), ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
