"""The session's metadata (who, what, which glove, which settings) and its proto form."""

from __future__ import annotations

import importlib.metadata
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from fiberhand.recording._proto import pb

if TYPE_CHECKING:
    from fiberhand.glove import Glove

#: Version of the recording format written by this code; readers reject newer files.
FORMAT_VERSION = 1

_U32 = 2**32
_U64 = 2**64


def software_version() -> str:
    """The installed fiberhand version ("unknown" outside an installed package)."""
    try:
        return importlib.metadata.version("fiberhand")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class ErrorSource:
    """One simulator error source: its name, whether it is on, and its settings.

    ``parameters`` names carry units (``sigma_pm``); their order is kept.
    """

    name: str
    enabled: bool
    parameters: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("an error source needs a name")
        object.__setattr__(self, "parameters", {k: float(v) for k, v in self.parameters.items()})


@dataclass(frozen=True)
class SessionMetadata:
    """What a recorded session is. Sizes give the frame arrays' shapes.

    Build it from a glove with `SessionMetadata.for_glove`, which fills the
    glove fields, the sizes and (by default) the hub marker names, so no
    number of the glove description is typed twice.
    """

    glove_model: str
    glove_description_version: str
    glove_checksum: str
    handedness: str  # "right" or "left"
    subject_id: str
    hand_length_mm: float
    hand_breadth_mm: float
    session_index: int
    phase: str
    seed: int
    rate_hz: float
    n_gratings: int
    n_cores: int
    n_shape_points: int
    marker_names: tuple[str, ...] = ()
    mocap_rate_hz: float = 0.0
    error_sources: tuple[ErrorSource, ...] = ()
    software_version: str = field(default_factory=software_version)
    format_version: int = FORMAT_VERSION

    def __post_init__(self) -> None:
        object.__setattr__(self, "marker_names", tuple(self.marker_names))
        object.__setattr__(self, "error_sources", tuple(self.error_sources))
        if self.handedness not in ("right", "left"):
            raise ValueError(f"handedness must be 'right' or 'left', not {self.handedness!r}")
        for name in ("n_gratings", "n_cores", "n_shape_points"):
            if not 0 < getattr(self, name) < _U32:
                raise ValueError(f"{name} must be a positive 32-bit count")
        if not 0 <= self.session_index < _U32:
            raise ValueError("session_index must fit in 32 bits unsigned")
        if not 0 <= self.seed < _U64:
            raise ValueError("seed must fit in 64 bits unsigned")
        if not 0 < self.format_version < _U32:
            raise ValueError("format_version must be a positive 32-bit number")
        if len(set(self.marker_names)) != len(self.marker_names):
            raise ValueError("marker names must be unique")
        names = [e.name for e in self.error_sources]
        if len(set(names)) != len(names):
            raise ValueError("error source names must be unique")

    @classmethod
    def for_glove(
        cls,
        glove: Glove,
        *,
        subject_id: str,
        hand_length_mm: float,
        hand_breadth_mm: float,
        session_index: int,
        phase: str,
        seed: int,
        rate_hz: float,
        marker_names: Sequence[str] | None = None,
        mocap_rate_hz: float = 0.0,
        error_sources: Sequence[ErrorSource] = (),
    ) -> SessionMetadata:
        """Metadata for a session simulated with ``glove``; markers default to its hub's."""
        return cls(
            glove_model=glove.glove_model,
            glove_description_version=glove.version,
            glove_checksum=glove.checksum,
            handedness=glove.handedness,
            subject_id=subject_id,
            hand_length_mm=hand_length_mm,
            hand_breadth_mm=hand_breadth_mm,
            session_index=session_index,
            phase=phase,
            seed=seed,
            rate_hz=rate_hz,
            n_gratings=glove.fiber.n_gratings,
            n_cores=len(glove.fiber.core_angles_rad),
            n_shape_points=glove.fiber.n_points,
            marker_names=tuple(glove.hub.marker_names if marker_names is None else marker_names),
            mocap_rate_hz=mocap_rate_hz,
            error_sources=tuple(error_sources),
        )

    @property
    def n_markers(self) -> int:
        return len(self.marker_names)


def metadata_to_proto(m: SessionMetadata) -> pb.SessionMetadata:
    return pb.SessionMetadata(
        format_version=m.format_version,
        software_version=m.software_version,
        glove_model=m.glove_model,
        glove_description_version=m.glove_description_version,
        glove_checksum=m.glove_checksum,
        handedness=m.handedness,
        subject_id=m.subject_id,
        hand_length_mm=m.hand_length_mm,
        hand_breadth_mm=m.hand_breadth_mm,
        session_index=m.session_index,
        phase=m.phase,
        seed=m.seed,
        rate_hz=m.rate_hz,
        mocap_rate_hz=m.mocap_rate_hz,
        error_sources=[
            pb.ErrorSource(
                name=e.name,
                enabled=e.enabled,
                parameters=[pb.NamedValue(name=k, value=v) for k, v in e.parameters.items()],
            )
            for e in m.error_sources
        ],
        marker_names=m.marker_names,
        n_gratings=m.n_gratings,
        n_cores=m.n_cores,
        n_shape_points=m.n_shape_points,
    )


def metadata_from_proto(p: pb.SessionMetadata) -> SessionMetadata:
    """The dataclass of a decoded message; `ValueError` if it is not valid metadata."""
    return SessionMetadata(
        glove_model=p.glove_model,
        glove_description_version=p.glove_description_version,
        glove_checksum=p.glove_checksum,
        handedness=p.handedness,
        subject_id=p.subject_id,
        hand_length_mm=p.hand_length_mm,
        hand_breadth_mm=p.hand_breadth_mm,
        session_index=p.session_index,
        phase=p.phase,
        seed=p.seed,
        rate_hz=p.rate_hz,
        n_gratings=p.n_gratings,
        n_cores=p.n_cores,
        n_shape_points=p.n_shape_points,
        marker_names=tuple(p.marker_names),
        mocap_rate_hz=p.mocap_rate_hz,
        error_sources=tuple(
            ErrorSource(e.name, e.enabled, {v.name: v.value for v in e.parameters})
            for e in p.error_sources
        ),
        software_version=p.software_version,
        format_version=p.format_version,
    )
