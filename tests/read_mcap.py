#!/usr/bin/env python3
"""Reads an MCAP file with the `mcap` package (not this project's code) and prints, as JSON,
the message count, first and last sequence number of each channel, and whether every message
decodes as JSON."""
import json
import sys

from mcap.reader import make_reader


def main(path: str) -> None:
    channels: dict[str, dict] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            c = channels.setdefault(channel.topic, {"count": 0, "first": None, "last": None,
                                                    "encoding": channel.message_encoding,
                                                    "schema": schema.name if schema else None})
            json.loads(message.data)
            c["count"] += 1
            if c["first"] is None:
                c["first"] = message.sequence
            c["last"] = message.sequence
    json.dump(channels, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
