"""``fiberhand calib inspect / validate / seal`` (registered by fiberhand.cli): a
calibration record file on its own, without a device.

    fiberhand calib inspect CALIB.pb
    fiberhand calib validate CALIB.pb [--glove-id ID]
    fiberhand calib seal OLD.pb --out NEW.pb [--force]

``inspect`` prints every field, its provenance and its digests (exit 0 when
the bytes decode as a record, whatever its digest says: the digest line says
it). ``validate`` runs the check the host runs before it writes a record to
a device (`calibration.check_record`: its own digest first, then every field
the device checks): exit 0 and one line, or exit 2 and one line naming the
file and the reason. ``seal`` gives a record from before digests its digest,
after the same field checks; seal only a file you trust: the digest proves
the bytes have not changed since sealing, not that they were right.
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path
from typing import Any

from fiberhand.userinput import UserError, input_file, output_file


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise UserError(f"{path}: cannot read: {exc.strerror or exc}") from exc


def _cmd_inspect(args: argparse.Namespace) -> int:
    from fiberhand.device.inspect import record_lines

    record = _read(args.file)
    try:
        lines = record_lines(record, str(args.file))
    except ValueError as exc:
        raise UserError(f"{args.file}: {exc}") from exc
    for line in lines:
        print(line)
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from fiberhand.device.calibration import RecordError, check_record, glove_id_bytes

    record = _read(args.file)
    try:
        rec = check_record(record)
        if args.glove_id is not None and bytes(rec.glove_id) != glove_id_bytes(args.glove_id):
            glove = bytes(rec.glove_id).rstrip(b"\x00").decode(errors="replace")
            raise RecordError(f"it is glove {glove}'s calibration, not {args.glove_id}'s")
    except RecordError as exc:
        raise UserError(f"{args.file}: {exc}") from exc
    glove = bytes(rec.glove_id).rstrip(b"\x00").decode(errors="replace")
    print(f"{args.file}: ok: glove {glove}, {len(record)} bytes, digest verified, sha256 "
          f"{hashlib.sha256(record).hexdigest()}")
    return 0


def _cmd_seal(args: argparse.Namespace) -> int:
    from fiberhand.device.calibration import (
        VERIFIED,
        RecordError,
        check_record,
        record_integrity,
        seal,
    )

    record = _read(args.file)
    if args.out.exists() and not args.force:
        raise UserError(f"{args.out} exists; pass --force to replace it")
    was = record_integrity(record)
    try:
        check_record(record, require_digest=False)
    except RecordError as exc:
        raise UserError(f"{args.file}: {exc}") from exc
    sealed = record if was == VERIFIED else seal(record)
    try:
        args.out.write_bytes(sealed)
    except OSError as exc:
        raise UserError(f"{args.out}: cannot write: {exc.strerror or exc}") from exc
    what = "already had its digest; copied" if was == VERIFIED else "sealed"
    print(f"{args.file}: {what} -> {args.out} ({len(sealed)} bytes, sha256 "
          f"{hashlib.sha256(sealed).hexdigest()})")
    return 0


def add_commands(sub: Any) -> None:
    c = sub.add_parser("calib", help="a calibration record file: inspect every field and "
                                     "digest, validate it, seal an old one")
    cs = c.add_subparsers(dest="calib_action", required=True, metavar="ACTION")
    a = cs.add_parser("inspect", help="every field of the record, its provenance and digests")
    a.add_argument("file", type=input_file, metavar="CALIB.pb")
    a.set_defaults(func=_cmd_inspect)
    a = cs.add_parser("validate", help="the host's check before a write: exit 0, or 2 and "
                                       "the reason")
    a.add_argument("file", type=input_file, metavar="CALIB.pb")
    a.add_argument("--glove-id", default=None, metavar="ID",
                   help="also require this glove's record")
    a.set_defaults(func=_cmd_validate)
    a = cs.add_parser("seal", help="give a record from before digests its digest (after "
                                   "checking its fields)")
    a.add_argument("file", type=input_file, metavar="OLD.pb")
    a.add_argument("--out", type=output_file, required=True, metavar="NEW.pb")
    a.add_argument("--force", action="store_true", help="replace --out if it exists")
    a.set_defaults(func=_cmd_seal)
