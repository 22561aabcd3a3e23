"""What a latency table may hold: bounds on its size and nesting, and text fields that are plain printable text.

A table is data from elsewhere (an upload, a colleague's file): these bounds keep parsing, storing and listing
it cheap, and its JSON standard (no NaN or Infinity literals, which other readers refuse).
"""

from __future__ import annotations

import json
from typing import Any


class TableError(ValueError):
    """A latency table file that is not valid: the message names the file and the problem."""


#: bounds on what a table may hold (a table is data from elsewhere: an upload, a colleague's file)
MAX_SIDE = 4096  #: largest profiled height or width (px)
MAX_NESTING = 8  #: deepest nesting of objects and lists in meta, calibration and validation
MAX_SECTION_BYTES = 256 * 1024  #: largest JSON size of each of meta, calibration and validation


def check_bounds(source: str, section: str, value: Any) -> None:
    """``TableError`` when ``value`` nests deeper than ``MAX_NESTING`` or its JSON exceeds ``MAX_SECTION_BYTES``."""
    stack = [(value, 0)]  # iterative: a hostile depth must not exhaust the interpreter's stack
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict | list):
            if depth >= MAX_NESTING:
                raise TableError(f"{source}: '{section}' nests deeper than {MAX_NESTING} levels")
            stack.extend((v, depth + 1) for v in (item.values() if isinstance(item, dict) else item))
    try:
        # standard JSON only: a NaN or Infinity literal is Python's extension, which other readers refuse
        size = len(json.dumps(value, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise TableError(f"{source}: '{section}' is not standard JSON ({exc})") from None
    if size > MAX_SECTION_BYTES:
        raise TableError(f"{source}: '{section}' holds {size} bytes of JSON; the limit is {MAX_SECTION_BYTES}")


MAX_TEXT = 200  #: longest meta string (device names, versions, dates)


def check_text(source: str, where: str, value: str) -> None:
    """``TableError`` unless ``value`` is printable text that UTF-8 can write (no lone surrogate) of sane length."""
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise TableError(f"{source}: {where} is not valid Unicode text (a lone surrogate?), got {value!r}") from None
    if not value.isprintable() or len(value) > MAX_TEXT:
        raise TableError(f"{source}: {where} must be printable text of at most {MAX_TEXT} characters, got {value!r}")
