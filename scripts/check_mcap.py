#!/usr/bin/env python3
"""Read a datamule MCAP file with the independent `mcap` reader and check it.

Usage: check_mcap.py FILE.mcap [--expect-geo] [--counts COUNTS.json]
                     [--foxglove-schemas SCHEMAS.json] [--within START_NS END_NS]

Checks: the file reads to the end (summary, chunk and message CRCs as the
reader verifies them; chunks may be LZ4- or zstd-compressed); every channel has a
JSON Schema that is itself a valid JSON Schema (draft 2020-12), and every
message is JSON that the schema of its channel accepts; log times never go
back within a channel and sequences count 1, 2, 3 ...; with --counts, the
number of messages per topic equals the given one (the exporter's own
account, or a native recording's); with --expect-geo, the Foxglove map
topics are present and every LocationFix is a real latitude and
longitude; with --foxglove-schemas (Foxglove's own JSON Schemas, from npm
@foxglove/schemas, by name), every message of a `foxglove.*` schema is
also valid against Foxglove's published schema of that name, and the
name must be one Foxglove publishes; with --within, every log time (and
every LocationFix timestamp) lies in the run's wall interval, in ns since
the Unix epoch. Prints a JSON report; exits 1 on the first failure.
"""

import argparse
import json
import sys
from collections import Counter

import jsonschema
from mcap.reader import make_reader


def fail(msg):
    print(f"check_mcap: {msg}", file=sys.stderr)
    sys.exit(1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--expect-geo", action="store_true")
    ap.add_argument("--counts")
    ap.add_argument("--foxglove-schemas")
    ap.add_argument("--within", nargs=2, type=int, metavar=("START_NS", "END_NS"))
    args = ap.parse_args()
    foxglove = {}
    if args.foxglove_schemas:
        for name, doc in json.load(open(args.foxglove_schemas)).items():
            jsonschema.Draft202012Validator.check_schema(doc)
            foxglove[name] = jsonschema.Draft202012Validator(doc)
    checked_foxglove = Counter()
    validators = {}
    counts = Counter()
    last = {}
    order = []
    with open(args.file, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            fail("no summary section")
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is None or schema.encoding != "jsonschema":
                fail(f"{channel.topic}: schema encoding {schema and schema.encoding!r}, expected jsonschema")
            if channel.message_encoding != "json":
                fail(f"{channel.topic}: message encoding {channel.message_encoding!r}")
            if schema.id not in validators:
                doc = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(doc)
                validators[schema.id] = jsonschema.Draft202012Validator(doc)
            msg = json.loads(message.data)
            errors = list(validators[schema.id].iter_errors(msg))
            if errors:
                fail(f"{channel.topic} message {message.sequence}: {errors[0].message}")
            prev = last.get(channel.topic)
            if prev is not None and (message.log_time < prev[0] or message.sequence != prev[1] + 1):
                fail(f"{channel.topic}: message {message.sequence} after {prev[1]} goes back or skips")
            if prev is None and message.sequence != 1:
                fail(f"{channel.topic}: first sequence {message.sequence}")
            last[channel.topic] = (message.log_time, message.sequence)
            if args.within and not (args.within[0] <= message.log_time <= args.within[1]):
                fail(f"{channel.topic} message {message.sequence}: log time {message.log_time} "
                     f"outside the run's wall interval [{args.within[0]}, {args.within[1]}]")
            if args.foxglove_schemas and schema.name.startswith("foxglove."):
                v = foxglove.get(schema.name)
                if v is None:
                    fail(f"{channel.topic}: schema {schema.name} is not one Foxglove publishes")
                errors = list(v.iter_errors(msg))
                if errors:
                    fail(f"{channel.topic} message {message.sequence}: Foxglove's {schema.name}: {errors[0].message}")
                checked_foxglove[schema.name] += 1
            counts[channel.topic] += 1
            order.append(channel.topic)
            if schema.name == "foxglove.LocationFix":
                if not (-90 <= msg["latitude"] <= 90 and -180 <= msg["longitude"] <= 180):
                    fail(f"{channel.topic}: not a latitude and longitude: {msg}")
                ts = msg["timestamp"]["sec"] * 10**9 + msg["timestamp"]["nsec"]
                if ts != message.log_time:
                    fail(f"{channel.topic}: timestamp {ts} is not the log time {message.log_time}")
    if args.expect_geo:
        if counts["/network"] != 1:
            fail(f"/network: {counts['/network']} messages, expected 1")
        if not any(t.startswith("/uav/") and t.endswith("/fix") for t in counts):
            fail("no /uav/<id>/fix topic")
    if args.counts:
        want = json.load(open(args.counts))
        if dict(counts) != want:
            fail(f"message counts {dict(counts)} != expected {want}")
    print(json.dumps({"file": args.file, "messages": sum(counts.values()), "topics": dict(counts),
                      "schemas": len(validators), "foxglove_checked": dict(checked_foxglove)}))


if __name__ == "__main__":
    main()
