"""The ``fiberhand`` command: one console script with subcommands.

    fiberhand glove  [--file PATH] [--handedness right|left] [--json]
    fiberhand tables --out DIR [--multiplier 3] [--file PATH] [--handedness ...]
    fiberhand simulate [--out DIR] [--motion FILE.npz ...] [--subjects N] [--sessions N]
                       [--seed S] [--clean] [--disable SOURCE ...] [--set SOURCE=VALUE ...]
                       [--max-seconds S] [--workers N] [--quiet]
    fiberhand demo     (the same options; --out default build/demo)
    fiberhand budget   [--out DIR] [--motion FILE.npz ...] [--subjects N] [--seed S]
                       [--max-seconds S] [--method fiberhand|paper] [--no-relock]
                       [--workers N] [--quiet]
    fiberhand replay SESSION.mcap [--out POSES.npz] [--compare] [--placement self|nominal]
                     [--multiplier 3]
    fiberhand device --port URL | --usb VID:PID[:SERIAL]
                     info | log [--from SEQ] | counters | reset | read-calib OUT.pb
                     | write-calib CALIB.pb [--no-verify] | verify CALIB.pb
                     | replay SESSION.mcap [--out POSES.npz]
    fiberhand can-bridge --port URL [--session SESSION.mcap] [--interface I] [--channel C] ...
    fiberhand can-monitor [--interface I] [--channel C] [--count N] [--output POSES.jsonl] ...
                     (fiberhand/canbridge/commands.py)
    fiberhand calibrate factory --glove SESSION.mcap --mocap CAPTURE.c3d|.csv --glove-id ID
                     --out CALIB.pb [--marker-set FILE] [--station-id ID] [--limits ...]
                     [--method fiberhand|paper] [--rejected-out REJECTED.pb]
    fiberhand calibrate transfer --calibration CALIB.pb --glove OTHER.mcap --mocap OTHER.c3d
                     (fiberhand/station/commands.py)
    fiberhand calib inspect CALIB.pb | validate CALIB.pb [--glove-id ID]
                     | seal OLD.pb --out NEW.pb [--force]   (fiberhand/device/calib_commands.py)

User errors (a bad glove file, bad values, an unwritable directory) print
one line ``fiberhand: error: ...`` to stderr and exit with status 2; no
traceback. Usage errors are argparse's (also status 2).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import json
import os
import sys
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from fiberhand.glove import DIGITS, Glove, GloveFormatError, load_glove
from fiberhand.registration import build_tunnel_tables, discrete_curvature
from fiberhand.userinput import (
    EXIT_USER_ERROR,
    UserError,
    input_file,
    int_range,
    output_file,
    port_url,
    positive_int,
    positive_seconds,
)

#: The firmware's largest table multiplier (firmware/registration/register.hpp,
#: kMaxRegisterMultiplier; a test reads it there): beyond it fh_replay refuses every table.
FIRMWARE_MAX_MULTIPLIER = 4
#: More dons per subject than any dataset needs: a bound that keeps a typo from
#: planning billions of recordings.
MAX_SESSIONS = 1000

TABLE_SUFFIX = ".fhtt"
TABLES_INDEX = "tables.json"


# ---------------------------------------------------------------- glove


def glove_summary(glove: Glove) -> dict[str, Any]:
    """The figures ``fiberhand glove`` prints, as a JSON-ready dict."""
    f = glove.fiber
    tunnels: dict[str, Any] = {}
    for digit in DIGITS:
        t = glove.tunnel(digit)
        kappa = discrete_curvature(t.points_mm)
        tunnels[digit] = {
            "points": t.n_points,
            "length_mm": float(np.sum(np.linalg.norm(np.diff(t.points_mm, axis=0), axis=1))),
            "curvature_per_mm": {"min": float(kappa.min()), "max": float(kappa.max())},
            "search_range": list(t.search_range),
        }
    p = glove.hub.placement
    return {
        "version": glove.version,
        "glove_model": glove.glove_model,
        "handedness": glove.handedness,
        "checksum": glove.checksum,
        "fiber": {
            "n_points": f.n_points,
            "spacing_mm": f.spacing_mm,
            "length_mm": f.length_mm,
            "core_angles_deg": [float(v) for v in np.degrees(f.core_angles_rad)],
            "core_offset_um": f.core_offset_mm * 1e3,
            "n_gratings": f.n_gratings,
            "grating_spacing_mm": f.grating_spacing_mm,
            "first_grating_from_tip_mm": f.first_grating_from_tip_mm,
            "bragg_nominal_nm": {"first": float(f.bragg_nominal_pm[0] / 1e3),
                                 "last": float(f.bragg_nominal_pm[-1] / 1e3)},
            "strain_gauge_factor": f.strain_gauge_factor,
            "thermal_coeff_per_k": f.thermal_coeff_per_k,
            "channel_half_width_pm": f.channel_half_width_pm,
        },
        "tunnels": tunnels,
        "markers": {name: [float(v) for v in pos] for name, pos
                    in zip(glove.hub.marker_names, glove.hub.markers_mm, strict=True)},
        "placement": {
            "translation_mm": [float(v) for v in p.translation_mm],
            "reference_hand_length_mm": p.reference_hand_length_mm,
            "reference_hand_breadth_mm": p.reference_hand_breadth_mm,
        },
    }


def _print_glove(s: dict[str, Any], out: TextIO) -> None:
    f = s["fiber"]
    w = out.write
    w(f"glove {s['glove_model']} v{s['version']} ({s['handedness']})\n")
    w(f"checksum  {s['checksum']}\n")
    w(f"fiber     {f['n_points']} points x {f['spacing_mm']:g} mm ({f['length_mm']:g} mm), "
      f"{f['n_gratings']} gratings every {f['grating_spacing_mm']:g} mm from "
      f"{f['first_grating_from_tip_mm']:g} mm off the tip\n")
    w(f"          cores at {', '.join(f'{a:g}' for a in f['core_angles_deg'])} deg, "
      f"{f['core_offset_um']:g} um off axis; Bragg {f['bragg_nominal_nm']['first']:g}-"
      f"{f['bragg_nominal_nm']['last']:g} nm, window +-{f['channel_half_width_pm']:g} pm\n")
    w(f"          gauge factor {f['strain_gauge_factor']:g}, "
      f"thermal {f['thermal_coeff_per_k']:g} /K\n")
    w(f"\n{'tunnel':<8}{'points':>7}{'length mm':>11}{'kappa min':>11}{'kappa max':>11}"
      f"{'search range':>15}\n")
    for digit, t in s["tunnels"].items():
        lo, hi = t["search_range"]
        w(f"{digit:<8}{t['points']:>7}{t['length_mm']:>11.1f}{t['curvature_per_mm']['min']:>11.4f}"
          f"{t['curvature_per_mm']['max']:>11.4f}{f'[{lo}, {hi}]':>15}\n")
    w("\nmarkers (hub frame, mm)\n")
    for name, (x, y, z) in s["markers"].items():
        w(f"  {name:<22}{x:9.2f}{y:9.2f}{z:9.2f}\n")
    p = s["placement"]
    w(f"\nplacement: hub origin at {p['translation_mm']} mm in the palm frame, reference hand "
      f"{p['reference_hand_length_mm']:g} x {p['reference_hand_breadth_mm']:g} mm\n")


def _cmd_glove(args: argparse.Namespace) -> int:
    summary = glove_summary(load_glove(args.file, args.handedness))
    if args.json:
        sys.stdout.write(json.dumps(summary, indent=1) + "\n")
    else:
        _print_glove(summary, sys.stdout)
    return 0


# ---------------------------------------------------------------- tables


def write_tables(glove: Glove, out_dir: Path, multiplier: int) -> dict[str, Any]:
    """Write DIR/<digit>.fhtt and DIR/tables.json; return the index document."""
    tables = build_tunnel_tables(glove, multiplier)
    blobs = {digit: table.to_bytes() for digit, table in tables.items()}  # all or nothing
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        entries = []
        for digit, table in tables.items():
            name = f"{digit}{TABLE_SUFFIX}"
            (out_dir / name).write_bytes(blobs[digit])
            entries.append({
                "digit": digit,
                "file": name,
                "bytes": len(blobs[digit]),
                "crc32": f"{zlib.crc32(blobs[digit][:-4]):08x}",
                "L": table.n_points,
                "search_range": list(table.search_range),
                "glove_checksum": table.source_sha256,
            })
        index = {
            "layout": "fiberhand tunnel table v1 (registration/README.md)",
            "multiplier": multiplier,
            "handedness": glove.handedness,
            "glove_version": glove.version,
            "glove_checksum": glove.checksum,
            # A file ending in its own CRC-32 always has the same whole-file CRC, so the
            # index lists the table's CRC field: zlib.crc32 of all bytes but the last 4.
            "crc32_of": "bytes [0, size - 4): the table's stored CRC field",
            "tables": entries,
        }
        (out_dir / TABLES_INDEX).write_text(json.dumps(index, indent=1) + "\n", encoding="utf-8")
    except OSError as exc:
        raise UserError(f"cannot write tables to {out_dir}: {exc.strerror or exc}") from exc
    return index


def _cmd_tables(args: argparse.Namespace) -> int:
    glove = load_glove(args.file, args.handedness)
    index = write_tables(glove, Path(args.out), args.multiplier)
    for e in index["tables"]:
        print(f"{e['digit']:<7} {e['file']:<12} {e['bytes']:>6} bytes  L={e['L']:<4} "
              f"range {e['search_range']}  crc32 {e['crc32']}")
    print(f"wrote {len(index['tables'])} tables (x{args.multiplier}, {glove.handedness}) and "
          f"{TABLES_INDEX} to {args.out}")
    return 0


# ---------------------------------------------------------------- simulate / demo


def _error_model(args: argparse.Namespace) -> Any:
    from fiberhand.simulator.sensor import ErrorModel

    model = ErrorModel.clean() if args.clean else ErrorModel()
    try:
        for name in args.disable:
            model = model.with_source(name, enabled=False)
        for item in args.set:
            name, sep, value = item.partition("=")
            if not sep:
                raise UserError(f"--set expects NAME=VALUE, got {item!r}")
            try:
                magnitude = float(value)
            except ValueError:
                raise UserError(f"--set {name}: {value!r} is not a number") from None
            model = model.with_source(name, enabled=True, magnitude=magnitude)
    except KeyError as exc:
        raise UserError(str(exc.args[0])) from None
    return model


def _checked_motion_files(args: argparse.Namespace) -> tuple[Path, ...]:
    """``--motion`` (or the default recordings), each loaded once, and ``--subjects``,
    checked before any work: a bad file is a one-line error now, not in a worker later."""
    from fiberhand.simulator.dataset import default_motion_files
    from fiberhand.simulator.motion import load_leap
    from fiberhand.simulator.subjects import available_subjects

    files = tuple(args.motion) if args.motion else tuple(default_motion_files())
    for f in files:
        if not f.is_file():
            raise UserError(f"motion file {f} does not exist")
        load_leap(f)
    if args.subjects > (n := available_subjects()):
        raise UserError(f"--subjects {args.subjects}: the hand-size table has {n} hands in "
                        "the glove's size range")
    return files


def _dataset_config(args: argparse.Namespace) -> Any:
    from fiberhand.simulator.dataset import DatasetConfig

    return DatasetConfig(_checked_motion_files(args), args.subjects, args.sessions, args.seed,
                         _error_model(args), args.max_seconds)


def _progress(args: argparse.Namespace, label: str) -> Any:
    from fiberhand.parallel import ProgressPrinter

    return None if args.quiet else ProgressPrinter(label)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from fiberhand.simulator.dataset import MANIFEST, simulate_dataset

    config = _dataset_config(args)
    existing = sorted(args.out.glob("*.mcap")) if args.out.is_dir() else []
    if existing and not args.force:
        raise UserError(f"{args.out} already holds {len(existing)} recording(s) (e.g. "
                        f"{existing[0].name}); pass --force to overwrite them")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        manifest = simulate_dataset(args.out, config, workers=args.workers,
                                    progress=_progress(args, "simulate"))
    except OSError as exc:
        raise UserError(f"cannot write the dataset to {args.out}: {exc.strerror or exc}") from exc
    print(f"{'recording':<34} {'frames':>6} {'glove':>6} {'gaps':>4} {'lost peaks':>10} "
          f"{'occluded frames':>15}")
    for r in manifest["recordings"]:
        print(f"{Path(r['path']).stem:<34} {r['frames']:>6} {r['glove_frames']:>6} "
              f"{r['gaps']:>4} {100 * r['lost_peak_fraction']:>9.1f}% "
              f"{100 * r['frames_with_occlusion']:>14.1f}%")
    print(f"wrote {len(manifest['recordings'])} recordings (MCAP + C3D) and "
          f"{args.out / MANIFEST} in {manifest['wall_time_s']:.0f} s")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from fiberhand.demo import DemoConfig, DemoStageError, run_demo

    config = DemoConfig(dataset=_dataset_config(args), workers=args.workers)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        result = run_demo(args.out, config,
                          stage_progress=lambda label: _progress(args, label))
    except OSError as exc:
        raise UserError(f"cannot write the demo to {args.out}: {exc.strerror or exc}") from exc
    except DemoStageError as exc:
        raise UserError(str(exc)) from None
    s = result.summary
    ds = s["dataset"]
    print(f"fiberhand demo: {len(ds['subjects'])} subjects x {ds['n_sessions']} sessions x 2 "
          f"phases, {ds['duration_s']:.0f} s of motion ({ds['frames']} frames at 60 Hz, "
          f"{ds['glove_frames']} glove frames), seed {ds['seed']}")
    c = s["calibration"]
    print(f"factory station ({c['method']} method): {Path(c['c3d']).name} -> "
          f"{Path(c['record_file']).name} (calibration {c['calibration_id'][:16]}, "
          f"{c['seconds']:.0f} s); marker RMS "
          f"{c['marker_rms_mm']['before']:.2f} -> {c['marker_rms_mm']['after']:.2f} mm over "
          f"{c['markers_used']} markers ({c['markers_rejected']} rejected as outliers)")
    for d in c["rotation_deg"]:
        truth = c["tunnel_vs_truth_mm"][d]
        verdict = "applied" if c["applied"][d] else "NOT applied (beyond the station's limits)"
        sigma = "unbounded" if c["sigma_mm"][d] is None else f"{c['sigma_mm'][d]:.2f} mm"
        print(f"  {d:<6} {c['rotation_deg'][d]:5.2f} deg {c['translation_mm'][d]:5.2f} mm "
              f"(1-sigma {sigma}): {verdict}; stored tunnel {truth['stored_mm']:.2f} mm from "
              f"the true one (CAD {truth['cad_mm']:.2f} mm)")
    went_on = "" if c["passed"] else " (not a factory line: the demo goes on with the " \
        "rejected record)"
    print(f"station verdict: {c['verdict']}: {c['reason']}{went_on}")
    if c["transfer_difference_mm"] is not None:
        print(f"transfer: F.MKPE with {Path(c['glove_recording']).stem}'s alignment minus with "
              f"each session's own: {c['transfer_difference_mm']:+.2f} mm on average over "
              f"{len(c['transfer'])} sessions (the paper: 0.1 mm)")
    dv = s["device"]
    print(f"x86 device over the link: {dv['calibration_writes']} calibrations written "
          f"({dv['factory_writes']} factory, unlocked, and one per don), "
          f"{dv['frames_replayed']} frames replayed, "
          f"{dv['frames_identical_to_fh_replay']} bit-identical to fh_replay "
          f"({1e3 * dv['replay_s_per_frame_over_link']:.1f} ms per frame round trip)")
    print()
    print(result.tables)
    print()
    print("Against the simulator's true pose (MKPE / F.MKPE, mm; base / aligned: our method; "
          "the mocap reference row is the evaluation's own error, on the digits whose markers "
          "were all seen)")
    print(f"{'':<28}{'RoM':>14}{'Manip.':>14}")
    truth = dict(s["truth"])
    paper = truth.pop("paper_method", {})
    rows = [*truth.items(), *((f"paper method {k}", v) for k, v in paper.items())]
    for source, cells in rows:
        row = "".join(f"{cells[p]['mkpe_mm']:>7.1f} /{cells[p]['fmkpe_mm']:>5.1f}"
                      if p in cells and cells[p]["fmkpe_mm"] is not None else f"{'-':>14}"
                      for p in ("range_of_motion", "manipulation"))
        print(f"{source.replace('_', ' '):<28}{row}")
    print()
    print(f"outputs in {result.out_dir}: " + ", ".join(f.name for f in result.files)
          + f", sessions/ ({s['timing_s']['total']:.0f} s)")
    return 0


def _cmd_budget(args: argparse.Namespace) -> int:
    from fiberhand.budget import BudgetConfig
    from fiberhand.budget.output import write_budget

    config = BudgetConfig(_checked_motion_files(args), args.subjects, args.seed, args.max_seconds,
                          relock=not args.no_relock, method=args.method)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        probe = args.out / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UserError(f"cannot write the budget to {args.out}: {exc.strerror or exc}") from exc
    text, files_written = write_budget(args.out, config, workers=args.workers,
                                       stage_progress=lambda label: _progress(args, label))
    print(text, end="")
    print(f"outputs in {args.out}: " + ", ".join(f.name for f in files_written) + ", sessions/")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from fiberhand.firmware import DIGIT_STATUS, ReplayError, compare, replay_session
    from fiberhand.handmodel import scale_hand
    from fiberhand.recording import read_session
    from fiberhand.reference import calibrate_placement, register_session, solve_session

    session = read_session(args.session)
    meta = session.metadata
    glove = load_glove(handedness=meta.handedness)
    tables = build_tunnel_tables(glove, args.multiplier)
    shape = scale_hand(meta.hand_length_mm, meta.hand_breadth_mm)
    registered = None
    placement = glove.hub.placement
    if args.compare or args.placement == "self":
        print(f"float reference: registering {int(session.has_wavelengths.sum())} frames ...",
              file=sys.stderr)
        registered = register_session(session, glove.fiber, tables)
    if args.placement == "self":
        assert registered is not None
        placement = calibrate_placement(registered, shape, glove.hub.placement)
    try:
        fw = replay_session(session, tables, shape, placement)
    except ReplayError as exc:
        raise UserError(str(exc)) from exc
    n = fw.t_ns.size
    counts = np.stack([np.count_nonzero(fw.status == i, axis=0)
                       for i in range(len(DIGIT_STATUS))])  # (status, digit)
    print(f"{args.session.name}: {n} glove frames through the x86 firmware in "
          f"{fw.seconds:.2f} s ({1e6 * fw.seconds / max(n, 1):.0f} us per frame); "
          f"{int(fw.solved.sum())} solved, {int((fw.solved & ~fw.converged).sum())} at the "
          "iteration bound")
    print(f"{'status':<20}" + "".join(f"{d:>8}" for d in DIGITS))
    for i, name in enumerate(DIGIT_STATUS):
        print(f"{name:<20}" + "".join(f"{int(c):>8}" for c in counts[i]))
    if args.compare:
        assert registered is not None
        print("float reference: solving ...", file=sys.stderr)
        posed = solve_session(registered, shape, placement)
        fid = compare(registered, posed, fw, args.multiplier)
        print(f"against the float reference ({fid.frames_compared} frames): fingertip "
              f"difference p50 {fid.fingertip_diff_mm_p50:.2e} mm, p99 "
              f"{fid.fingertip_diff_mm_p99:.2e} mm, max {fid.fingertip_diff_mm_max:.2e} mm; "
              f"registration index agreement {100 * fid.registration_index_agreement:.2f} % of "
              f"{fid.fiber_frames_compared} fiber-frames; {fid.solved_disagreements} frames "
              "solved by one side only")
    if args.out is not None:
        try:
            np.savez_compressed(args.out, t_ns=fw.t_ns, solved=fw.solved,
                                converged=fw.converged, iterations=fw.iterations,
                                status=fw.status, status_names=np.array(DIGIT_STATUS),
                                start_index=fw.start_index, digit_rms_mm=fw.digit_rms_mm,
                                theta=fw.theta, landmarks_mm=fw.landmarks_mm)
        except OSError as exc:
            raise UserError(f"cannot write {args.out}: {exc.strerror or exc}") from exc
        print(f"wrote {args.out}")
    return 0


def _save_poses(path: Path, poses: list[Any]) -> None:
    try:
        np.savez_compressed(
            path, t_ns=np.array([p.t_ns for p in poses], dtype=np.int64),
            solved=np.array([p.solved for p in poses], dtype=bool),
            theta=np.array([list(p.theta) for p in poses], dtype=np.int32).reshape(-1, 28),
            landmarks_q16=np.array([list(p.landmarks_q16) for p in poses],
                                   dtype=np.int32).reshape(-1, 63),
            status=np.array([list(p.status) for p in poses], dtype=np.uint8).reshape(-1, 5))
    except OSError as exc:
        raise UserError(f"cannot write {path}: {exc.strerror or exc}") from exc
    print(f"wrote {path}")


@contextlib.contextmanager
def _kept_on_link_loss(poses: list[Any], expected: int | None, out: Path | None
                       ) -> Iterator[None]:
    """A device error mid-run saves the poses received so far to ``out`` and says how many."""
    from fiberhand.device.client import DeviceError

    try:
        yield
    except DeviceError as exc:
        of = f" of {expected}" if expected is not None else ""
        kept = ""
        if out is not None and poses:
            _save_poses(out, poses)
            kept = f"; the {len(poses)} poses received are in {out}"
        raise UserError(f"device: {exc} after {len(poses)}{of} frames{kept}") from exc


def _link_report(dev: Any) -> str:
    c, h = dev.link_counters, dev.counters_seen
    return (f"link: {h.commands} commands, {h.retries} resent, {c.damaged} damaged frames "
            f"dropped, {c.lost} frames lost")


def _usb_link(selector: str | None) -> Any:
    """``--usb``: the opened USB link (fiberhand.device.usb), or None for ``--port``."""
    if selector is None:
        return None
    from fiberhand.device.usb import UsbError, UsbLink

    try:
        return UsbLink(selector)
    except (UsbError, ValueError) as exc:
        raise UserError(f"device: {exc}") from exc


def _checked_record(path: Path, *, require_digest: bool = True) -> bytes:
    """A calibration record file the host may send or compare: its digest and fields
    checked before the device is contacted (UserError naming the file and the reason)."""
    from fiberhand.device.calibration import RecordError, check_record

    try:
        record = path.read_bytes()
    except OSError as exc:
        raise UserError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    try:
        check_record(record, require_digest=require_digest)
    except RecordError as exc:
        raise UserError(f"{path}: {exc}") from exc
    return record


def _verify(dev: Any, record: bytes, path: Path) -> str:
    """Compare the device's calibration with ``record``: the SHA-256 the device reports
    for its stored record (DeviceInfo) against the file's, then the bytes read back.
    Returns the line to print; UserError when they differ."""
    import hashlib

    from fiberhand.device import report

    want = hashlib.sha256(record).digest()
    info = dev.info()
    if info.calibration_state not in (0, 2):  # 0: an older firmware, which does not say
        raise UserError(f"verification failed: the device's calibration is "
                        f"{report.CALIBRATION_STATES.get(info.calibration_state, '?')}, "
                        f"not {path}")
    got = bytes(info.calibration_sha256)
    if got and got != want:
        raise UserError(f"verification failed: the device's calibration has sha256 "
                        f"{got.hex()[:16]}..., {path} has {want.hex()[:16]}...")
    back = dev.read_calibration()
    if back != record or hashlib.sha256(back).digest() != want:
        raise UserError("verification failed: the device holds other bytes")
    how = "sha256 on both" if got else "read back byte for byte (this firmware reports no sha256)"
    return (f"verified: the device's calibration equals {path} ({how}: {want.hex()}; "
            f"device: {report.integrity_words(info.calibration_integrity)})")


def _cmd_device(args: argparse.Namespace) -> int:
    from fiberhand.device import report
    from fiberhand.device.client import DeviceClient, DeviceError, session_frames
    from fiberhand.device.unlock import read_key

    def progress(done: int, total: int) -> None:
        if not args.quiet:
            print(f"\r{args.action}: {done}/{total} bytes ({100 * done // max(total, 1)} %)",
                  end="" if done < total else "\n", file=sys.stderr)

    def session_file() -> Any:
        from fiberhand.recording import read_session

        if not args.file.is_file():
            raise UserError(f"{args.file} does not exist")
        return session_frames(read_session(args.file))

    # A record to write or compare is checked before the device is contacted.
    record = b""
    if args.action in ("write-calib", "verify"):
        record = _checked_record(args.file, require_digest=args.action == "write-calib")
    try:
        with DeviceClient(args.port, timeout_s=args.timeout, link=_usb_link(args.usb)) as dev:
            if args.action == "info":
                for line in report.info_lines(dev.info()):
                    print(line)
            elif args.action == "log":
                try:
                    events, log = dev.log(args.from_sequence)
                except DeviceError as exc:
                    if exc.code == "ERROR_UNKNOWN_COMMAND":
                        raise UserError(f"device: {exc}; this firmware keeps no event log "
                                        "(it predates `device log`)") from exc
                    raise
                for e in events:
                    print(report.event_line(e))
                print(report.log_summary(log, len(events)))
            elif args.action == "counters":
                c = dev.counters()
                for field in c.DESCRIPTOR.fields:
                    print(f"{field.name:<24} {getattr(c, field.name)}")
            elif args.action == "reset":
                dev.reset()
                print("reset")
            elif args.action == "read-calib":
                data = dev.read_calibration(progress)
                args.file.write_bytes(data)
                print(f"wrote {len(data)} bytes to {args.file}")
            elif args.action in ("write-calib", "verify"):
                if args.action == "write-calib":
                    key = read_key(args.station_key) if args.station_key else None
                    try:
                        seq = dev.write_calibration(record, progress, station_key=key)
                    except DeviceError as exc:
                        if exc.code == "ERROR_LOCKED" and key is None:
                            raise UserError(f"device: {exc}; this record changes the factory "
                                            "calibration: pass --station-key") from exc
                        if exc.code == "ERROR_INTEGRITY":
                            raise UserError(
                                f"device: {exc}; the device found the record's own digest "
                                f"broken: the bytes changed after the host checked "
                                f"{args.file} (the link, or the host's memory)") from exc
                        if not exc.code:  # no answer: the device may or may not have it
                            raise UserError(
                                f"device: {exc}; whether the write took effect is unknown: "
                                f"run `fiberhand device ... verify {args.file}`") from exc
                        raise
                    print(f"calibration written ({len(record)} bytes), sequence {seq}")
                if args.action == "verify" or not args.no_verify:
                    print(_verify(dev, record, args.file))
            elif args.action == "replay":
                frames = session_file()
                poses: list[Any] = []
                with _kept_on_link_loss(poses, len(frames), args.out):
                    for k, f in enumerate(frames):
                        poses.append(dev.inject(f))
                        if not args.quiet and (k + 1) % 300 == 0:
                            print(f"replay: {k + 1}/{len(frames)} frames", file=sys.stderr)
                solved = sum(p.solved for p in poses)
                print(f"replayed {len(poses)} frames through the device, {solved} solved; "
                      + _link_report(dev))
                if args.out is not None:
                    _save_poses(args.out, poses)
            elif args.action == "stream":
                frames = session_file() if args.file is not None else None
                poses = []
                with _kept_on_link_loss(poses, len(frames) if frames else None, args.out):
                    for pose in dev.stream(frames, idle_s=None if frames else args.seconds):
                        poses.append(pose)
                        if not args.quiet and len(poses) % 300 == 0:
                            print(f"stream: {len(poses)} poses", file=sys.stderr)
                h = dev.counters_seen
                sent = f" of {h.stream_sent} frames sent" if frames else ""
                print(f"streamed {len(poses)} poses{sent}; " + _link_report(dev))
                if args.out is not None:
                    _save_poses(args.out, poses)
    except DeviceError as exc:
        raise UserError(f"device: {exc}") from exc
    return 0


# ---------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fiberhand",
        description="fiberhand host tools: glove description, tables, simulator, demo.")
    parser.add_argument("--version", action="version",
                        version=f"fiberhand {importlib.metadata.version('fiberhand')}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def glove_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--file", type=Path, default=None,
                       help="glove description JSON (default: the built-in glove_v1.json)")
        p.add_argument("--handedness", choices=("right", "left"), default="right",
                       help="which glove (the left one is the mirror of the file's right glove)")

    g = sub.add_parser("glove", help="validate a glove description and print a summary")
    glove_options(g)
    g.add_argument("--json", action="store_true", help="print the summary as JSON")
    g.set_defaults(func=_cmd_glove)

    t = sub.add_parser("tables", help="write the quantised per-digit tunnel tables")
    t.add_argument("--out", type=Path, required=True, help="output directory")
    t.add_argument("--multiplier", type=positive_int, default=3,
                   help="upsampling multiplier (1..255)")
    glove_options(t)
    t.set_defaults(func=_cmd_tables)

    def dataset_options(p: argparse.ArgumentParser, out: str) -> None:
        p.add_argument("--out", type=Path, default=Path(out), help=f"output directory ({out})")
        p.add_argument("--motion", type=Path, nargs="+", default=None, metavar="FILE.npz",
                       help="Leap-layout motion files for the manipulation phase "
                            "(default: five recordings from data/motion/leap)")
        p.add_argument("--subjects", type=positive_int, default=2, help="subjects (2)")
        p.add_argument("--sessions", type=int_range(1, MAX_SESSIONS), default=2,
                       help="sessions per subject, a doff and don between them (2)")
        p.add_argument("--seed", type=int, default=0, help="dataset seed (0)")
        p.add_argument("--clean", action="store_true",
                       help="switch every error source off (then --set turns some on)")
        p.add_argument("--disable", nargs="+", default=[], metavar="SOURCE",
                       help="switch these error sources off")
        p.add_argument("--set", nargs="+", default=[], metavar="SOURCE=VALUE",
                       help="switch a source on with this magnitude")
        p.add_argument("--max-seconds", type=positive_seconds, default=None, metavar="S",
                       help="cut every recording to S seconds (quick runs)")
        p.add_argument("--workers", type=positive_int, default=None,
                       help="worker processes (default: the CPU count)")
        p.add_argument("--quiet", action="store_true", help="no progress lines")

    m = sub.add_parser("simulate", help="simulate glove and mocap recordings (MCAP + C3D)")
    dataset_options(m, "build/sessions")
    m.add_argument("--force", action="store_true",
                   help="overwrite recordings already in --out")
    m.set_defaults(func=_cmd_simulate)

    d = sub.add_parser("demo", help="simulate a dataset, run the float reference, align the "
                                    "tunnels, print Tables I and II")
    dataset_options(d, "build/demo")
    d.set_defaults(func=_cmd_demo)

    b = sub.add_parser("budget", help="the error budget: simulate clean, one-source, default "
                                      "and sensing-floor worlds and measure each stage against "
                                      "the truth")
    b.add_argument("--out", type=Path, default=Path("build/budget"),
                   help="output directory (build/budget)")
    b.add_argument("--motion", type=Path, nargs="+", default=None, metavar="FILE.npz",
                   help="Leap-layout motion files for the manipulation phase "
                        "(default: five recordings from data/motion/leap)")
    b.add_argument("--subjects", type=positive_int, default=1, help="subjects (1)")
    b.add_argument("--seed", type=int, default=0, help="dataset seed (0)")
    b.add_argument("--max-seconds", type=positive_seconds, default=None, metavar="S",
                   help="cut every recording to S seconds (quick runs)")
    b.add_argument("--method", choices=("fiberhand", "paper"), default="fiberhand",
                   help="stage 1: ours, registration in the gratings' own domain (default), or "
                        "the paper's Algorithm 1 on the reconstructed shape (the sensing floor "
                        "keeps the paper's either way)")
    b.add_argument("--no-relock", action="store_true",
                   help="registration without the wrong-minimum relock (the paper's tracker)")
    b.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes (default: the CPU count)")
    b.add_argument("--quiet", action="store_true", help="no progress lines")
    b.set_defaults(func=_cmd_budget)

    r = sub.add_parser("replay", help="run a recorded session through the x86 firmware "
                                      "(fh_replay) and optionally compare with the reference")
    r.add_argument("session", type=input_file, metavar="SESSION.mcap")
    r.add_argument("--out", type=output_file, default=None, metavar="POSES.npz",
                   help="write the firmware's poses, statuses and start indices")
    r.add_argument("--compare", action="store_true",
                   help="also run the float reference and report the differences")
    r.add_argument("--placement", choices=("self", "nominal"), default="self",
                   help="hub placement given to both: self-calibrated on this recording "
                        "by the reference (default) or the glove's nominal one")
    r.add_argument("--multiplier", type=int_range(1, FIRMWARE_MAX_MULTIPLIER), default=3,
                   help=f"upsampling multiplier of the tunnel tables (3; the firmware takes "
                        f"1..{FIRMWARE_MAX_MULTIPLIER})")
    r.set_defaults(func=_cmd_replay)

    v = sub.add_parser("device", help="talk to a glove's device over the link (or the x86 "
                                      "fiberhand-fw-sim)")
    where = v.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", type=port_url,
                       help="serial device path or socket://host:port (pyserial URL)")
    where.add_argument("--usb", metavar="VID:PID[:SERIAL]",
                       help="the USB device (libusb), e.g. 1209:0001 or 1209:0001:FH-L1-0007")
    v.add_argument("--timeout", type=positive_seconds, default=5.0,
                   help="seconds to wait for a reply (5)")
    v.add_argument("--quiet", action="store_true", help="no progress lines")
    vs = v.add_subparsers(dest="action", required=True, metavar="ACTION")
    vs.add_parser("info", help="glove id, hardware, firmware version and build, the "
                               "calibration's state (loaded or none, sequence, size, sha256)")
    a = vs.add_parser("log", help="the device's event log, one line per event: boots, "
                                  "calibration writes and refusals, unlocks, resets "
                                  "(kept in the device's flash across power cuts)")
    a.add_argument("--from", dest="from_sequence", type=int_range(0, 2**32 - 1), default=0,
                   metavar="SEQ", help="only events from this sequence number on")
    vs.add_parser("counters", help="link and pipeline counters since boot")
    vs.add_parser("reset", help="forget the previous frame")
    a = vs.add_parser("read-calib", help="save the device's calibration record")
    a.add_argument("file", type=output_file, metavar="OUT.pb")
    a = vs.add_parser("write-calib", help="write a calibration record: its digest and fields "
                                          "checked first, verified after (by default)")
    a.add_argument("file", type=input_file, metavar="CALIB.pb")
    a.add_argument("--no-verify", action="store_true", help="skip the read-back")
    a.add_argument("--station-key", type=Path, default=os.environ.get("FIBERHAND_STATION_KEY"),
                   metavar="KEY", help="the station's key file (64 hex digits; default "
                   "$FIBERHAND_STATION_KEY): unlocks the factory calibration for this write")
    a = vs.add_parser("verify", help="compare the device's calibration with a file (the "
                                     "sha256 the device reports, then the bytes read back)")
    a.add_argument("file", type=input_file, metavar="CALIB.pb")
    a = vs.add_parser("replay", help="run a recording's frames through the device, one "
                                     "command each (resent when lost: every frame answered)")
    a.add_argument("file", type=input_file, metavar="SESSION.mcap")
    a.add_argument("--out", type=output_file, default=None, metavar="POSES.npz")
    a = vs.add_parser("stream", help="stream poses: the device's own frames, or a recording's "
                                     "sent as the interrogator would (not resent when lost)")
    a.add_argument("--session", dest="file", type=input_file, default=None,
                   metavar="SESSION.mcap")
    a.add_argument("--seconds", type=positive_seconds, default=10.0,
                   help="without --session: stop after this long without a pose (10)")
    a.add_argument("--out", type=output_file, default=None, metavar="POSES.npz")
    v.set_defaults(func=_cmd_device)

    from fiberhand.canbridge.commands import add_commands as add_can_commands

    add_can_commands(sub)
    from fiberhand.station.commands import add_commands as add_calibrate_commands

    add_calibrate_commands(sub)
    from fiberhand.device.calib_commands import add_commands as add_calib_commands

    add_calib_commands(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fiberhand`` console script; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse refused the arguments (2) or printed --help (0)
        return exc.code if isinstance(exc.code, int) else EXIT_USER_ERROR
    try:
        status: int = args.func(args)
        sys.stdout.flush()
    except BrokenPipeError:
        # The reader closed the pipe (``fiberhand glove | head``): nothing left to say.
        # Point stdout at devnull so the interpreter's final flush does not fail too.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (GloveFormatError, ValueError, UserError) as exc:
        message = " ".join(str(exc).split())  # one line, whatever the message holds
        print(f"fiberhand: error: {message}", file=sys.stderr)
        return EXIT_USER_ERROR
    return status
