"""The simulated worlds of the error budget and what each one runs.

- ``clean``: every error source off; the glove's own limits remain (26
  gratings 10 mm apart, Algorithm 1, the IK).
- ``sources.<name>``: clean plus that one source at its default magnitude.
- ``default``: every source at its default (the demo's world).
- ``sensing_floor``: the clean recordings with each fiber's shape made from
  its *true* curvature at every 1 mm sample instead of the 26 gratings,
  through the same integration, registration and IK.

A source that only touches the mocap lab (`MOCAP_SOURCES`) leaves the glove's
data as in the clean world (the interrogator and the mocap draw from separate
streams of the recording's seed; `test_budget` checks it), so its world only
runs the mocap reference. The geometry (hand, hub seat, tunnels, loops)
changes only with `GEOMETRY_SOURCES`: the other worlds are simulated on the
clean world's fibers and grating curvature (`simulator.session.RecordedGeometry`,
the same data at a third of the cost), and the IK fed the *true* fibers runs
only where the geometry differs from clean.
"""

from __future__ import annotations

from dataclasses import dataclass

from fiberhand.simulator.sensor import DEFAULT_ERROR_SOURCES, ErrorModel

MOCAP_SOURCES = frozenset({"marker_noise_mm", "marker_occlusion", "loop_marker_motion"})
GEOMETRY_SOURCES = frozenset({"bone_spread", "tunnel_bias_deg", "tunnel_bias_mm",
                              "hub_placement_deg", "hub_placement_mm", "loop_shift_mm"})


@dataclass(frozen=True)
class World:
    """One world: its error model and which parts of the budget it runs.

    ``name``: "clean", "default", "sensing_floor" or "sources.<source>";
    ``recordings``: the world whose recordings it reads (the sensing floor
    reads the clean ones); ``glove``: run the glove's stages;
    ``true_fiber_ik``: also the IK fed the true fibers; ``mocap``: the mocap
    reference (its own error and the glove's score against it);
    ``dense_truth``: shapes from the true 1 mm curvature.
    """

    name: str
    model: ErrorModel
    recordings: str
    glove: bool = True
    true_fiber_ik: bool = False
    mocap: bool = False
    dense_truth: bool = False

    @property
    def simulated(self) -> bool:
        """Whether this world has recordings of its own."""
        return self.recordings == self.name

    @property
    def clean_geometry(self) -> bool:
        """A world other than clean whose geometry is the clean world's."""
        return self.name != "clean" and not any(
            s.enabled for n, s in self.model.sources.items() if n in GEOMETRY_SOURCES)


def budget_worlds() -> tuple[World, ...]:
    """Every world of the budget, clean first."""
    clean = ErrorModel.clean()
    worlds = [World("clean", clean, "clean", true_fiber_ik=True, mocap=True),
              World("default", ErrorModel(), "default", true_fiber_ik=True, mocap=True),
              World("sensing_floor", clean, "clean", dense_truth=True)]
    for name in DEFAULT_ERROR_SOURCES:
        key = f"sources.{name}"
        worlds.append(World(key, clean.with_source(name, enabled=True), key,
                            glove=name not in MOCAP_SOURCES,
                            true_fiber_ik=name in GEOMETRY_SOURCES,
                            mocap=name in MOCAP_SOURCES))
    return tuple(worlds)
