"""The device over USB: the link's byte stream on the vendor interface's bulk endpoints.

The glove enumerates as ``1209:0001`` (pid.codes' test PID, a placeholder;
firmware/usb/usb_device.hpp) with one vendor-class interface, bulk OUT 0x01
and bulk IN 0x81, 64-byte full-speed packets, and the glove id as its
serial number. `UsbLink` opens it by ``VID:PID[:serial]`` with libusb,
claims the interface and behaves like the pyserial port `DeviceClient`
otherwise uses (``read(n)``, ``write(data)``, ``in_waiting``, ``timeout``,
``close()``), so ``DeviceClient(link=UsbLink("1209:0001"))`` speaks the same
frames over USB as over a serial port or TCP.

libusb through python-libusb1 (``usb1``), not pyusb: it is a thin ctypes
layer over the system's libusb-1.0 with the libusb API as it is (a context
per link, no backend selection), and one exception class per libusb error
(``USBErrorNoDevice``, ``USBErrorAccess``, ``USBErrorBusy``, a
``USBErrorTimeout`` that carries the bytes received before it), which is
what the one-line errors below are made from. It also loads Debian's
libusb-1.0-0, the library the umockdev emulation (hil_tests/usb_emulator/)
runs under.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import usb1

VENDOR_ID = 0x1209
PRODUCT_ID = 0x0001
INTERFACE = 0
ENDPOINT_OUT = 0x01
ENDPOINT_IN = 0x81
#: One bulk IN transfer: a multiple of the 64-byte packet, larger than any
#: reply frame (link payload 4 KiB), so a reply usually arrives in one.
READ_BYTES = 8192


class UsbError(OSError):
    """The USB device cannot be opened or went away; the message says what to do."""


@dataclass(frozen=True)
class UsbSelector:
    vendor: int
    product: int
    serial: str | None = None

    @classmethod
    def parse(cls, text: str) -> UsbSelector:
        """``VID:PID[:serial]`` with VID and PID in hex (``1209:0001:FH-L1-0007``)."""
        parts = text.split(":", 2)
        try:
            if len(parts) < 2 or not all(1 <= len(p) <= 4 for p in parts[:2]):
                raise ValueError
            vendor, product = int(parts[0], 16), int(parts[1], 16)
        except ValueError:
            raise ValueError(f"--usb wants VID:PID[:serial] in hex, e.g. "
                             f"{VENDOR_ID:04x}:{PRODUCT_ID:04x}; got {text!r}") from None
        serial = parts[2] if len(parts) == 3 and parts[2] else None
        return cls(vendor, product, serial)

    def __str__(self) -> str:
        text = f"{self.vendor:04x}:{self.product:04x}"
        return f"{text} (serial {self.serial})" if self.serial else text


def _where(device: Any) -> str:
    bus, address = device.getBusNumber(), device.getDeviceAddress()
    return f"bus {bus} address {address} (/dev/bus/usb/{bus:03d}/{address:03d})"


def _serial(device: Any) -> str | None:
    """The device's serial number, or None when it cannot be read (no access, no string)."""
    try:
        handle = device.open()
    except usb1.USBError:
        return None
    try:
        serial = handle.getSerialNumber()
    except usb1.USBError:
        return None
    finally:
        handle.close()
    return str(serial) if serial is not None else None


class UsbLink:
    """The vendor interface of one device as a byte stream (blocking, like pyserial)."""

    def __init__(self, selector: str | UsbSelector, timeout: float | None = 5.0) -> None:
        self.selector = UsbSelector.parse(selector) if isinstance(selector, str) else selector
        #: seconds a read waits for its first byte; None waits for ever
        self.timeout = timeout
        self._buffer = bytearray()
        self._context = usb1.USBContext()
        self._handle: Any = None
        try:
            self._context.open()
            self._open()
        except BaseException:
            self._context.close()
            raise

    def _open(self) -> None:
        sel = self.selector
        present: list[str] = []
        matches: list[tuple[Any, str | None]] = []
        for device in self._context.getDeviceIterator(skip_on_error=True):
            ids = (device.getVendorID(), device.getProductID())
            if ids != (sel.vendor, sel.product):
                present.append(f"{ids[0]:04x}:{ids[1]:04x}")
                continue
            serial = _serial(device)
            present.append(f"{ids[0]:04x}:{ids[1]:04x} (serial {serial or 'unknown'})")
            if sel.serial is None or serial == sel.serial:
                matches.append((device, serial))
        if not matches:
            listed = ", ".join(present) if present else "none (is it plugged in?)"
            raise UsbError(f"no USB device {sel}; present: {listed}")
        if len(matches) > 1:
            serials = ", ".join(s or "unknown" for _, s in matches)
            raise UsbError(f"{len(matches)} devices match {sel}: add the serial "
                           f"(VID:PID:serial), one of {serials}")
        device, _ = matches[0]
        try:
            self._handle = device.open()
        except usb1.USBErrorAccess:
            raise UsbError(
                f"permission denied opening {sel} at {_where(device)}: run as root or add a "
                f'udev rule, e.g. SUBSYSTEM=="usb", ATTR{{idVendor}}=="{sel.vendor:04x}", '
                f'ATTR{{idProduct}}=="{sel.product:04x}", MODE="0660", GROUP="plugdev"'
            ) from None
        except usb1.USBErrorNoDevice:
            raise UsbError(f"{sel} was unplugged while being opened") from None
        except usb1.USBError as exc:
            raise UsbError(f"cannot open {sel} at {_where(device)}: {exc}") from None
        try:
            self._handle.claimInterface(INTERFACE)
        except usb1.USBErrorBusy:
            self._close_handle()
            raise UsbError(f"interface {INTERFACE} of {sel} is busy: another program "
                           "(another fiberhand?) holds it") from None
        except usb1.USBError as exc:
            self._close_handle()
            raise UsbError(f"cannot claim interface {INTERFACE} of {sel}: {exc}") from None

    def _lost(self, exc: Exception, doing: str) -> UsbError:
        if isinstance(exc, usb1.USBErrorNoDevice):
            return UsbError(f"the USB device {self.selector} was unplugged during a {doing}")
        if isinstance(exc, usb1.USBErrorPipe):
            return UsbError(f"the USB device {self.selector} stalled a {doing}")
        return UsbError(f"USB {doing} to {self.selector} failed: {exc}")

    def _timeout_ms(self, deadline: float | None) -> int:
        if deadline is None:
            return 0  # libusb: no timeout
        return max(1, round(1000 * (deadline - time.monotonic())))

    @property
    def in_waiting(self) -> int:
        """Bytes already received and not yet read."""
        return len(self._buffer)

    def read(self, n: int = 1) -> bytes:
        """Up to ``n`` bytes: returns once it has ``n`` or ``timeout`` has passed."""
        if self._handle is None:
            raise UsbError(f"{self.selector} is closed")
        deadline = None if self.timeout is None else time.monotonic() + self.timeout
        while len(self._buffer) < n:
            if deadline is not None and time.monotonic() >= deadline:
                break
            try:
                self._buffer += self._handle.bulkRead(ENDPOINT_IN, READ_BYTES,
                                                      self._timeout_ms(deadline))
            except usb1.USBErrorTimeout as exc:
                self._buffer += exc.received or b""  # what came before the timeout
                break
            except usb1.USBError as exc:
                raise self._lost(exc, "read") from None
        out = bytes(self._buffer[:n])
        del self._buffer[:n]
        return out

    def write(self, data: bytes) -> int:
        if self._handle is None:
            raise UsbError(f"{self.selector} is closed")
        deadline = None if self.timeout is None else time.monotonic() + self.timeout
        try:
            sent = self._handle.bulkWrite(ENDPOINT_OUT, bytes(data), self._timeout_ms(deadline))
        except usb1.USBErrorTimeout as exc:
            raise UsbError(f"USB write to {self.selector} timed out after {exc.transferred} "
                           f"of {len(data)} bytes") from None
        except usb1.USBError as exc:
            raise self._lost(exc, "write") from None
        return int(sent)

    def _close_handle(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def close(self) -> None:
        if self._handle is not None:
            try:
                self._handle.releaseInterface(INTERFACE)
            except usb1.USBError:
                pass  # unplugged: nothing left to release
            self._close_handle()
        self._context.close()

    def __enter__(self) -> UsbLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
