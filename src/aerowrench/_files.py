"""Reading user files defensively: size limits, text encoding, TOML syntax and nesting depth.

Every problem becomes one of the package's own errors (:mod:`aerowrench.errors`) naming the
file and saying why, so that a binary, re-encoded, huge or pathologically nested file never
surfaces as a ``UnicodeDecodeError``, ``MemoryError`` or ``RecursionError``.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from pathlib import Path

__all__ = ["MAX_TOML_BYTES", "MAX_TOML_DEPTH", "read_text_file", "read_toml_file", "check_file_size"]

#: Largest scenario or vehicle TOML file read (bytes). The shipped ones are 1–4 kB.
MAX_TOML_BYTES = 1_000_000
#: Deepest nesting of tables and arrays accepted in a TOML file (the formats need 4).
MAX_TOML_DEPTH = 16

_BOMS = ((b"\xff\xfe\x00\x00", "UTF-32"), (b"\x00\x00\xfe\xff", "UTF-32"),
         (b"\xff\xfe", "UTF-16"), (b"\xfe\xff", "UTF-16"))


def check_file_size(path: Path, limit: int, what: str, error: Callable[[str], Exception]) -> int:
    """Size of ``path`` in bytes; ``error(message)`` is raised if it cannot be read or exceeds ``limit``."""
    try:
        size = path.stat().st_size
    except (OSError, ValueError) as e:  # ValueError: a NUL byte in the name
        raise error(f"{path}: cannot read: {getattr(e, 'strerror', None) or e}") from None
    if size > limit:
        raise error(f"{path}: {size:,} bytes is too large for {what} (limit {limit:,} bytes)")
    return size


def read_text_file(path: str | Path, what: str, error: Callable[[str], Exception],
                   limit: int = MAX_TOML_BYTES) -> str:
    """The UTF-8 text of ``path``; a missing, oversized, binary or non-UTF-8 file is ``error(message)``.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file should be, for the message (``"a scenario file"``).
    error : callable
        Makes the exception from the message (a class of :mod:`aerowrench.errors` or a wrapper).
    limit : int
        Largest size read (bytes).
    """
    path = Path(path)
    check_file_size(path, limit, what, error)
    if path.is_dir():
        raise error(f"{path}: is a directory, not {what}")
    if not path.is_file():  # a FIFO or a device: reading could block or never end
        raise error(f"{path}: not a regular file, not {what}")
    try:
        with open(path, "rb") as fh:
            raw = fh.read(limit + 1)
    except OSError as e:
        raise error(f"{path}: cannot read: {e.strerror or e}") from None
    if len(raw) > limit:
        raise error(f"{path}: too large for {what} (limit {limit:,} bytes)")
    for bom, enc in _BOMS:
        if raw.startswith(bom):
            raise error(f"{path}: the file is {enc} text; {what} must be UTF-8 (save it as UTF-8)")
    if b"\x00" in raw:
        raise error(f"{path}: binary data (NUL bytes), not {what}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[:e.start].count(b"\n") + 1
        raise error(f"{path}: not UTF-8 text (byte 0x{raw[e.start]:02x} on line {line}); {what} must be "
                    "UTF-8 (save it as UTF-8)") from None
    return text.removeprefix("\ufeff")


def _depth(obj, limit: int, level: int = 0) -> int:
    """Nesting depth of dicts and lists, stopping once past ``limit``."""
    if level > limit:
        return level
    if isinstance(obj, dict):
        return max((_depth(v, limit, level + 1) for v in obj.values()), default=level + 1)
    if isinstance(obj, list):
        return max((_depth(v, limit, level + 1) for v in obj), default=level + 1)
    return level


def read_toml_file(path: str | Path, what: str, error: Callable[[str], Exception],
                   limit: int = MAX_TOML_BYTES, max_depth: int = MAX_TOML_DEPTH) -> dict:
    """Parse the TOML file ``path`` under the limits of :func:`read_text_file` and ``max_depth``.

    Returns
    -------
    dict
        The parsed document.
    """
    path = Path(path)
    text = read_text_file(path, what, error, limit)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML: {e}") from None
    except RecursionError:  # tomllib recurses once per nesting level
        data = None
    if data is None or _depth(data, max_depth) > max_depth:
        raise error(f"{path}: nested too deeply (more than {max_depth} levels of tables and arrays)")
    return data
