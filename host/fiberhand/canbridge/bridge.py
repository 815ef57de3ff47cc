"""The bridge loop: pose frames from any iterable onto a CAN bus, and the bus itself.

`publish` takes PoseFrames from anything that yields them (the device
replaying a recording through `DeviceClient.inject`, or the device's own
stream) and sends each frame's messages; it stops when the source ends or
``stop`` is set. SIGINT and SIGTERM are held while one frame's messages go
out, so an interrupt (KeyboardInterrupt) lands between frames and never
leaves half a frame on the bus. `open_bus` opens a python-can bus for CAN-FD
with errors in words.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import can

from fiberhand.canbridge.codec import PoseEncoder


@dataclass
class BridgeCounters:
    """frames_in: taken from the source; frames_published: every message sent;
    messages_sent; send_errors: messages the bus refused (the rest of that
    frame is not sent: the consumer sees a lost frame); malformed: frames
    the encoder refused (ValueError; skipped)."""

    frames_in: int = 0
    frames_published: int = 0
    messages_sent: int = 0
    send_errors: int = 0
    malformed: int = 0
    last_error: str = ""


def open_bus(interface: str, channel: str | None, fd: bool = True, **config: Any) -> can.BusABC:
    """A python-can bus; raises ValueError naming the interface and the reason."""
    kwargs: dict[str, Any] = {"interface": interface, "fd": fd, **config}
    if channel is not None:
        kwargs["channel"] = channel
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        where = f"{interface} channel {channel}" if channel is not None else interface
        raise ValueError(f"cannot open the CAN bus ({where}): {exc}") from exc


_HELD = {signal.SIGINT, signal.SIGTERM}


def publish(poses: Iterable[Any], bus: can.BusABC, encoder: PoseEncoder, *,
            stop: threading.Event | None = None, realtime: bool = False,
            send_timeout_s: float = 0.1, counters: BridgeCounters | None = None,
            progress: Callable[[BridgeCounters], None] | None = None) -> BridgeCounters:
    """Send every pose of ``poses`` on ``bus``; returns the counters.

    realtime: hold each frame until its t_ns (relative to the first frame)
    has passed on the monotonic clock, as a replayed recording should go out;
    a live stream is already paced by the device. counters: updated in
    place (the caller keeps them when an interrupt ends the loop). progress
    is called after every frame. Never raises for a bus error (counted
    instead); the caller owns the bus and the source and shuts them down.
    """
    counters = counters if counters is not None else BridgeCounters()
    stop = stop or threading.Event()
    start: tuple[float, int] | None = None
    for pose in poses:
        if stop.is_set():
            break
        counters.frames_in += 1
        try:
            messages = encoder.encode(pose)
        except ValueError as exc:
            counters.malformed += 1
            counters.last_error = str(exc)
            continue
        if realtime:
            if start is None:
                start = (time.monotonic(), int(pose.t_ns))
            due = start[0] + (int(pose.t_ns) - start[1]) * 1e-9
            if stop.wait(max(0.0, due - time.monotonic())):
                break
        held = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
        try:
            for msg in messages:
                try:
                    bus.send(msg, timeout=send_timeout_s)
                except can.CanError as exc:
                    counters.send_errors += 1
                    counters.last_error = str(exc)
                    break
                counters.messages_sent += 1
            else:
                counters.frames_published += 1
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
        if progress is not None:
            progress(counters)
    return counters
