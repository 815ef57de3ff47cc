"""Golden vectors for the firmware's stages: inputs and the float reference's answers.

    build/venv/bin/python tools/goldens/make_goldens.py [--out DIR]

Shape (``shape.bin``): each fiber-frame's wavelengths rounded to pm x 2^8
with the interrogator's valid flags, and `curvature_from_wavelengths` of the
rounded values. Layout: "FHGS", u16 version 1, u16 records; per record u8
digit, i32 wavelengths[3][26], u8 valid[3][26], f64 common[26], f64 k1[26],
f64 k2[26] (NaN where missing), u8 missing[26].

Bishop integration (``bishop.bin``), for the same fiber-frames in the same
order: `reconstruct_shape` of the rounded wavelengths (missing gratings
filled), its 1 mm curvature rounded to 2^-30 /mm, and `integrate_bishop` of
the rounded values (so also the reference's points for the whole shape
stage). Both files end with MASKED_COPIES fiber-frames with peaks removed. Layout:
"FHGB", u16 version 1, u16 records; per record u8 digit, u16 n, i32 k1[n],
i32 k2[n], f64 points[n][3].

Forward kinematics (``fk.bin``): the 205 x 92 mm scaled hand (base, bones in
Q15.16; thumb rest rotation Q1.30; palm centre, dorsum Q15.16; locator
fractions Q1.30, heights Q15.16; i32, once) and FK_POSES random poses:
theta (i32[28]: angles Q3.28 rad, root translation Q15.16 mm) and the
reference `forward` of the rounded shape and theta: f64 landmarks[21][3],
f64 locators[14][3], f64 joint_axes[28][3], f64 joint_origins[28][3] (the
Jacobians' revolute axes and points). Magic "FHGK".

Inverse kinematics (``ik.bin``, magic "FHGI", `ik_records`): once the
session's scaled hand (the FK shape block layout), the nominal placement
(i32 R[9] Q1.30, i32 t[3] Q15.16), u16 n fiber points and f64 cold[28] (the
reference's `root_for_placement`); per frame u8 digit mask, u8 has_previous,
i32 initial[28], i32 previous[28] (theta raw formats), i32 fibers[digits in
mask][n][3] (Q15.16 mm, hub frame), then the reference's f64 theta[28], f64
landmarks[21][3], f64 cost, u8 iterations, u8 converged.

Link frames (``link.bin``, magic "FHGL", `link_records`): payloads and the
bytes the host's `encode_frame` sends for them, which the firmware's encoder
must reproduce and its reader decode.

Device messages (``proto.bin``, magic "FHGP", `proto_records`): messages
of proto/fiberhand/v1/device.proto serialized by Google protobuf, which the
firmware decodes with nanopb and re-encodes byte for byte.

Calibration record (``calibration.bin``, magic "FHGC", `calibration_records`):
the record the host builds for the device's store, which the firmware
parses in place (tables, placement, hand), without the digest every record
has carried since issue 20 (`unsealed`): the file stays as it was, the
firmware's tests seal it as the host does (firmware/tests/sealed_record.hpp)
and also use it as a record from before the digest.

Registration (``registration.bin``):
Inputs are real reconstructions: a short simulated session (seeded, default
error sources) is reconstructed by the float reference (`reconstruct_shape`),
each fiber rounded to Q15.16 mm, and `register_fiber` (full range, nominal
x3 tables) run on the *rounded* points, so firmware and reference see the
same bytes. ``DIR/goldens.json`` holds each file's sha256 and record count,
the provenance and the tolerances the firmware tests apply.

Layout, little-endian: "FHGR", u16 version 1, u16 records; per record u8
digit, u8 ok, u16 n_points, i32 start_index (upsampled, -1 if failed),
f64 R[9] (row-major, local -> hub), f64 t[3] mm, f64 ssr_mm2, then
i32 points[n_points][3] (Q15.16 mm, fiber-local).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import struct
import sys
import tempfile
from pathlib import Path

import numpy as np
from fiberhand.device.calibration import Provenance, calibration_record, unsealed
from fiberhand.device.framing import MAX_PAYLOAD, encode_frame
from fiberhand.fiberpath import root_for_placement
from fiberhand.firmware.encode import (
    placement_bytes,
    rounded_placement,
    rounded_shape,
    shape_bytes,
    theta_raw,
    theta_value,
)
from fiberhand.glove import DIGITS, load_glove
from fiberhand.handmodel import LOWER_LIMITS, UPPER_LIMITS, HandShape, forward, scale_hand
from fiberhand.ik import solve_frame
from fiberhand.recording import Session
from fiberhand.reference import register_session
from fiberhand.registration import build_tunnel_tables, register_fiber
from fiberhand.shape import reconstruct_shape
from fiberhand.shape.bishop import integrate_bishop
from fiberhand.shape.curvature import curvature_from_wavelengths
from fiberhand.simulator._synthetic import short_session
from fiberhand.simulator.sensor import ErrorModel

REPO = Path(__file__).resolve().parents[2]
DEFAULT_OUT = REPO / "firmware" / "tests" / "golden"
SECONDS = 1.0  # 60 frames x 5 fibers
SEED = 17
Q16 = 65536.0
WL_Q = 256.0
#: What the firmware tests demand (firmware/tests/test_*_golden.cpp).
TOLERANCES = {"start_index_agreement": 0.99, "fiber_mm_when_index_agrees": 0.01,
              "grating_curvature_per_mm": 2e-9, "bishop_points_mm": 1e-3,
              "ik_fingertip_mm_p99": 0.01, "ik_fingertip_mm_max": 0.1}


def _session() -> Session:
    with tempfile.TemporaryDirectory() as tmp:
        return short_session(Path(tmp) / "golden.mcap", ErrorModel(), SECONDS, SEED)[1]


#: Fiber-frames repeated with peaks removed (one core of 1-5 gratings, inside the
#: reconstruct policy) so the firmware's missing-grating fill is checked too.
MASKED_COPIES = 40
FK_POSES = 200  # random poses over the joint limits, any root
IK_COLD_EVERY = 15  # IK golden frames that start cold (no previous solution)
IK_DROP_EVERY = 7   # IK golden frames with one digit's fiber dropped


def shape_inputs(session: Session) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(digit, valid (26, 3), wavelengths (26, 3) pm) per fiber-frame, then masked copies."""
    frames = [(d, session.valid[k, d].copy(), session.wavelengths_pm[k, d].copy())
              for k in np.flatnonzero(session.has_wavelengths) for d in range(len(DIGITS))]
    rng = np.random.default_rng(SEED)
    masked = []
    for d, valid, wl in frames[:MASKED_COPIES]:
        v = valid.copy()
        count = int(rng.integers(1, 6))
        for g in rng.choice(np.arange(2, 24, 2), size=count, replace=False):  # no runs, ends kept
            v[g, int(rng.integers(0, 3))] = False
        masked.append((d, v, wl))
    return frames + masked


def _rounded(valid_gc: np.ndarray, wl_gc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(valid (3, 26), wavelengths (3, 26) as pm x 2^8 integers; nominal where lost)."""
    valid = valid_gc.T
    wl = np.where(valid, wl_gc.T, load_glove().fiber.bragg_nominal_pm)
    return valid, np.round(wl * WL_Q).astype(np.int32)


def shape_records(session: Session) -> list[bytes]:
    glove = load_glove()
    out = []
    for d, valid_gc, wl_gc in shape_inputs(session):
        valid, q = _rounded(valid_gc, wl_gc)
        solved = curvature_from_wavelengths(np.where(valid, q / WL_Q, np.nan), glove.fiber)
        out.append(struct.pack("<B", d) + q.astype("<i4").tobytes()
                   + valid.astype(np.uint8).tobytes()
                   + solved.common_mode_strain.astype("<f8").tobytes()
                   + solved.k1k2_per_mm[:, 0].astype("<f8").tobytes()
                   + solved.k1k2_per_mm[:, 1].astype("<f8").tobytes()
                   + solved.missing.astype(np.uint8).tobytes())
    return out


def bishop_records(session: Session) -> list[bytes]:
    glove = load_glove()
    out = []
    for d, valid_gc, wl_gc in shape_inputs(session):
        valid, q = _rounded(valid_gc, wl_gc)
        shape = reconstruct_shape(np.where(valid, q / WL_Q, np.nan), glove.fiber)
        if not shape.ok or shape.curvature_k1k2 is None:
            raise SystemExit("a golden fiber-frame failed reconstruction; change SEED")
        k = np.round(shape.curvature_k1k2 * 2.0**30).astype(np.int32)
        points, _ = integrate_bishop(k / 2.0**30, glove.fiber.spacing_mm)
        out.append(struct.pack("<BH", d, k.shape[0]) + k[:, 0].astype("<i4").tobytes()
                   + k[:, 1].astype("<i4").tobytes() + points.astype("<f8").tobytes())
    return out


def _shape_block(shape: HandShape) -> tuple[bytes, HandShape]:
    """The firmware's HandShapeQ bytes, and the shape those rounded values describe."""
    return shape_bytes(shape), rounded_shape(shape)


def fk_records() -> tuple[bytes, list[bytes]]:
    """The hand shape block and per pose: theta (rounded) and the reference FK of it."""
    rng = np.random.default_rng(SEED)
    block, exact = _shape_block(scale_hand(205.0, 92.0))
    out = []
    for _ in range(FK_POSES):
        theta = np.zeros(28)
        lo, hi = LOWER_LIMITS[6:], UPPER_LIMITS[6:]  # the root has no limits
        theta[6:] = lo + (hi - lo) * rng.uniform(size=22)
        theta[0:3] = rng.uniform(-np.pi, np.pi, 3)
        theta[3:6] = rng.uniform(-300.0, 300.0, 3)
        raw = theta_raw(theta)
        pose = forward(exact, theta_value(raw))
        out.append(raw.astype("<i4").tobytes() + pose.landmarks.astype("<f8").tobytes()
                   + pose.locators.astype("<f8").tobytes()
                   + pose.joint_axes.astype("<f8").tobytes()
                   + pose.joint_origins.astype("<f8").tobytes())
    return block, out


def ik_records(session: Session) -> tuple[bytes, list[bytes]]:
    """The IK's fixed inputs and, per glove frame, one solve of the float reference.

    Fibers are the reference's registrations of the golden session rounded to
    Q15.16; the hand is the session's scaled model and the hub sits at the
    glove's nominal placement (rounded to Q1.30 / Q15.16). Frames run in
    order, each warm-started from the reference's (rounded) previous answer
    with the previous-frame term on; every IK_COLD_EVERY-th frame starts cold
    and a few frames drop a digit, so held joints are covered.
    """
    glove = load_glove()
    meta = session.metadata
    block, exact = _shape_block(scale_hand(meta.hand_length_mm, meta.hand_breadth_mm))
    nominal = glove.hub.placement
    placement = rounded_placement(nominal)
    cold = root_for_placement(placement)
    registered = register_session(session, glove.fiber, build_tunnel_tables(glove, 3))
    rng = np.random.default_rng(SEED)
    n = glove.fiber.n_points
    head = block + placement_bytes(placement) + struct.pack("<H", n) + cold.astype("<f8").tobytes()
    out = []
    previous: np.ndarray | None = None
    for g in range(registered.t_ns.size):
        raw_fibers = {d: np.round(f * Q16).astype(np.int32)
                      for d, f in registered.frame(g).items() if f is not None}
        if g % IK_DROP_EVERY == IK_DROP_EVERY - 1 and len(raw_fibers) > 1:
            del raw_fibers[DIGITS[int(rng.integers(0, len(DIGITS)))]]
        if not raw_fibers:
            continue
        cold_start = previous is None or g % IK_COLD_EVERY == 0
        initial_raw = theta_raw(cold if cold_start or previous is None else previous)
        previous_raw = np.zeros(28, dtype=np.int32) if cold_start else initial_raw
        fibers = {d: raw_fibers[d] / Q16 if d in raw_fibers else None for d in DIGITS}
        result = solve_frame(exact, fibers, placement=placement,
                             initial=theta_value(initial_raw),
                             previous=None if cold_start else theta_value(previous_raw),
                             gap_s=None if cold_start else 1.0 / 60.0)
        previous = result.theta
        mask = sum(1 << i for i, d in enumerate(DIGITS) if d in raw_fibers)
        rec = struct.pack("<BB", mask, int(not cold_start)) + initial_raw.astype("<i4").tobytes()
        rec += previous_raw.astype("<i4").tobytes()
        rec += b"".join(raw_fibers[d].astype("<i4").tobytes() for d in DIGITS if d in raw_fibers)
        rec += (result.theta.astype("<f8").tobytes()
                + forward(exact, result.theta).landmarks.astype("<f8").tobytes()
                + struct.pack("<dBB", result.cost, result.iterations, int(result.converged)))
        out.append(rec)
    return head, out


def link_records() -> tuple[bytes, list[bytes]]:
    """Frames as the host encodes them (fiberhand.device.framing), for the firmware to match.

    Payload sizes around the COBS block length (253-255, 508) and the limit,
    all-zero, zero-free and random payloads. Per record: u16 sequence, u8
    type, u16 length, payload, u16 wire length, wire bytes (delimiter included).
    """
    rng = np.random.default_rng(SEED)
    sizes = [0, 1, 2, 253, 254, 255, 256, 508, 509, 1000, MAX_PAYLOAD]
    out = []
    for i, n in enumerate(sizes * 3):
        kind = i // len(sizes)
        if kind == 0:
            payload = bytes(n)  # all zero
        elif kind == 1:
            payload = bytes(rng.integers(1, 256, n, dtype=np.uint8))  # no zero
        else:
            payload = bytes(rng.integers(0, 256, n, dtype=np.uint8))
        seq, type_ = int(rng.integers(0, 1 << 16)), int(rng.integers(0, 256))
        wire = encode_frame(seq, type_, payload)
        out.append(struct.pack("<HBH", seq, type_, n) + payload + struct.pack("<H", len(wire))
                   + wire)
    return b"", out


#: Values the firmware's proto test checks after decoding (tests/test_proto.cpp).
PROTO_T_NS = -123_456_789_012
PROTO_BUILD_ID = "0123456789abcdef0123456789abcdef01234567"


def proto_records() -> tuple[bytes, list[bytes]]:
    """Device messages as Google protobuf serializes them, for nanopb to decode and re-encode.

    Per record: u8 kind (1 DeviceInfo, 2 DeviceWavelengthFrame, 3 PoseFrame,
    4 DeviceCounters), u16 length, the serialized message.
    """
    from fiberhand.recording._pb.fiberhand.v1 import device_pb2 as pb

    rng = np.random.default_rng(SEED)
    info = pb.DeviceInfo(hardware_version="FH-MCU rev A", firmware_version="0.1.0",
                         glove_id=bytes(range(16)), handedness=pb.HANDEDNESS_RIGHT,
                         build_id=PROTO_BUILD_ID, calibration_schema=1, link_max_payload=2048)
    shifts = rng.integers(-(1 << 22), 1 << 22, 390).tolist()
    valid_bits = rng.integers(0, 256, 49, dtype=np.uint8).tobytes()
    frame = pb.DeviceWavelengthFrame(t_ns=PROTO_T_NS, present=0b10111, shift_q8=shifts,
                                     valid_bits=valid_bits)
    pose = pb.PoseFrame(t_ns=PROTO_T_NS, solved=True, converged=False, iterations=10,
                        status=[0, 1, 2, 3, 4], detail=[0, 0, 2, 5, 0],
                        start_index=[12, -1, 300, 0, 451],
                        digit_rms_q16=rng.integers(0, 1 << 20, 5).tolist(),
                        theta=rng.integers(-(1 << 31), 1 << 31, 28).tolist(),
                        landmarks_q16=rng.integers(-(1 << 24), 1 << 24, 63).tolist(),
                        pipeline_us=366)
    counters = pb.DeviceCounters(frames_received=10886, link_crc_errors=3, link_lost=7,
                                 frames_solved=10886, registration_failures=0)
    out = []
    for kind, msg in enumerate((info, frame, pose, counters), start=1):
        blob = msg.SerializeToString()
        out.append(struct.pack("<BH", kind, len(blob)) + blob)
    return b"", out


GLOVE_ID = "FH-L1-0042"


def calibration_records(session: Session) -> tuple[bytes, list[bytes]]:
    """One CalibrationRecord as the host builds it (fiberhand.device.calibration).

    The built-in glove's x3 tables, the golden session's scaled hand and the
    nominal placement (as ik.bin), glove id GLOVE_ID. One record: u32 length,
    the serialized record without its digest (the module's docstring says why).
    """
    glove = load_glove()
    meta = session.metadata
    record = calibration_record(
        GLOVE_ID, build_tunnel_tables(glove, 3),
        scale_hand(meta.hand_length_mm, meta.hand_breadth_mm),
        rounded_placement(glove.hub.placement), meta.hand_length_mm, meta.hand_breadth_mm,
        provenance=Provenance(source="golden", station_id="goldens"))
    record = unsealed(record)
    return b"", [struct.pack("<I", len(record)) + record]


def records(session: Session) -> list[bytes]:
    glove = load_glove()
    tables = build_tunnel_tables(glove, 3)
    out = []
    for k in np.flatnonzero(session.has_wavelengths):
        for d, digit in enumerate(DIGITS):
            wl = np.where(session.valid[k, d], session.wavelengths_pm[k, d], np.nan)
            shape = reconstruct_shape(wl.T, glove.fiber)
            if not shape.ok or shape.points is None:
                continue
            raw = np.round(shape.points * Q16).astype(np.int32)
            result = register_fiber(raw / Q16, tables[digit])
            ok = result.ok
            r = result.rotation if ok else np.full((3, 3), np.nan)
            t = result.translation_mm if ok else np.full(3, np.nan)
            head = struct.pack("<BBHi", d, int(ok), raw.shape[0],
                               result.start_index if ok else -1)
            out.append(head + struct.pack("<13d", *r.reshape(-1), *t, result.ssr_mm2)
                       + raw.astype("<i4").tobytes())
    return out


def write(out_dir: Path) -> dict[str, object]:
    session = _session()
    out_dir.mkdir(parents=True, exist_ok=True)
    files: dict[str, dict[str, object]] = {}
    for name, magic, recs in (("registration.bin", b"FHGR", records(session)),
                              ("shape.bin", b"FHGS", shape_records(session)),
                              ("bishop.bin", b"FHGB", bishop_records(session))):
        blob = magic + struct.pack("<HH", 1, len(recs)) + b"".join(recs)
        (out_dir / name).write_bytes(blob)
        files[name] = {"sha256": hashlib.sha256(blob).hexdigest(), "records": len(recs)}
    for name, magic, (block, recs) in (("fk.bin", b"FHGK", fk_records()),
                                       ("ik.bin", b"FHGI", ik_records(session)),
                                       ("link.bin", b"FHGL", link_records()),
                                       ("proto.bin", b"FHGP", proto_records()),
                                       ("calibration.bin", b"FHGC",
                                        calibration_records(session))):
        blob = magic + struct.pack("<HH", 1, len(recs)) + block + b"".join(recs)
        (out_dir / name).write_bytes(blob)
        files[name] = {"sha256": hashlib.sha256(blob).hexdigest(), "records": len(recs)}
    index: dict[str, object] = {
        "files": files,
        "generator": "tools/goldens/make_goldens.py",
        "source": f"simulator short_session, default error sources, {SECONDS} s, seed {SEED}; "
                  "shape: wavelengths rounded to pm x 2^8, curvature_from_wavelengths; "
                  "registration: reconstruct_shape, points rounded to Q15.16, register_fiber "
                  "x3 full range",
        "tolerances": TOLERANCES,
    }
    (out_dir / "goldens.json").write_text(json.dumps(index, indent=1) + "\n", encoding="utf-8")
    return index


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    index = write(args.out)
    files = index["files"]
    assert isinstance(files, dict)
    for name, info in files.items():
        print(f"wrote {info['records']} records to {args.out / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
