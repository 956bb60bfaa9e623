"""Validates every message of an MCAP recording against its own channel's JSON schema with the
standard `jsonschema` package (not dynreg's code), and the cell's frames also against
Foxglove's published FrameTransform schema.

    validate_schemas.py RECORDING.mcap FOXGLOVE_FRAMETRANSFORM.json

Prints one JSON object: per topic the schema name, whether the schema itself is valid
(against its meta-schema), the message count, how many failed, and the first failure.
"""

import json
import sys

import jsonschema
from mcap.reader import make_reader


def first_error(validator, data):
    errors = sorted(validator.iter_errors(data), key=lambda e: list(e.absolute_path))
    if not errors:
        return None
    e = errors[0]
    return {"path": "/".join(str(p) for p in e.absolute_path), "message": e.message[:300]}


def main(recording, foxglove_path):
    with open(foxglove_path) as f:
        foxglove = json.load(f)
    foxglove_cls = jsonschema.validators.validator_for(foxglove)
    foxglove_cls.check_schema(foxglove)
    foxglove_validator = foxglove_cls(foxglove)
    topics = {}
    validators = {}
    with open(recording, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            topic = channel.topic
            entry = topics.get(topic)
            if entry is None:
                entry = topics[topic] = {
                    "schema": schema.name, "schema_encoding": schema.encoding,
                    "message_encoding": channel.message_encoding, "schema_valid": True,
                    "messages": 0, "invalid": 0, "first_error": None,
                }
                if schema.encoding == "jsonschema":
                    document = json.loads(schema.data)
                    cls = jsonschema.validators.validator_for(document)
                    try:
                        cls.check_schema(document)
                    except jsonschema.SchemaError as e:
                        entry["schema_valid"] = False
                        entry["schema_error"] = e.message[:300]
                    validators[topic] = cls(document)
                if schema.name == "foxglove.FrameTransform":
                    entry["foxglove_invalid"] = 0
                    entry["foxglove_first_error"] = None
            entry["messages"] += 1
            data = json.loads(message.data)
            validator = validators.get(topic)
            if validator is not None:
                error = first_error(validator, data)
                if error is not None:
                    entry["invalid"] += 1
                    entry["first_error"] = entry["first_error"] or error
            if "foxglove_invalid" in entry:
                error = first_error(foxglove_validator, data)
                if error is not None:
                    entry["foxglove_invalid"] += 1
                    entry["foxglove_first_error"] = entry["foxglove_first_error"] or error
    print(json.dumps(topics))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
