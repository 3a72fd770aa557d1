"""The harness's own MTL reader: material libraries into :class:`MtlMaterial`, keys mapped as
docs/scene-format.md ("How MTL keys map") says, written from that table and not from gridrt's reader.

It serves the references (harness.mitsuba_ref, the ground-truth scenes), which must not share a
loader defect with gridrt. It reads valid files; a malformed value raises ``ValueError`` naming
``file:line``, but the checks of gridrt's reader (ranges, float32 limits) are not repeated here.

Typical use::

    lib = read_mtl("scenes/Alexandra/Alexandra.mtl")   # {name: MtlMaterial}
    lib["chrome"].reflectivity                          # 0.75 (Kr)
    DEFAULT_MATERIAL.kd                                 # (0.8, 0.8, 0.8)
"""
from __future__ import annotations

import dataclasses
import gzip
import os

import numpy as np

__all__ = ["DEFAULT_MATERIAL", "MATERIAL_KEYS", "MtlMaterial", "read_mtl", "read_text_lines"]


@dataclasses.dataclass(frozen=True)
class MtlMaterial:
    """A Whitted/Phong material (docs/whitted.md). Colours are linear RGB tuples of 3 floats.

    The defaults are those docs/scene-format.md gives a material that leaves a key out (gridrt's
    ``Material()``: kd 0.8 grey, no ambient or specular term, ns 1, opaque, no mirror, ior 1).
    """
    name: str = "default"
    ka: tuple = (0.0, 0.0, 0.0)
    kd: tuple = (0.8, 0.8, 0.8)
    ks: tuple = (0.0, 0.0, 0.0)
    ns: float = 1.0
    reflectivity: float = 0.0
    opacity: float = 1.0
    ior: float = 1.0

    def replace(self, **fields) -> "MtlMaterial":
        """A copy with ``fields`` replaced (colours given as one number mean grey)."""
        return dataclasses.replace(self, **{k: v if k == "name" else _field(k, v) for k, v in fields.items()})

    def as_arrays(self) -> dict[str, np.ndarray]:
        """{'ka', 'kd', 'ks': (3,) float32, 'ns', 'reflectivity', 'opacity', 'ior': () float32}."""
        return {f.name: np.asarray(getattr(self, f.name), np.float32)
                for f in dataclasses.fields(self) if f.name != "name"}


MATERIAL_KEYS = tuple(f.name for f in dataclasses.fields(MtlMaterial) if f.name != "name")
"""The keys a ``[materials.NAME]`` table of a scene file may set."""

DEFAULT_MATERIAL = MtlMaterial()
"""What faces without ``usemtl`` get (unless the scene defines ``[materials.default]``)."""


def _field(key: str, value):
    if key in ("ka", "kd", "ks"):
        v = np.broadcast_to(np.asarray(value, np.float64), (3,))
        return tuple(float(x) for x in v)
    return float(value)


def read_text_lines(path: str) -> list[str]:
    """The file's logical lines (UTF-8, gunzipped when gzip's magic bytes start it, any line
    ends, a line ending in a backslash joined with the next and the next left empty, so that line
    numbers stay the file's)."""
    with open(path, "rb") as fh:
        data = fh.read()
    if data[:2] == b"\x1f\x8b":
        data = gzip.decompress(data)
    text = data.decode("utf-8-sig").replace("\r\n", "\n").replace("\r", "\n")
    lines = text.split("\n")
    for i in range(len(lines)):
        j = i
        while lines[i].endswith("\\") and j + 1 < len(lines):
            j += 1
            lines[i] = lines[i][:-1] + " " + lines[j]
            lines[j] = ""
    return lines


def _numbers(args: list[str], counts: tuple[int, ...], where: str) -> list[float]:
    try:
        vals = [float(a) for a in args]
    except ValueError:
        raise ValueError(f"{where}: malformed number in {' '.join(args)!r}") from None
    if len(vals) not in counts:
        raise ValueError(f"{where}: expected {' or '.join(map(str, counts))} numbers, got {len(vals)}")
    return vals


@dataclasses.dataclass
class _Draft:
    name: str
    fields: dict = dataclasses.field(default_factory=dict)
    illum: int | None = None
    kr: float | None = None

    def finish(self) -> MtlMaterial:
        fields = dict(self.fields)
        if self.illum in (4, 6, 7):  # refractive models: the ray list follows refraction only
            fields["reflectivity"] = 0.0
        elif self.kr is not None:
            fields["reflectivity"] = self.kr
        elif self.illum in (3, 5):  # reflective models without Kr/refl: the mirror weight is max(Ks)
            fields["reflectivity"] = max(fields.get("ks", DEFAULT_MATERIAL.ks))
        return DEFAULT_MATERIAL.replace(name=self.name, **fields)


def read_mtl(path: str | os.PathLike) -> dict[str, MtlMaterial]:
    """An MTL library: {name: MtlMaterial}; a later ``newmtl`` of the same name replaces the earlier.

    Read: Ka, Kd, Ks (1 or 3 numbers), Ns, d (opacity), Tr (opacity = 1 - Tr; the later of d and Tr
    wins), Ni (ior), illum (3, 5: reflectivity max(Ks) unless Kr/refl; 4, 6, 7: reflectivity 0),
    Kr (3 or 1 numbers) and refl (one number): reflectivity, the largest component. Keys match in
    any case; every other key is ignored, as is ``refl`` with a map's options or file name.
    """
    path = os.fspath(path)
    out: dict[str, MtlMaterial] = {}
    cur: _Draft | None = None
    for no, raw in enumerate(read_text_lines(path), 1):
        toks = raw.split("#", 1)[0].split()
        if not toks:
            continue
        key, args, where = toks[0].lower(), toks[1:], f"{path}:{no}"
        if key == "newmtl":
            if cur is not None:
                out[cur.name] = cur.finish()
            if not args:
                raise ValueError(f"{where}: newmtl needs a name")
            cur = _Draft(" ".join(args))
            continue
        if key == "refl" and len(args) != 1:
            continue  # the spec's reflection map statement (options, a file name)
        if key not in ("ka", "kd", "ks", "ns", "d", "tr", "ni", "illum", "kr", "refl"):
            continue
        if key == "refl":
            try:
                float(args[0])
            except ValueError:
                continue  # refl naming a map file
        if cur is None:
            raise ValueError(f"{where}: {toks[0]!r} before any newmtl")
        if key in ("ka", "kd", "ks"):
            cur.fields[key] = _numbers(args, (1, 3), where)
        elif key in ("kr", "refl"):
            cur.kr = max(_numbers(args, (1, 3), where))
        else:
            x = _numbers(args, (1,), where)[0]
            if key == "illum":
                cur.illum = int(x)
            else:
                attr, value = {"ns": ("ns", x), "ni": ("ior", x), "d": ("opacity", x), "tr": ("opacity", 1.0 - x)}[key]
                cur.fields[attr] = value
    if cur is not None:
        out[cur.name] = cur.finish()
    return out
