"""The MTL material library reader: names into :class:`gridrt.Material`, keys mapped as
docs/scene-format.md says. Every problem is raised as :class:`gridrt.SceneError` naming file and line.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from .scene import Material, SceneError
from .textfile import F32_MAX, is_number, logical_lines, parse_float, read_text, strip_comment

__all__ = ["parse_mtl", "read_mtl"]

_MTL_USED = frozenset("ka kd ks ns ni d tr illum kr refl".split())


def _mtl_numbers(toks: list[str], key: str, counts: tuple[int, ...], path: str, line: int) -> list[float]:
    if len(toks) not in counts:
        want = " or ".join(map(str, counts))
        raise SceneError(f"'{key}' needs {want} numbers, got {len(toks)}", path, line)
    vals = [parse_float(t, path, line) for t in toks]
    if not all(abs(x) <= F32_MAX for x in vals):  # also catches NaN
        raise SceneError(f"'{key}' values must be finite float32 numbers, got {' '.join(toks)}", path, line)
    return vals


def _check_field(name: str, attr: str, value, path: str, line: int | None):
    """Validate one Material field on its own, so that the error points at the line that set it."""
    try:
        Material(name=name, **{attr: value})
    except SceneError as e:
        raise SceneError(e.reason, path, line) from None


@dataclass
class _MtlDraft:
    name: str
    line: int
    fields: dict = field(default_factory=dict)
    illum: tuple[int, int] | None = None  # (model, line)
    kr: tuple[float, int] | None = None   # (reflectivity, line)

    def finish(self, path: str) -> Material:
        fields, line = dict(self.fields), None
        if self.illum is not None and self.illum[0] in (4, 6, 7):
            fields["reflectivity"] = 0.0  # refractive models: the ray list follows refraction only
        elif self.kr is not None:
            fields["reflectivity"], line = self.kr
        elif self.illum is not None and self.illum[0] in (3, 5):
            fields["reflectivity"], line = float(np.max(fields.get("ks", 0.0))), self.illum[1]
        if line is not None:
            _check_field(self.name, "reflectivity", fields["reflectivity"], path, line)
        return Material(name=self.name, **fields)


def parse_mtl(path: str) -> dict[str, tuple[Material, int]]:
    """name -> (Material, line of its newmtl), for errors that point at the definition. A later newmtl of the same name replaces it."""
    out: dict[str, tuple[Material, int]] = {}
    cur: _MtlDraft | None = None
    for i, raw in enumerate(logical_lines(read_text(path, "MTL")), 1):
        toks = strip_comment(raw).split()
        if not toks:
            continue
        key, args = toks[0].lower(), toks[1:]
        if key == "newmtl":
            if cur is not None:
                out[cur.name] = (cur.finish(path), cur.line)
            if not args:
                raise SceneError("newmtl needs a material name", path, i)
            cur = _MtlDraft(" ".join(args), i)
            continue
        if key not in _MTL_USED:
            continue  # maps, emission, PBR extensions: not part of the Whitted model
        if key == "refl" and not (len(args) == 1 and is_number(args[0])):
            continue  # the spec's reflection-map statement, not the one-number extension
        if cur is None:
            raise SceneError(f"'{toks[0]}' before any newmtl", path, i)
        if key in ("ka", "kd", "ks"):
            vals = _mtl_numbers(args, toks[0], (1, 3), path, i)
            attr, value = key, np.array(vals * 3 if len(vals) == 1 else vals)
        elif key in ("ns", "ni", "d", "tr"):
            x = _mtl_numbers(args, toks[0], (1,), path, i)[0]
            attr, value = {"ns": ("ns", x), "ni": ("ior", x), "d": ("opacity", x), "tr": ("opacity", 1.0 - x)}[key]
        elif key == "illum":
            x = _mtl_numbers(args, toks[0], (1,), path, i)[0]
            if not (math.isfinite(x) and x == int(x) and 0 <= x <= 10):
                raise SceneError(f"illum must be an integer 0 to 10, got {args[0]!r}", path, i)
            cur.illum = (int(x), i)
            continue
        else:  # kr, refl
            x = max(_mtl_numbers(args, toks[0], (1, 3), path, i))
            _check_field(cur.name, "reflectivity", x, path, i)
            cur.kr = (x, i)
            continue
        _check_field(cur.name, attr, value, path, i)
        cur.fields[attr] = value
    if cur is not None:
        out[cur.name] = (cur.finish(path), cur.line)
    return out


def read_mtl(path: str | os.PathLike) -> dict[str, Material]:
    """Read an MTL library: name -> :class:`Material`, keys mapped as docs/scene-format.md says."""
    return {name: m for name, (m, _) in parse_mtl(os.fspath(path)).items()}

