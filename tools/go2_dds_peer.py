#!/usr/bin/env python3
"""A CycloneDDS peer of the Go2 low-level link, standing in for the robot on loopback
(host-linux/tests/dds_interop.rs):

    CYCLONEDDS_URI=file://$PWD/tools/cyclonedds-lo.xml \\
        python tools/go2_dds_peer.py --domain N [--count K] [--seed S] [--timeout-s T] [--period-s P]

Publishes K ``LowState_`` samples on ``rt/lowstate`` with seeded random field values (floats are multiples of
1/256, exact in f32 and in JSON) and a correct CRC, subscribes to ``rt/lowcmd`` and checks the CRC of every
``LowCmd_`` received with its own routine. Prints one JSON summary line on stdout: sent, received, crc_ok,
the states sent (every field) and the commands received (every field). Exits 0 when K commands arrived, all
with a good CRC; 1 on a bad CRC or a timeout; 2 on bad usage.

The types, the C image and the CRC are tools/go2_idl_peer.py's (imported, not copied). Both endpoints are
best effort, volatile, keep last, as Unitree's SDK subscribers.
"""

import argparse
import json
import os
import random
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import go2_idl_peer as idl  # noqa: E402
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

INT_RANGES = {
    "byte": (0, 0xFF),
    "uint8": (0, 0xFF),
    "uint16": (0, 0xFFFF),
    "int16": (-0x8000, 0x7FFF),
    "uint32": (0, 0xFFFFFFFF),
    "int32": (-0x80000000, 0x7FFFFFFF),
}


def random_value(rng, hint):
    """A JSON value of the field type `hint`, every field random."""
    kind = idl.describe(hint)
    if kind[0] == "struct":
        h = idl.hints(kind[1])
        return {f.name: random_value(rng, h[f.name]) for f in idl.fields(kind[1])}
    if kind[0] == "array":
        return [random_value(rng, kind[1]) for _ in range(kind[2])]
    if kind[1] == "float32":
        return rng.randint(-(1 << 15), 1 << 15) / 256.0
    lo, hi = INT_RANGES[kind[1]]
    return rng.randint(lo, hi)


def random_state(rng, tick):
    value = random_value(rng, idl.LowState_)
    value["head"] = [0xFE, 0xEF]
    value["level_flag"] = 0xFF
    value["tick"] = tick
    value["crc"] = idl.go2_crc(idl.c_image("LowState", value))
    return value


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--count", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout-s", type=float, default=20.0)
    ap.add_argument("--period-s", type=float, default=0.02)
    args = ap.parse_args()
    deadline = time.monotonic() + args.timeout_s

    qos = Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(1024))
    dp = DomainParticipant(args.domain)
    state_topic = Topic(dp, "rt/lowstate", idl.LowState_)
    cmd_topic = Topic(dp, "rt/lowcmd", idl.LowCmd_)
    writer = DataWriter(dp, state_topic, qos=qos)
    reader = DataReader(dp, cmd_topic, qos=qos)

    summary = {"sent": 0, "received": 0, "crc_ok": 0, "error": None, "states": [], "cmds": []}

    def drain():
        for cmd in reader.take(N=1024):
            value = idl.to_json(cmd)
            ok = idl.go2_crc(idl.c_image("LowCmd", value)) == value["crc"]
            summary["received"] += 1
            summary["crc_ok"] += int(ok)
            summary["cmds"].append(value)

    def finish(error):
        summary["error"] = error
        print(json.dumps(summary), flush=True)
        if error:
            print(f"go2_dds_peer: {error}", file=sys.stderr)
        sys.exit(1 if error else 0)

    # Best effort: nothing written before the host's reader is matched would arrive. Wait for both
    # directions to be matched on this side, then a little for the host's side to match too.
    while not (writer.get_matched_subscriptions() and reader.get_matched_publications()):
        if time.monotonic() > deadline:
            finish(
                f"timeout: no host matched (rt/lowstate readers: {len(writer.get_matched_subscriptions())}, "
                f"rt/lowcmd writers: {len(reader.get_matched_publications())})"
            )
        time.sleep(0.01)
    time.sleep(0.3)

    rng = random.Random(args.seed)
    for i in range(args.count):
        value = random_state(rng, 1000 + i)
        writer.write(idl.build(idl.LowState_, value))
        summary["sent"] += 1
        summary["states"].append(value)
        drain()
        time.sleep(args.period_s)

    while summary["received"] < args.count and time.monotonic() < deadline:
        drain()
        time.sleep(0.005)
    drain()
    if summary["received"] < args.count:
        finish(f"timeout: {summary['received']} of {args.count} LowCmd_ received")
    if summary["crc_ok"] != summary["received"]:
        finish(f"{summary['received'] - summary['crc_ok']} LowCmd_ with a bad CRC")
    finish(None)


if __name__ == "__main__":
    main()
