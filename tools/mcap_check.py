#!/usr/bin/env python3
"""Reads an MCAP file with the official `mcap` reader (an independent check of tandem-sim's writer) and
prints, as JSON, the topics with their message counts and schema encodings, the first and last log times
per topic, and the decoded first and last message of each topic."""
import json
import sys

from mcap.reader import make_reader


def main(path):
    topics = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            t = topics.setdefault(channel.topic, {
                "count": 0, "schema": schema.name, "schema_encoding": schema.encoding,
                "message_encoding": channel.message_encoding, "first": None, "last": None,
                "first_time_ns": message.log_time, "last_time_ns": message.log_time,
            })
            t["count"] += 1
            decoded = json.loads(message.data)
            if t["first"] is None:
                t["first"] = decoded
            t["last"] = decoded
            t["last_time_ns"] = message.log_time
    json.dump(topics, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
