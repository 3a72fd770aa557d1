"""The harness's command-line flags: argparse types that check every value before any work starts.

A bad value is a usage error, as on ``gridrt``'s command line: one line naming the flag on stderr,
exit status 2 (``Parser``). Types here check what can be checked from the text alone, or from the
file system (a scene that exists, a folder where one is expected); ranges are the smallest value
that means something (a frame count of 0 measures nothing, a scale of 0 divides by zero).
"""
from __future__ import annotations

import argparse
import math
import os

from gridrt.cli import Parser, grid_arg, int_at_least, positive_int  # noqa: F401  (re-exported)

count = int_at_least(0)
"""argparse type: an integer >= 0."""


def number_above(low: float, inclusive: bool = False):
    """argparse type: a finite number > ``low`` (>= with ``inclusive``)."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and (v >= low if inclusive else v > low)):
            raise argparse.ArgumentTypeError(f"expected a number {'>=' if inclusive else '>'} {low:g}, got {text!r}")
        return v
    return parse


positive_float = number_above(0)
nonnegative_float = number_above(0, inclusive=True)


def scene(text: str) -> str:
    """argparse type: a scene name in scenes/ (any case) or a path to a scene file; returned as given."""
    from .scenes import find_scene
    try:
        find_scene(text)
    except FileNotFoundError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def scene_in_scenes(text: str) -> str:
    """argparse type: the name of a file scenes/NAME.toml (exact case); returned as given."""
    from gridrt.sceneio import SCENE_SUFFIX, scene_files
    from .scenes import SCENES
    if not os.path.isfile(os.path.join(SCENES, text + SCENE_SUFFIX)):
        known = [os.path.basename(p)[:-len(SCENE_SUFFIX)] for p in scene_files(SCENES)]
        raise argparse.ArgumentTypeError(f"no scene {text!r} in {SCENES} (have: {', '.join(known)})")
    return text


def _blocking_file(path: str) -> str | None:
    """The first existing non-directory among ``path`` and its parents, or None."""
    p = os.path.abspath(path)
    while True:
        if os.path.exists(p) and not os.path.isdir(p):
            return p
        parent = os.path.dirname(p)
        if parent == p:
            return None
        p = parent


def directory(text: str) -> str:
    """argparse type: a folder to write into: it may not exist yet, but no file may stand in its
    way (the path itself or a parent)."""
    blocker = _blocking_file(text)
    if blocker is not None:
        raise argparse.ArgumentTypeError(f"{text!r} must be a directory, but {blocker!r} is a file")
    return text


def existing_directory(text: str) -> str:
    """argparse type: a folder that exists."""
    if not os.path.isdir(text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a directory"
                                         + (" (it is a file)" if os.path.exists(text) else ""))
    return text


def output_file(text: str) -> str:
    """argparse type: a file to write: not a directory, and no file standing where a parent
    directory must be."""
    if os.path.isdir(text) or text.endswith(os.sep):
        raise argparse.ArgumentTypeError(f"{text!r} is a directory, not a file name")
    blocker = _blocking_file(os.path.dirname(os.path.abspath(text)))
    if blocker is not None:
        raise argparse.ArgumentTypeError(f"cannot write {text!r}: {blocker!r} is a file, not a directory")
    return text


def existing_file(text: str) -> str:
    """argparse type: a file that exists."""
    if not os.path.isfile(text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a file" + (" (it is a directory)" if os.path.isdir(text)
                                                                      else " (not found)"))
    return text
