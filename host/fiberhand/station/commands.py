"""``fiberhand calibrate factory`` / ``transfer`` (registered by fiberhand.cli).

    fiberhand calibrate factory --glove SESSION.mcap --mocap CAPTURE.c3d|.csv
                                --glove-id ID --out CALIB.pb [--marker-set FILE]
                                [--station-id ID] [--limits NAME=VALUE ...] [--up y|z]
                                [--sync auto|shared|xcorr] [--method fiberhand|paper]
                                [--log LOG.jsonl] [--report REPORT.json]
                                [--rejected-out REJECTED.pb] [--quiet]
    fiberhand calibrate transfer --calibration CALIB.pb --glove OTHER.mcap
                                 --mocap OTHER.c3d|.csv [--marker-set FILE] [--up y|z]
                                 [--sync ...] [--method ...] [--log LOG.jsonl]
                                 [--report REPORT.json]

Exit status: 0 a passing calibration written (factory) / the transfer
reported; 1 the calibration failed (``FAIL: <reason>``, one line: a limit not
met, no tunnel correction applied, or an ill-conditioned estimate; nothing
written but the log line, and the rejected record where ``--rejected-out``
says); 2 bad input (one line ``fiberhand: error: ...``, nothing written).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from fiberhand.userinput import UserError, input_file, output_file

EXIT_FAILED_LIMITS = 1


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--glove", type=input_file, required=True, metavar="SESSION.mcap",
                   help="the glove recording (MCAP; its wavelength frames)")
    p.add_argument("--mocap", type=input_file, required=True, metavar="CAPTURE.c3d|.csv",
                   help="the motion capture of the same session: C3D or a Motive CSV export")
    p.add_argument("--marker-set", type=input_file, default=None, metavar="FILE.json",
                   help="label -> marker mapping (default: the built-in marker_set_v1.json)")
    p.add_argument("--up", choices=("y", "z"), default=None,
                   help="the capture's up axis (default: z for C3D, y for Motive); checked "
                        "against the hub markers")
    p.add_argument("--sync", choices=("auto", "shared", "xcorr"), default="auto",
                   help="glove/mocap clock: shared timestamps, cross-correlation, or auto "
                        "(cross-correlate; within half a frame of 0 = shared)")
    p.add_argument("--method", choices=("fiberhand", "paper"), default="fiberhand",
                   help="stage 1's registration: ours, in the gratings' own domain (default), "
                        "or the paper's Algorithm 1 on the reconstructed shape")
    p.add_argument("--limits", nargs="+", default=[], metavar="NAME=VALUE",
                   help="station limits (fiberhand/station/README.md), e.g. max_fmkpe_mm=20")
    p.add_argument("--log", type=output_file, default=None, metavar="LOG.jsonl",
                   help="station log to append to (default: station_log.jsonl beside --out, "
                        "or beside --calibration)")
    p.add_argument("--report", type=output_file, default=None, metavar="REPORT.json",
                   help="also write the full summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def add_commands(sub: Any) -> None:
    """Add ``calibrate`` (factory, transfer) to the ``fiberhand`` subparsers."""
    c = sub.add_parser("calibrate", help="factory calibration station: tunnel alignment from "
                                         "a mocap session, and its transfer to another")
    cs = c.add_subparsers(dest="action", required=True, metavar="ACTION")
    f = cs.add_parser("factory", help="estimate the tunnel alignment from a range-of-motion "
                                      "session and write the calibration record")
    _common(f)
    f.add_argument("--glove-id", required=True, help="the glove's id (as the device reports it)")
    f.add_argument("--out", type=output_file, required=True, metavar="CALIB.pb",
                   help="the calibration record to write (only if it passes)")
    f.add_argument("--station-id", default="", help="this station's id (logged, in the record)")
    f.add_argument("--rejected-out", type=output_file, default=None, metavar="REJECTED.pb",
                   help="when the calibration fails, write the record it would have written "
                        "here (for inspection; never flash it)")
    f.set_defaults(func=cmd_factory)
    t = cs.add_parser("transfer", help="apply a calibration to another session and compare "
                                       "with that session's own alignment")
    _common(t)
    t.add_argument("--calibration", type=input_file, required=True, metavar="CALIB.pb")
    t.set_defaults(func=cmd_transfer)


def _progress(args: argparse.Namespace) -> Any:
    if args.quiet:
        return None
    from fiberhand.parallel import ProgressPrinter

    printers: dict[str, ProgressPrinter] = {}

    def progress(label: str, done: int, total: int) -> None:
        if label not in printers:
            printers[label] = ProgressPrinter(label)
        printers[label](done, total)

    return progress


def _limits(args: argparse.Namespace) -> Any:
    from fiberhand.station.workflow import StationLimits

    return StationLimits.parse(args.limits)


def _print_result(s: dict[str, Any], tables: str) -> None:
    """What the station found (inputs, clock, phase, alignment), then Tables I and II."""
    i = s["inputs"]
    ts = i["time_sync"]
    rom = i["range_of_motion"]
    print(f"inputs: {Path(i['glove']).name} + {Path(i['mocap']).name} ({i['mocap_format']}, "
          f"{i['up_axis'].upper()} up, marker set {i['marker_set']}); registration method "
          f"{s['method']}")
    print(f"clock: {ts['mode']}, offset {ts['offset_ms']:+.1f} ms (cross-correlation "
          f"{ts['xcorr_offset_ms']:+.1f} ms, r = {ts['correlation']:.2f})")
    print(f"range of motion: {rom['frames']} frames ({rom['source']}); hub dorsal normal "
          f"{i['axes']['up_angle_deg']:.0f} deg from up; {i['reference_frames']} mocap frames")
    a = s["alignment"]
    print(f"tunnel alignment ({a['scope']}, {a['frames']} frames): marker RMS "
          f"{a['rms_before_mm']:.2f} -> {a['rms_after_mm']:.2f} mm over {a['n_pairs']} markers "
          f"({a['n_rejected']} rejected)")
    for d, v in a["per_digit"].items():
        verdict = "applied" if v["applied"] else "NOT applied (beyond the tunnel limits)"
        sigma = "unbounded" if v["sigma_mm"] is None else f"{v['sigma_mm']:.2f} mm"
        print(f"  {d:<6} {v['rotation_deg']:6.2f} deg {v['displacement_mm']:6.2f} mm "
              f"(1-sigma {sigma}): {verdict}")
    print()
    print(tables)
    print()


def _write_report(path: Path | None, summary: dict[str, Any]) -> None:
    if path is not None:
        path.write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n", encoding="utf-8")


def cmd_factory(args: argparse.Namespace) -> int:
    from fiberhand.station.workflow import factory_calibration, write_factory_outputs

    log = args.log or args.out.parent / "station_log.jsonl"
    limits = _limits(args)  # refused now, before minutes of work
    if args.rejected_out is not None and args.rejected_out.resolve() == args.out.resolve():
        raise UserError("--rejected-out must not be --out: a rejected record is never the "
                        "calibration")
    result = factory_calibration(args.glove, args.mocap, glove_id=args.glove_id,
                                 station_id=args.station_id, marker_set=args.marker_set,
                                 up=args.up, sync=args.sync, limits=limits,
                                 method=args.method, progress=_progress(args))
    try:
        write_factory_outputs(result, args.out, log, args.rejected_out)
        _write_report(args.report, result.summary)
    except OSError as exc:
        raise UserError(f"cannot write the calibration: {exc.strerror or exc}") from exc
    _print_result(result.summary, result.tables)
    if not result.passed:
        print(f"FAIL: {result.reason}", file=sys.stderr)
        kept = (f"; the rejected record in {args.rejected_out} (not for a device)"
                if args.rejected_out is not None else "")
        print(f"no calibration written{kept}; logged to {log}")
        return EXIT_FAILED_LIMITS
    print(f"PASS: {result.reason}; calibration "
          f"{result.calibration_id[:16] if result.calibration_id else ''} "
          f"for glove {result.glove_id} written to {args.out} "
          f"({len(result.record or b'')} bytes); logged to {log}")
    print(f"next: fiberhand device --port URL write-calib {args.out} --station-key KEY")
    return 0


def cmd_transfer(args: argparse.Namespace) -> int:
    from fiberhand.station.workflow import append_log, transfer_calibration

    log = args.log or args.calibration.parent / "station_log.jsonl"
    limits = _limits(args)
    result = transfer_calibration(args.calibration.read_bytes(), args.glove, args.mocap,
                                  marker_set=args.marker_set, up=args.up, sync=args.sync,
                                  limits=limits, calibration_source=args.calibration.name,
                                  method=args.method, progress=_progress(args))
    try:
        append_log(log, result.summary)
        _write_report(args.report, result.summary)
    except OSError as exc:
        raise UserError(f"cannot write the log: {exc.strerror or exc}") from exc
    _print_result(result.summary, result.tables)
    s = result.summary
    print(f"transfer: {args.calibration.name} (from {s['calibration']['source']}) on "
          f"{args.glove.name}: F.MKPE {result.difference_fmkpe_mm:+.2f} mm against its own "
          f"alignment (mean |difference| {s['abs_difference_fmkpe_mm']:.2f} mm over "
          f"{s['paired_frames']} frames; the paper: 0.1 mm); logged to {log}")
    return 0
