"""Tunnel tables: the firmware's per-digit registration templates.

One :class:`TunnelTable` per digit holds the upsampled tunnel centerline
(hub frame), its curvature and the search range, all in *upsampled*
indices. This file is the single definition of the table's binary layout
and quantisation (README.md, "Table layout"); the firmware's reader and the
host's calibration writer both follow it.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from fiberhand.glove.description import DIGITS, Glove, TunnelSpec
from fiberhand.registration.kernels import FloatArray, discrete_curvature, upsample

Alignment = tuple[FloatArray, FloatArray]
"""A rigid transform (R (3, 3) proper rotation, t (3,) mm) applied as p' = R p + t."""

MAGIC = b"FHTT"  # FiberHand Tunnel Table
LAYOUT_VERSION = 1

POINT_FRAC_BITS = 16  # points: int32 Q15.16 mm, LSB 2^-16 mm, range [-32768, 32768) mm
CURVATURE_FRAC_BITS = 30  # curvature: int32, LSB 2^-30 /mm, range [-2, 2) /mm
ROTATION_FRAC_BITS = 30  # alignment rotation entries: int32 Q1.30, range [-2, 2)

FLAG_ALIGNED = 1 << 0  # an alignment was applied to the tunnel before upsampling
FLAG_LEFT = 1 << 1  # the table belongs to a left glove (mirrored tunnels)
_KNOWN_FLAGS = FLAG_ALIGNED | FLAG_LEFT

# magic, version, digit, multiplier, L, search lo, search hi, flags,
# source sha256, alignment R (9, Q1.30), alignment t (3, Q15.16)
_HEADER = struct.Struct("<4sHBBHHHH32s9i3i")
HEADER_SIZE = _HEADER.size  # 96
CRC_SIZE = 4


def table_size_bytes(n_points: int) -> int:
    """Size of a serialised table with L = ``n_points`` template points: 92 + 16 L."""
    return HEADER_SIZE + 12 * n_points + 4 * (n_points - 2) + CRC_SIZE


def _quantise(values: FloatArray, frac_bits: int, field: str) -> np.ndarray:
    """Round to nearest (ties to even, ``np.rint``) at LSB 2^-frac_bits; int32 or ValueError."""
    q = np.rint(np.asarray(values, dtype=np.float64) * float(1 << frac_bits))
    lim = float(1 << 31)
    if not np.all(np.isfinite(q)) or np.any(q < -lim) or np.any(q > lim - 1.0):
        bound = 2.0 ** (31 - frac_bits)
        raise ValueError(f"{field} outside the int32 range [-{bound}, {bound}) of its format")
    return q.astype("<i4")


def _dequantise(q: np.ndarray, frac_bits: int) -> FloatArray:
    return np.asarray(q, dtype=np.float64) / float(1 << frac_bits)


def check_alignment(alignment: Alignment) -> Alignment:
    """Validate a rigid transform: R a proper rotation (to 1e-8, above Q1.30 rounding), t (3,)."""
    r = np.asarray(alignment[0], dtype=np.float64)
    t = np.asarray(alignment[1], dtype=np.float64)
    if r.shape != (3, 3) or t.shape != (3,):
        raise ValueError(f"alignment must be (R (3, 3), t (3,)), got {r.shape}, {t.shape}")
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(t))):
        raise ValueError("alignment contains non-finite values")
    if np.max(np.abs(r.T @ r - np.eye(3))) > 1e-8 or np.linalg.det(r) <= 0.0:
        raise ValueError("alignment rotation must be a proper rotation (R^T R = I, det R = +1)")
    return r, t


@dataclass(frozen=True, eq=False)
class TunnelTable:
    """The registration template of one digit (hub frame, upsampled indices).

    ``points_mm`` (L, 3) is the tunnel centerline upsampled ``multiplier``
    times (L = (N - 1) * multiplier + 1 for an N-point 1 mm tunnel);
    ``curvature_per_mm`` (L - 2,) its circumcircle curvature, entry i for
    point i + 1. ``search_range`` is the inclusive range of start indices j
    on the upsampled fiber (``TunnelSpec.search_range * multiplier``).
    ``alignment`` records the rigid transform already applied to the tunnel
    points (provenance; None = the design tunnel), ``source_sha256`` the
    glove description's checksum and ``handedness`` its side.
    """

    digit: str
    multiplier: int
    points_mm: FloatArray
    curvature_per_mm: FloatArray
    search_range: tuple[int, int]
    alignment: Alignment | None = None
    source_sha256: str = ""
    handedness: str = "right"

    def __post_init__(self) -> None:
        if self.digit not in DIGITS:
            raise ValueError(f"unknown digit {self.digit!r}; expected one of {DIGITS}")
        if not 1 <= self.multiplier <= 255:
            raise ValueError(f"multiplier must be 1..255, got {self.multiplier}")
        n = self.points_mm.shape[0] if self.points_mm.ndim == 2 else -1
        if self.points_mm.shape != (n, 3) or n < 3:
            raise ValueError(f"points_mm must have shape (L >= 3, 3), got {self.points_mm.shape}")
        if (n - 1) % self.multiplier:
            raise ValueError(f"L = {n} is not (N - 1) * {self.multiplier} + 1")
        if self.curvature_per_mm.shape != (n - 2,):
            raise ValueError(f"curvature_per_mm must have shape ({n - 2},)")
        lo, hi = self.search_range
        if not 0 <= lo <= hi <= 0xFFFF:
            raise ValueError(f"search_range [{lo}, {hi}] must satisfy 0 <= lo <= hi <= 65535")
        if self.handedness not in ("right", "left"):
            raise ValueError(f"handedness must be 'right' or 'left', got {self.handedness!r}")
        if self.source_sha256 and len(bytes.fromhex(self.source_sha256)) != 32:
            raise ValueError("source_sha256 must be 64 hex digits or empty")
        if self.alignment is not None:
            check_alignment(self.alignment)

    @property
    def n_points(self) -> int:
        """L, the number of upsampled template points."""
        return int(self.points_mm.shape[0])

    def to_bytes(self) -> bytes:
        """Serialise in the quantised little-endian layout (README "Table layout").

        Raises ValueError if a value does not fit its fixed-point format.
        """
        n = self.n_points
        if n > 0xFFFF:
            raise ValueError(f"L = {n} does not fit the u16 length field")
        flags = (FLAG_ALIGNED if self.alignment is not None else 0) | (
            FLAG_LEFT if self.handedness == "left" else 0
        )
        r, t = self.alignment if self.alignment is not None else (np.eye(3), np.zeros(3))
        header = _HEADER.pack(
            MAGIC, LAYOUT_VERSION, DIGITS.index(self.digit), self.multiplier, n,
            self.search_range[0], self.search_range[1], flags,
            bytes.fromhex(self.source_sha256) if self.source_sha256 else bytes(32),
            *(int(v) for v in _quantise(r.reshape(-1), ROTATION_FRAC_BITS, "alignment R")),
            *(int(v) for v in _quantise(t, POINT_FRAC_BITS, "alignment t")),
        )
        body = (
            header
            + _quantise(self.points_mm.reshape(-1), POINT_FRAC_BITS, "points_mm").tobytes()
            + _quantise(self.curvature_per_mm, CURVATURE_FRAC_BITS, "curvature_per_mm").tobytes()
        )
        return body + struct.pack("<I", zlib.crc32(body))

    @classmethod
    def from_bytes(cls, data: bytes) -> TunnelTable:
        """Parse and validate a serialised table (magic, version, length, CRC, fields).

        Raises ValueError with the reason; values are the dequantised ones.
        """
        data = bytes(data)
        if len(data) < HEADER_SIZE + CRC_SIZE:
            raise ValueError(
                f"tunnel table truncated: {len(data)} bytes, header + CRC need "
                f"{HEADER_SIZE + CRC_SIZE}"
            )
        fields = _HEADER.unpack_from(data, 0)
        magic, version, digit_index, multiplier, n, lo, hi, flags, sha = fields[:9]
        if magic != MAGIC:
            raise ValueError(f"not a tunnel table: magic {magic!r}, expected {MAGIC!r}")
        if version != LAYOUT_VERSION:
            raise ValueError(f"tunnel table layout version {version} is not supported "
                             f"(this reader knows {LAYOUT_VERSION})")
        if n < 3:
            raise ValueError(f"tunnel table length field L = {n} is below 3")
        expected = table_size_bytes(n)
        if len(data) != expected:
            raise ValueError(f"tunnel table is {len(data)} bytes, but L = {n} needs {expected}")
        (stored_crc,) = struct.unpack_from("<I", data, expected - CRC_SIZE)
        actual_crc = zlib.crc32(data[: expected - CRC_SIZE])
        if stored_crc != actual_crc:
            raise ValueError(f"tunnel table CRC mismatch: stored {stored_crc:#010x}, "
                             f"computed {actual_crc:#010x}; the table is corrupted")
        if digit_index >= len(DIGITS):
            raise ValueError(f"tunnel table digit index {digit_index} is not 0..{len(DIGITS) - 1}")
        if flags & ~_KNOWN_FLAGS:
            raise ValueError(f"tunnel table has unknown flag bits {flags & ~_KNOWN_FLAGS:#06x}")
        q = np.frombuffer(data, dtype="<i4", count=3 * n, offset=HEADER_SIZE)
        k = np.frombuffer(data, dtype="<i4", count=n - 2, offset=HEADER_SIZE + 12 * n)
        alignment = None
        if flags & FLAG_ALIGNED:
            r = _dequantise(np.array(fields[9:18]), ROTATION_FRAC_BITS).reshape(3, 3)
            t = _dequantise(np.array(fields[18:21]), POINT_FRAC_BITS)
            alignment = (r, t)
        return cls(
            digit=DIGITS[digit_index],
            multiplier=multiplier,
            points_mm=_dequantise(q, POINT_FRAC_BITS).reshape(n, 3),
            curvature_per_mm=_dequantise(k, CURVATURE_FRAC_BITS),
            search_range=(lo, hi),
            alignment=alignment,
            source_sha256="" if sha == bytes(32) else sha.hex(),
            handedness="left" if flags & FLAG_LEFT else "right",
        )

    def quantized(self) -> TunnelTable:
        """The table as the firmware sees it: ``from_bytes(to_bytes())``."""
        return TunnelTable.from_bytes(self.to_bytes())


def build_tunnel_table(
    tunnel: TunnelSpec,
    multiplier: int = 3,
    alignment: Alignment | None = None,
    source_sha256: str = "",
    handedness: str = "right",
) -> TunnelTable:
    """The table of one tunnel: align (p' = R p + t), upsample, take curvature.

    Cost: one :func:`upsample` and one :func:`discrete_curvature` of the tunnel.
    """
    pts = np.asarray(tunnel.points_mm, dtype=np.float64)
    if alignment is not None:
        r, t = check_alignment(alignment)
        pts = pts @ r.T + t
        alignment = (r.copy(), t.copy())
    up = upsample(pts, multiplier)
    lo, hi = tunnel.search_range
    return TunnelTable(
        digit=tunnel.digit,
        multiplier=multiplier,
        points_mm=up,
        curvature_per_mm=discrete_curvature(up),
        search_range=(lo * multiplier, hi * multiplier),
        alignment=alignment,
        source_sha256=source_sha256,
        handedness=handedness,
    )


def build_tunnel_tables(
    glove: Glove,
    multiplier: int = 3,
    alignment: Alignment | Mapping[str, Alignment] | None = None,
) -> dict[str, TunnelTable]:
    """Tables for every digit of a glove, keyed by digit in DIGITS order.

    ``alignment`` is one rigid transform (R, t) applied to every tunnel
    (p' = R p + t, before upsampling), or a mapping digit -> transform for
    per-tunnel alignments (digits not in the mapping are left unaligned).
    """
    tables: dict[str, TunnelTable] = {}
    for digit in DIGITS:
        if alignment is None or isinstance(alignment, tuple):
            a = alignment
        else:
            a = alignment.get(digit)
        tables[digit] = build_tunnel_table(
            glove.tunnel(digit), multiplier, a, glove.checksum, glove.handedness
        )
    return tables

