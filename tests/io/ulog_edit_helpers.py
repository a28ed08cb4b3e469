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


_SIZES = {"int8_t": 1, "uint8_t": 1, "bool": 1, "char": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4,
          "uint32_t": 4, "float": 4, "int64_t": 8, "uint64_t": 8, "double": 8}


def field_offset(data: bytes, topic: str, field: str) -> int:
    """Byte offset of ``field`` (a flat field, or ``name[i]``) in one data record of ``topic``."""
    for _, t, p in ulog_messages(data):
        if t != "F":
            continue
        name, _, spec = p.decode("ascii").partition(":")
        if name != topic:
            continue
        base, _, idx = field.partition("[")
        off = 0
        for item in filter(None, spec.split(";")):
            typ, fname = item.split(" ")
            n = 1
            if "[" in typ:
                typ, cnt = typ[:-1].split("[")
                n = int(cnt)
            if fname == base:
                return off + (int(idx[:-1]) if idx else 0) * _SIZES[typ]
            off += _SIZES[typ] * n
    raise KeyError(f"{topic}.{field}")


def set_float(data: bytes, topic: str, field: str, k: int, value: float) -> bytes:
    """The file with ``field`` of the ``k``-th data record of ``topic`` set to the float32 ``value``."""
    ids = {p[1] | (p[2] << 8) for _, t, p in ulog_messages(data)
           if t == "A" and p[3:].decode("ascii") == topic}
    off = field_offset(data, topic, field)
    seen = 0
    for pos, t, p in ulog_messages(data):
        if t == "D" and (p[0] | (p[1] << 8)) in ids:
            if seen == k:
                b = bytearray(data)
                struct.pack_into("<f", b, pos + 3 + 2 + off, value)
                return bytes(b)
            seen += 1
    raise IndexError(k)
