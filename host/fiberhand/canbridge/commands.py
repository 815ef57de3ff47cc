"""``fiberhand can-bridge`` and ``fiberhand can-monitor`` (registered by fiberhand.cli).

    fiberhand can-bridge --port URL [--session SESSION.mcap] [--asap]
                         [--interface virtual] [--channel CH] [--no-fd]
                         [--base-id 0x280] [--extended-id] [--quiet]
    fiberhand can-monitor [--interface ...] [--channel CH] [--base-id ...]
                          [--count N] [--timeout S] [--output POSES.jsonl] [--quiet]

Exit status: 0 done; 1 the bridge had send errors or malformed frames, or
the monitor counted integrity problems (both print which); 2 a user error
(fiberhand.cli's one-line message) or no pose frame at all.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Generator
from pathlib import Path
from types import FrameType
from typing import Any

from fiberhand.canbridge.layout import DEFAULT_BASE_ID, MESSAGE_BYTES, MESSAGES
from fiberhand.userinput import (
    UserError,
    input_file,
    output_file,
    port_url,
    positive_int,
    positive_seconds,
)

PROGRESS_EVERY = 60  # frames (one second at 60 Hz)


def _bus_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--interface", default="virtual",
                   help="python-can interface: socketcan, udp_multicast, virtual, ... (virtual)")
    p.add_argument("--channel", default=None,
                   help="the interface's channel: can0, a multicast group such as "
                        "239.74.163.2, a virtual bus name (the interface's default)")
    p.add_argument("--fd", action=argparse.BooleanOptionalAction, default=True,
                   help="open the bus for CAN-FD (default; the messages are 64-byte frames)")
    p.add_argument("--base-id", type=lambda t: int(t, 0), default=DEFAULT_BASE_ID,
                   metavar="ID", help=f"id of the first message (0x{DEFAULT_BASE_ID:X}); the "
                                      f"frame takes ID .. ID + {len(MESSAGES) - 1}")
    p.add_argument("--extended-id", action="store_true", help="29-bit ids")
    p.add_argument("--quiet", action="store_true", help="no per-frame or progress lines")


def add_commands(sub: Any) -> None:
    """Add can-bridge and can-monitor to the ``fiberhand`` subparsers."""
    b = sub.add_parser("can-bridge", help="publish the device's pose frames on a CAN-FD bus "
                                          "(proto/can/fiberhand.dbc)")
    b.add_argument("--port", type=port_url, required=True,
                   help="the device: serial device path or socket://host:port")
    b.add_argument("--session", type=input_file, default=None, metavar="SESSION.mcap",
                   help="replay this recording through the device and publish each pose "
                        "(default: the device's own pose stream)")
    b.add_argument("--asap", action="store_true",
                   help="with --session: publish as fast as the device answers "
                        "(default: at the recording's own rate)")
    b.add_argument("--timeout", type=positive_seconds, default=5.0,
                   help="seconds to wait for the device")
    _bus_options(b)
    b.set_defaults(func=cmd_can_bridge)

    m = sub.add_parser("can-monitor", help="decode and check fiberhand pose frames on a CAN bus")
    m.add_argument("--count", type=positive_int, default=None, metavar="N",
                   help="stop after N frames")
    m.add_argument("--timeout", type=positive_seconds, default=None, metavar="S",
                   help="stop when no pose frame arrived for S seconds")
    m.add_argument("--output", type=output_file, default=None, metavar="POSES.jsonl",
                   help="write each frame's values as one JSON line")
    _bus_options(m)
    m.set_defaults(func=cmd_can_monitor)


def _open(args: argparse.Namespace) -> Any:
    from fiberhand.canbridge.bridge import open_bus

    if not args.fd:
        raise UserError(f"the messages are {MESSAGE_BYTES}-byte CAN-FD frames "
                        "(proto/can/fiberhand.dbc); classic CAN's 8 bytes cannot carry them")
    return open_bus(args.interface, args.channel, fd=True)


def _where(args: argparse.Namespace) -> str:
    channel = f" {args.channel}" if args.channel else ""
    last = args.base_id + len(MESSAGES) - 1
    return f"{args.interface}{channel}, ids 0x{args.base_id:X}..0x{last:X}"


def _sigterm_as_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def _poses(client: Any, session: Path | None) -> Generator[Any, None, None]:
    if session is None:
        yield from client.stream()
        return
    from fiberhand.device.client import session_frames
    from fiberhand.recording import RecordingFormatError, read_session

    try:
        frames = session_frames(read_session(session))
    except (OSError, RecordingFormatError) as exc:
        raise UserError(f"cannot read {session}: {exc}") from exc
    for f in frames:
        yield client.inject(f)


def cmd_can_bridge(args: argparse.Namespace) -> int:
    from fiberhand.canbridge.bridge import BridgeCounters, publish
    from fiberhand.canbridge.codec import PoseEncoder
    from fiberhand.device.client import DeviceClient, DeviceError

    encoder = PoseEncoder(args.base_id, args.extended_id)
    counters = BridgeCounters()

    def progress(c: BridgeCounters) -> None:
        if not args.quiet and c.frames_in % PROGRESS_EVERY == 0:
            print(f"can-bridge: {c.frames_published} frames published, "
                  f"{c.send_errors} send errors", file=sys.stderr)

    previous = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    stopped = ""
    try:
        client = DeviceClient(args.port, timeout_s=args.timeout)
    except DeviceError as exc:
        raise UserError(f"device: {exc}") from exc
    try:
        bus = _open(args)
        source = _poses(client, args.session)
        try:
            if not args.quiet:
                print(f"can-bridge: publishing on {_where(args)}", file=sys.stderr)
            publish(source, bus, encoder, realtime=args.session is not None and not args.asap,
                    counters=counters, progress=progress)
        except KeyboardInterrupt:
            stopped = " (stopped by a signal)"
        except DeviceError as exc:
            raise UserError(f"device: {exc} (after {counters.frames_published} frames)") from exc
        finally:
            source.close()  # a device stream is switched off
            bus.shutdown()
    finally:
        client.close()
        signal.signal(signal.SIGTERM, previous)
    c = counters
    print(f"published {c.frames_published} pose frames ({c.messages_sent} messages, "
          f"{c.messages_sent * MESSAGE_BYTES} payload bytes) on {_where(args)}{stopped}; "
          f"{c.send_errors} send errors, {c.malformed} malformed frames")
    if c.send_errors or c.malformed:
        print(f"can-bridge: last error: {c.last_error}", file=sys.stderr)
        return 1
    return 0


def _frame_line(pose: Any) -> str:
    from fiberhand.handmodel import LANDMARK_INDEX

    tip = pose.landmarks_mm[LANDMARK_INDEX["index_tip"]]
    flags = ("solved" if pose.solved else "unsolved") + (" converged" if pose.converged else "")
    lost = f" LOST {pose.lost_before} before" if pose.lost_before else ""
    return (f"#{pose.counter:3d} t {pose.t_ns * 1e-9:10.4f} s {flags} it {pose.iterations} "
            f"[{' '.join(pose.status)}] index tip ({tip[0]:.2f}, {tip[1]:.2f}, {tip[2]:.2f}) mm"
            f"{lost}")


def cmd_can_monitor(args: argparse.Namespace) -> int:
    from fiberhand.canbridge.codec import PoseDecoder

    if args.count is not None and args.count < 1:
        raise UserError(f"--count must be at least 1, got {args.count}")
    decoder = PoseDecoder(args.base_id, args.extended_id)
    bus = _open(args)
    previous = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    out = None
    ended = ""
    try:
        if args.output is not None:
            try:
                out = args.output.open("w")
            except OSError as exc:
                raise UserError(f"cannot write {args.output}: {exc.strerror or exc}") from exc
        print(f"can-monitor: listening on {_where(args)}", file=sys.stderr, flush=True)
        last = time.monotonic()
        while args.count is None or decoder.counters.frames < args.count:
            msg = bus.recv(timeout=0.2)
            now = time.monotonic()
            pose = decoder.feed(msg) if msg is not None else None
            if pose is None:
                if args.timeout is not None and now - last > args.timeout:
                    ended = f" (no pose frame for {args.timeout:g} s)"
                    break
                continue
            last = now
            if out is not None:
                out.write(json.dumps(pose.to_json()) + "\n")
            if not args.quiet:
                print(_frame_line(pose), flush=True)
    except KeyboardInterrupt:
        ended = " (stopped by a signal)"
    finally:
        signal.signal(signal.SIGTERM, previous)
        bus.shutdown()
        if out is not None:
            out.close()
    c = decoder.counters
    problems = c.problems()
    text = ", ".join(f"{k} {v}" for k, v in problems.items()) or "none"
    print(f"received {c.frames} pose frames from {c.messages} messages "
          f"({c.foreign} other ids ignored){ended}; problems: {text}")
    if c.frames == 0:
        raise UserError(f"no fiberhand pose frame on {_where(args)}{ended}")
    return 1 if problems else 0
