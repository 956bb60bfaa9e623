"""Recovers a cut-off MCAP segment with the Python `mcap` package, and reports what the
package's readers make of a segment. Used by tests/python_mcap.rs; docs/recording.md points
here ("Recovering a cut-off segment").

    python3 mcap_recover.py count FILE          # "<indexed> <streamed> <how it ended>"
    python3 mcap_recover.py recover FILE OUT    # writes OUT, prints "<messages> <how it ended>"

`count`: messages the indexed reader (make_reader, which needs the summary and footer) reads,
or -1 when it refuses the file; messages the stream reader yields before the end or the cut;
and how the stream ended (`complete`, or the exception's name at the cut).
`recover`: every schema, channel, message and metadata record the stream reader yields
before the cut, written to OUT as a complete MCAP file (chunked, zstd, with summary and
footer).
"""

import struct
import sys

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, DataEnd, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

# What a cut raises in mcap 1.6.0: EndOfFile (an McapError) at a record boundary,
# struct.error inside a record's fixed fields, a short read elsewhere.
CUT = (McapError, struct.error, EOFError, ValueError)


def stream(path):
    """Yields the records before the cut; the last item is how the stream ended."""
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                yield record
                if isinstance(record, DataEnd):
                    yield "complete"
                    return
            yield "complete"
        except CUT as e:
            yield type(e).__name__


def count(path):
    try:
        with open(path, "rb") as f:
            indexed = sum(1 for _ in make_reader(f).iter_messages())
    except (CUT + (OSError,)) as e:
        indexed = -1
    streamed, end = 0, None
    for item in stream(path):
        if isinstance(item, str):
            end = item
        elif isinstance(item, Message):
            streamed += 1
    print(indexed, streamed, end)


def recover(path, out_path):
    with open(out_path, "wb") as out:
        w = Writer(out, compression=CompressionType.ZSTD)
        w.start(profile="", library="mcap_recover.py")
        schemas, channels, messages, end = {}, {}, 0, None
        for r in stream(path):
            if isinstance(r, str):
                end = r
            elif isinstance(r, Schema):
                schemas[r.id] = w.register_schema(r.name, r.encoding, r.data)
            elif isinstance(r, Channel):
                channels[r.id] = w.register_channel(
                    r.topic, r.message_encoding, schemas.get(r.schema_id, 0), r.metadata
                )
            elif isinstance(r, Message) and r.channel_id in channels:
                w.add_message(
                    channels[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence
                )
                messages += 1
            elif isinstance(r, Metadata):
                w.add_metadata(r.name, r.metadata)
        w.finish()
    print(messages, end)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "count":
        count(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "recover":
        recover(sys.argv[2], sys.argv[3])
    else:
        sys.exit(__doc__)
