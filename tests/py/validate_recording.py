#!/usr/bin/env python3
"""Validates every Foxglove well-known message of MCAP recordings against the official JSON
schemas, independently of perch: the files are read with the `mcap` library, the messages
checked with `jsonschema` against the schemas of `@foxglove/schemas` (--schemas: a JSON
object name -> schema, as tests/js/dump-schemas.js writes it).

Prints one JSON summary line: per topic its schema, message count, invalid count and first
error; the channels whose embedded schema differs from the official one; and the outcome of
a self-check (a message that breaks the schema must be reported invalid).
"""

import argparse
import json

import jsonschema
from mcap.reader import make_reader


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--schemas", required=True)
    p.add_argument("files", nargs="+")
    a = p.parse_args()
    official = json.load(open(a.schemas))
    validators = {}

    def validator(name):
        short = name.removeprefix("foxglove.")
        if short not in validators:
            s = official[short]
            cls = jsonschema.validators.validator_for(s, default=jsonschema.Draft202012Validator)
            cls.check_schema(s)
            validators[short] = cls(s)
        return validators[short]

    # the validator must be able to fail: a Log with a level that is not one of the enum's
    bad = {"timestamp": {"sec": 0, "nsec": 0}, "level": "info", "message": "", "name": "",
           "file": "", "line": 0}
    self_check = not validator("foxglove.Log").is_valid(bad)

    topics = {}
    mismatched = set()
    perch_channels = set()
    for path in a.files:
        with open(path, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages():
                if schema is None or not schema.name.startswith("foxglove."):
                    perch_channels.add(channel.topic)
                    continue
                t = topics.setdefault(channel.topic, {
                    "schema": schema.name, "schema_encoding": schema.encoding,
                    "message_encoding": channel.message_encoding,
                    "messages": 0, "invalid": 0, "first_error": None,
                })
                if json.loads(schema.data) != official[schema.name.removeprefix("foxglove.")]:
                    mismatched.add(channel.topic)
                t["messages"] += 1
                msg = json.loads(message.data)
                errors = list(validator(schema.name).iter_errors(msg))
                if errors:
                    t["invalid"] += 1
                    if t["first_error"] is None:
                        e = errors[0]
                        t["first_error"] = f"{list(e.absolute_path)}: {e.message}"[:300]
    print(json.dumps({
        "files": len(a.files),
        "topics": topics,
        "schema_mismatch": sorted(mismatched),
        "perch_channels": sorted(perch_channels),
        "self_check": self_check,
    }))


if __name__ == "__main__":
    main()
