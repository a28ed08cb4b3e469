"""Helpers to edit ULog files for the tests (tests/io)."""

from __future__ import annotations

import struct


def ulog_messages(data: bytes):
    """(offset, type char, payload) of every message after the 16-byte header."""
    pos = 16
    out = []
    while pos + 3 <= len(data):
        size, typ = struct.unpack_from("<HB", data, pos)
        out.append((pos, chr(typ), data[pos + 3:pos + 3 + size]))
        pos += 3 + size
    return out


def drop_topics(data: bytes, names: set[str]) -> bytes:
    """A valid ULog file without the subscriptions and data of the named topics."""
    ids = set()
    parts = [data[:16]]
    for pos, t, p in ulog_messages(data):
        if t == "A" and p[3:].decode("ascii") in names:
            ids.add(p[1] | (p[2] << 8))
            continue
        if t == "D" and (p[0] | (p[1] << 8)) in ids:
            continue
        parts.append(data[pos:pos + 3 + len(p)])
    return b"".join(parts)
