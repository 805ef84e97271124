"""Bounded payloads from the network: size and nesting depth are checked on the raw text *before* any
parser sees it, so a JSON or TOML text nested 30,000 deep is one refusal, never a RecursionError in a Zenoh
callback; numbers come out finite.

The depth scan reads the text once, skipping strings (JSON ``"..."`` with escapes; TOML's four string forms and its
comments), and counts the open ``[`` and ``{``. A text it reads as too deep is refused even if a parser would have
read it otherwise (a bracket inside a string it cannot tell from the syntax would only ever make it stricter).
"""

from __future__ import annotations

import json

__all__ = ["PayloadError", "json_object", "toml_table", "max_depth_json", "max_depth_toml", "MAX_JSON_DEPTH",
           "MAX_TOML_DEPTH"]

MAX_JSON_DEPTH = 4  # OURS: a command is an object of at most one list ({"position_m": [x, y, z]}): depth 2
MAX_TOML_DEPTH = 8  # OURS: a mission file has [[segment]] headers (2) and lists of numbers (1)


class PayloadError(ValueError):
    """A payload refused before or while parsing: the message says why (one line)."""


def max_depth_json(text: str) -> int:
    """The deepest nesting of ``[`` / ``{`` in JSON ``text``, strings skipped."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def max_depth_toml(text: str) -> int:
    """The deepest nesting of ``[`` / ``{`` in TOML ``text``, its strings (basic, literal, multi-line) and comments
    skipped."""
    depth = deepest = 0
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if ch == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j + 1
            continue
        if ch in "\"'":
            i = _skip_toml_string(text, i)
            continue
        if ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
        i += 1
    return deepest


def _skip_toml_string(text: str, i: int) -> int:
    """The index after the TOML string that starts at ``i`` (the end of the text if it never closes)."""
    quote = text[i]
    if text.startswith(quote * 3, i):
        j = text.find(quote * 3, i + 3)
        return len(text) if j < 0 else j + 3
    j = i + 1
    while j < len(text):
        ch = text[j]
        if ch == "\\" and quote == '"':
            j += 2
            continue
        if ch == quote or ch == "\n":
            return j + 1
        j += 1
    return j


def _no_constants(name: str):
    raise PayloadError(f"payload holds {name}: every number must be finite")


def json_object(raw: bytes, max_bytes: int, max_depth: int = MAX_JSON_DEPTH) -> dict:
    """``raw`` as a JSON object, bounded: at most ``max_bytes``, UTF-8, nested at most ``max_depth`` deep, no
    NaN or Infinity (and no number that overflows to one, such as ``1e999``)."""
    if len(raw) > max_bytes:
        raise PayloadError(f"payload of {len(raw)} bytes is larger than {max_bytes}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise PayloadError(f"payload is not UTF-8: {exc}") from None
    depth = max_depth_json(text)
    if depth > max_depth:
        raise PayloadError(f"payload is nested {depth} deep, more than {max_depth}")
    try:
        value = json.loads(text, parse_constant=_no_constants, parse_float=_finite_float)
    except PayloadError:
        raise
    except ValueError as exc:  # (also the digit limit of a huge integer)
        raise PayloadError(f"payload is not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise PayloadError("payload must be a JSON object")
    return value


def _finite_float(text: str) -> float:
    value = float(text)
    if value in (float("inf"), float("-inf")):
        raise PayloadError(f"payload holds {text}, which is not a finite number")
    return value


def toml_table(text: str, what: str, max_depth: int = MAX_TOML_DEPTH) -> dict:
    """``text`` (already bounded in size) as a TOML table, its nesting checked first."""
    import tomllib

    depth = max_depth_toml(text)
    if depth > max_depth:
        raise PayloadError(f"{what} is nested {depth} deep, more than {max_depth}")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PayloadError(f"{what} is not valid TOML: {exc}") from None
