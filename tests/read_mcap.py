#!/usr/bin/env python3
"""Reads an MCAP file with the `mcap` package (not this project's code) and prints, as JSON,
the message count, first and last sequence number of each channel, and whether every message
decodes as JSON.

    read_mcap.py FILE [--allow-truncated]

Without the flag the file must be complete (the `mcap` package's own reader, summary and
footer). With it, a file whose writer was killed (no footer: it ends after its last flushed
record, possibly with a partial one) is read too: its whole records are kept, closed with a
DataEnd and a Footer without summary (what `mcap recover` and a restarted recorder do), and
read with the same `mcap` reader; the key "_file" then tells what was read."""
import io
import json
import struct
import sys

from mcap.reader import make_reader

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER = 0x02


def whole_records(data: bytes) -> tuple[int, bool]:
    """Length of the prefix made of whole records, and whether a footer closes the file."""
    pos = len(MAGIC)
    while len(data) - pos >= 9:
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + 9 + length
        if end > len(data):
            break
        if op == OP_FOOTER and data[end:end + len(MAGIC)] == MAGIC:
            return end + len(MAGIC), True
        pos = end
    return pos, False


def closed(data: bytes, keep: int) -> bytes:
    data_end = bytes([0x0F]) + struct.pack("<QI", 4, 0)
    footer = bytes([OP_FOOTER]) + struct.pack("<QQQI", 20, 0, 0, 0)
    return data[:keep] + data_end + footer + MAGIC


def main(path: str, allow_truncated: bool) -> None:
    with open(path, "rb") as f:
        data = f.read()
    if not data.startswith(MAGIC):
        sys.exit(f"{path}: not an MCAP file")
    keep, complete = whole_records(data)
    if complete:
        stream = io.BytesIO(data)
    elif allow_truncated:
        stream = io.BytesIO(closed(data, keep))
    else:
        sys.exit(f"{path}: no footer (writer killed?); --allow-truncated reads its whole records")
    channels: dict[str, dict] = {}
    reader = make_reader(stream)
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        c = channels.setdefault(channel.topic, {"count": 0, "first": None, "last": None,
                                                "encoding": channel.message_encoding,
                                                "schema": schema.name if schema else None})
        json.loads(message.data)
        c["count"] += 1
        if c["first"] is None:
            c["first"] = message.sequence
        c["last"] = message.sequence
    if allow_truncated:
        channels["_file"] = {"complete": complete, "size": len(data), "whole_records": keep}
    json.dump(channels, sys.stdout)


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--allow-truncated"]
    if len(args) != 1:
        sys.exit(__doc__)
    main(args[0], "--allow-truncated" in sys.argv[1:])
