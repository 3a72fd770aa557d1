"""What one `python -m harness tables` run measures: the profiles, and the paper's scene sets."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from gridrt.intersectors import NAMES as INTERSECTORS

from . import paper
from .timing import Protocol

PRI = tuple(r["scene"] for r in paper.table("III"))
"""The primitive scenes (Table III), swept over Table VII's grid sizes."""
BIG = tuple(s for c in paper.load()["tables"]["IX"]["columns"] if c.endswith("_grid")
            for s in paper.scene_names() if s.lower() == c[:-len("_grid")])
"""The scenes of Tables IX-XI, in Table IX's column order (Dragon, Buddha, Alexandra)."""
XII_SCENES = tuple(r["scene"] for r in paper.table("XII"))
PAPER_SCENES = tuple(paper.scene_names())


def paper_sweeps() -> dict[str, tuple[int, ...]]:
    """The grid sizes the paper sweeps per scene (Table VII for Pri, Table IX for the others)."""
    out = {s: tuple(paper.load()["tables"]["VII"]["grid_sizes"]) for s in PRI}
    rows = paper.table("IX")
    for s in BIG:
        out[s] = tuple(int(r[f"{s.lower()}_grid"]) for r in rows)
    return out


@dataclass(frozen=True)
class Profile:
    """What one `tables` run measures.

    scale: image sizes are the paper's divided by this (timing tables, Mitsuba's frames, the hits
    against Embree); quality_scale likewise for the image comparisons with Mitsuba; sweeps:
    scene -> grid sizes (gpu-ii); xii: scenes of Table XII; quality_scenes x quality_variants: the image-quality grid; intersectors: those
    compared with Embree.
    """
    name: str
    scale: int
    protocol: Protocol
    sweeps: dict
    xii: tuple
    quality_scenes: tuple
    quality_variants: tuple
    quality_scale: int
    intersectors: tuple
    auto: bool = True
    summary: str = ""

    def restrict(self, scenes) -> "Profile":
        """The same profile over only the given scenes (None: all of them)."""
        if not scenes:
            return self
        keep = set(scenes)
        return dataclasses.replace(self, sweeps={s: g for s, g in self.sweeps.items() if s in keep},
                                   xii=tuple(s for s in self.xii if s in keep),
                                   quality_scenes=tuple(s for s in self.quality_scenes if s in keep))

    def describe(self) -> str:
        own = " (the paper's own)" if self.scale == 1 else ""
        return (f"profile `{self.name}`: timing images at 1/{self.scale} of the paper's size per axis{own}, "
                f"{self.protocol.warmup} warm-up + "
                f"{self.protocol.frames} timed frames, fps = 1 / median wall time per frame; the image comparisons "
                f"with Mitsuba at 1/{self.quality_scale}. {self.summary}").strip()


def _profiles() -> dict[str, Profile]:
    from gridrt import variants
    sweeps = paper_sweeps()
    return {
        "tiny": Profile("tiny", 8, Protocol(1, 2), {"Pri_I": (1, 2)}, (), ("Pri_I",), ("gpu-ii",), 8, ("moller",),
                        summary="One scene (Pri_I), two grid sizes: a smoke test of the whole pipeline."),
        "default": Profile("default", 2, Protocol(2, 10), sweeps, XII_SCENES, PAPER_SCENES, variants.NAMES, 4,
                           INTERSECTORS, summary="The paper's full grid sweeps, at half the paper's resolution "
                           "and with fewer frames than `full`."),
        "full": Profile("full", 1, Protocol(3, 20), sweeps, XII_SCENES, PAPER_SCENES, variants.NAMES, 2,
                        INTERSECTORS, summary="The paper's sweeps at the paper's resolutions."),
    }


PROFILES = _profiles()
