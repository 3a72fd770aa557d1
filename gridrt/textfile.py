"""Text input shared by the readers: the file as str with errors that name it, and token parsing.

Every problem is raised as :class:`gridrt.SceneError` naming the file and, where there is one, the
line.
"""
from __future__ import annotations

import gzip
import os
import zlib

import numpy as np

from .scene import SceneError

__all__ = ["F32_MAX", "file_stem", "is_number", "logical_lines", "parse_float", "read_bytes", "read_text",
           "strip_comment"]

F32_MAX = float(np.finfo(np.float32).max)


def read_bytes(path: str, what: str) -> bytes:
    """The file's bytes, gunzipped when gzip's magic bytes start it. what names the file in errors."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        raise SceneError(f"{what} file not found", path) from None
    except IsADirectoryError:
        raise SceneError(f"{what} file is a directory", path) from None
    except OSError as e:
        raise SceneError(f"cannot read {what} file: {e.strerror or e}", path) from None
    if data[:2] == b"\x1f\x8b":
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError, zlib.error) as e:
            raise SceneError(f"corrupt gzip data: {e}", path) from None
    return data


def read_text(path: str, what: str) -> str:
    """The file as str (:func:`read_bytes`); the text must be UTF-8."""
    data = read_bytes(path, what)
    nul = data.find(b"\0")
    if nul >= 0:
        raise SceneError(f"binary data (a NUL byte) in the {what} file", path, data.count(b"\n", 0, nul) + 1)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneError(f"not UTF-8 text (byte 0x{data[e.start]:02x})", path,
                         data.count(b"\n", 0, e.start) + 1) from None
    if "\r" in text:  # CRLF and old Mac CR-only line ends alike become "\n"
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text[1:] if text.startswith("\ufeff") else text


def logical_lines(text: str) -> list[str]:
    """The lines of an OBJ or MTL text, a line ending in a backslash joined with the next (the
    OBJ spec's continuation); the joined line keeps the first one's place, and the lines it took
    are left empty, so that line numbers stay those of the file."""
    lines = text.split("\n")
    if "\\\n" not in text:
        return lines
    i = 0
    while i < len(lines):
        j = i
        while lines[i].endswith("\\") and j + 1 < len(lines):
            j += 1
            lines[i] = lines[i][:-1] + " " + lines[j]
            lines[j] = ""
        i = j + 1
    return lines


def file_stem(path: str) -> str:
    name = os.path.basename(path)
    if name.endswith(".gz"):
        name = name[:-3]
    return os.path.splitext(name)[0] or name


def strip_comment(line: str) -> str:
    return line[:line.index("#")] if "#" in line else line


def parse_float(tok: str, path: str, line: int) -> float:
    try:
        return float(tok)
    except ValueError:
        raise SceneError(f"malformed number {tok!r}", path, line) from None


def is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True
