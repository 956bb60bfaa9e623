"""Prints every foxglove.FrameTransform of an MCAP file as one JSON line, read with the
standard `mcap` package (its indexed reader when the file has a summary): what Foxglove's
own reader sees. Usage: frames.py FILE"""

import json
import sys

from mcap.reader import make_reader

with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        if schema is None or schema.name != "foxglove.FrameTransform":
            continue
        print(
            json.dumps(
                {
                    "topic": channel.topic,
                    "schema_encoding": schema.encoding,
                    "schema": json.loads(schema.data),
                    "message_encoding": channel.message_encoding,
                    "log_time": message.log_time,
                    "publish_time": message.publish_time,
                    "data": json.loads(message.data),
                }
            )
        )
