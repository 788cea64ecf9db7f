#!/usr/bin/env python3
"""tandem's host-MCU link on a CAN-FD bus, with python-can: decode logs, send, replay and monitor.

Written from the link's specification (core/src/wire/link: the envelope, the CAN-FD identifier scheme and
the postcard encoding of the messages), independently of the Rust decoder, which CI checks it against.

    tandem_can.py decode LOG [--json OUT]        # candump .log, .asc, .blf: one JSON line per message
    tandem_can.py send MESSAGE.jsonl -i IFACE -c CHANNEL   # encode messages (decode's lines) onto a bus
    tandem_can.py replay LOG -i IFACE -c CHANNEL [--speed X]   # a log's frames with their timing
    tandem_can.py monitor -i IFACE -c CHANNEL [--json OUT] [--count N]   # reassemble and print
    tandem_can.py loopback MESSAGE.jsonl --json OUT   # send and monitor on python-can's virtual bus

IFACE is any python-can interface: socketcan (CHANNEL can0), socketcand, virtual, ...

Envelope, little endian: version u8 (1), kind u8, seq u16, len u16, body, CRC-32/MPEG-2 u32 of all before.
CAN identifier (29 bits): kind:5 | seq (low byte):8 | count:8 | index:8; every frame but the last carries
64 bytes, the last is padded to a CAN-FD length.
"""

import argparse
import json
import struct
import sys
import time

VERSION = 1
KINDS = {1: "fault", 2: "hello", 3: "state", 4: "commands", 5: "plan", 6: "setup"}
KIND_IDS = {name: k for k, name in KINDS.items()}
DATA = 64
FD_LENGTHS = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]

# ---- the messages' shapes (core/src/wire/link/messages.rs and the types they hold) ------------------------
# A shape is "u8", "u16", "u64", "usize", "f64", "bool", or a tuple: ("array", shape, n), ("option", shape),
# ("seq", shape), ("struct", [(field, shape), ...]), ("enum", [(variant, shape or None), ...]).

F64 = "f64"


def arr(shape, n):
    return ("array", shape, n)


def struct_(*fields):
    return ("struct", list(fields))


V3 = arr(F64, 3)
M3 = arr(F64, 9)  # nalgebra's Matrix3: its nine entries, column by column
NX_SRB, LEGS, ROBOTS, BODIES, HORIZON, NU_ROBOT, JOINTS = 12, 4, 2, 3, 8, 17, 12

SRB_PARAMS = struct_(("mass", F64), ("inertia_body", M3), ("inertia_body_inv", M3))
PLANNER = struct_(
    ("model", struct_(
        ("team", struct_(
            ("robot", SRB_PARAMS),
            ("robot_mount", V3),
            ("payload", SRB_PARAMS),
            ("payload_mounts", arr(V3, ROBOTS)),
            ("gravity", F64),
            ("ts", F64),
            ("integrator", ("enum", [("Euler", None), ("Rk4", None)])),
        )),
        ("friction", struct_(("mu", F64), ("fz_max", F64))),
        ("weights", struct_(("q", arr(F64, NX_SRB)), ("terminal_factor", F64), ("r_grf", F64),
                            ("r_lambda", arr(F64, 5)))),
        ("cbf", struct_(("d_thr", F64), ("alpha1", F64), ("alpha2", F64))),
        ("baumgarte", struct_(("kp", F64), ("kd", F64))),
    )),
    ("gait", struct_(("half_period", "u64"), ("stand", "u64"), ("offset", arr("u64", ROBOTS)),
                     ("halt", ("option", "u64")))),
    ("footholds", struct_(("nominal", arr(arr(F64, 2), LEGS)), ("gain", F64), ("reach", F64))),
    ("line", struct_(("start", arr(F64, 2)), ("goal", arr(F64, 2)), ("v_des", F64), ("lead", F64),
                     ("robot_height", F64), ("goal_tolerance", F64))),
    ("obstacles", ("seq", arr(F64, 2))),
    ("feet", arr(arr(V3, LEGS), ROBOTS)),
    ("progress", ("option", F64)),
    ("end", ("option", F64)),
)
OPTIONS = struct_(
    ("max_iter", "usize"),
    ("mode", ("enum", [("Converged", None), ("RealTimeIteration", struct_(("steps", "usize")))])),
    ("tol", F64),
    ("relax_penalty", F64),
    ("relax_report", F64),
    ("simd", ("enum", [("Portable", None), ("Avx2Fma", None)])),
)
ROBOT_MEASUREMENT = struct_(("x", arr(F64, NX_SRB)), ("position_std", F64), ("q", arr(F64, JOINTS)),
                            ("qd", arr(F64, JOINTS)), ("feet", arr(("option", arr(F64, 3)), LEGS)))
FAULT = ("enum", [
    ("Stale", struct_(("age", F64))),
    ("Crc", None),
    ("NonFinite", None),
    ("JointLimit", struct_(("joint", "usize"), ("q", F64))),
    ("Barrier", struct_(("h", F64))),
    ("Stop", None),
    ("PlanStale", struct_(("age", F64))),
    ("Command", struct_(("joint", "usize"), ("defect", ("enum", [
        ("NonFinite", None),
        ("Position", struct_(("q_des", F64))),
        ("Gain", struct_(("gain", F64))),
        ("Torque", struct_(("tau", F64))),
    ])))),
    ("WriteErrors", struct_(("count", "u32"))),
    ("SolveFailures", struct_(("count", "u32"))),
    ("Estimator", None),
    ("Wbc", None),
    ("WbcFailures", struct_(("count", "u32"))),
    ("RemoteStop", None),
    ("FrozenTick", struct_(("age", F64))),
    ("Tilt", struct_(("angle", F64))),
    ("TrunkLow", struct_(("height", F64))),
    ("JointSpeed", struct_(("joint", "usize"), ("dq", F64))),
    ("MotorTemperature", struct_(("joint", "usize"), ("celsius", "u8"))),
    ("MotorError", struct_(("joint", "usize"), ("bits", "u32"))),
    ("MotorLost", struct_(("joint", "usize"), ("count", "u32"))),
    ("Battery", struct_(("percent", "u8"))),
])
SHAPES = {
    "hello": struct_(("link", "u8"), ("software", arr("u16", 3)), ("horizon", "u8"), ("robots", "u8")),
    "setup": struct_(("planner", PLANNER), ("options", OPTIONS)),
    "state": struct_(("tick", "u64"), ("t", F64), ("phase", F64), ("robots", arr(ROBOT_MEASUREMENT, ROBOTS)),
                     ("payload", ("option", arr(F64, NX_SRB)))),
    "plan": struct_(
        ("tick", "u64"),
        ("outcome", ("enum", [(n, None) for n in ("Converged", "Relaxed", "MaxIterations", "TimeBudget",
                                                  "NumericalFailure", "InvalidInput")])),
        ("iterations", "u16"),
        ("relaxed_rows", "u16"),
        ("cost", F64),
        ("x", arr(arr(arr(F64, NX_SRB), BODIES), HORIZON + 1)),
        ("u", arr(arr(arr(F64, NU_ROBOT), ROBOTS), HORIZON)),
    ),
    "commands": struct_(("tick", "u64"), ("robot", "u8"), ("joints", arr(struct_(
        ("tau_ff", F64), ("q_des", F64), ("qd_des", F64), ("kp", F64), ("kd", F64)), JOINTS))),
    "fault": struct_(("tick", "u64"), ("robot", ("option", "u8")), ("fault", FAULT)),
}
VARINT_BITS = {"u16": 16, "u32": 32, "u64": 64, "usize": 64}


class Reject(Exception):
    """Bytes that are not a message of the link, and why."""


# ---- postcard --------------------------------------------------------------------------------------------

class Reader:
    def __init__(self, data):
        self.data, self.at = data, 0

    def take(self, n):
        if self.at + n > len(self.data):
            raise Reject("body ends early")
        chunk = self.data[self.at:self.at + n]
        self.at += n
        return chunk

    def varint(self, bits):
        value, shift = 0, 0
        while True:
            b = self.take(1)[0]
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                break
            if shift >= bits + 7:
                raise Reject("varint too long")
        if value >= 1 << bits:
            raise Reject("varint out of range")
        return value


def decode_value(shape, r):
    if shape == "u8":
        return r.take(1)[0]
    if isinstance(shape, str) and shape in VARINT_BITS:
        return r.varint(VARINT_BITS[shape])
    if shape == F64:
        return struct.unpack("<d", r.take(8))[0]
    if shape == "bool":
        b = r.take(1)[0]
        if b > 1:
            raise Reject("bad bool")
        return b == 1
    kind = shape[0]
    if kind == "array":
        return [decode_value(shape[1], r) for _ in range(shape[2])]
    if kind == "seq":
        return [decode_value(shape[1], r) for _ in range(r.varint(64))]
    if kind == "option":
        tag = r.take(1)[0]
        if tag > 1:
            raise Reject("bad option tag")
        return decode_value(shape[1], r) if tag else None
    if kind == "struct":
        return {name: decode_value(s, r) for name, s in shape[1]}
    if kind == "enum":
        index = r.varint(32)
        if index >= len(shape[1]):
            raise Reject("bad enum variant")
        name, inner = shape[1][index]
        return name if inner is None else {name: decode_value(inner, r)}
    raise ValueError(f"unknown shape {shape!r}")


def encode_value(shape, value, out):
    if shape == "u8":
        out.append(value)
    elif isinstance(shape, str) and shape in VARINT_BITS:
        while True:
            b = value & 0x7F
            value >>= 7
            out.append(b | (0x80 if value else 0))
            if not value:
                break
    elif shape == F64:
        out += struct.pack("<d", value)
    elif shape == "bool":
        out.append(1 if value else 0)
    elif shape[0] == "array":
        if len(value) != shape[2]:
            raise ValueError(f"expected {shape[2]} items, got {len(value)}")
        for v in value:
            encode_value(shape[1], v, out)
    elif shape[0] == "seq":
        encode_value("usize", len(value), out)
        for v in value:
            encode_value(shape[1], v, out)
    elif shape[0] == "option":
        out.append(0 if value is None else 1)
        if value is not None:
            encode_value(shape[1], value, out)
    elif shape[0] == "struct":
        for name, s in shape[1]:
            encode_value(s, value[name], out)
    elif shape[0] == "enum":
        name = value if isinstance(value, str) else next(iter(value))
        names = [n for n, _ in shape[1]]
        index = names.index(name)
        encode_value("usize", index, out)
        inner = shape[1][index][1]
        if inner is not None:
            encode_value(inner, value[name], out)
    else:
        raise ValueError(f"unknown shape {shape!r}")


# ---- the envelope and the CAN-FD frames ------------------------------------------------------------------

def _crc_table():
    table = []
    for b in range(256):
        crc = b << 24
        for _ in range(8):
            crc = ((crc << 1) ^ 0x04C11DB7) if crc & 0x80000000 else crc << 1
            crc &= 0xFFFFFFFF
        table.append(crc)
    return table


CRC_TABLE = _crc_table()


def crc32_mpeg2(data):
    """CRC-32/MPEG-2: polynomial 0x04C11DB7, initial 0xFFFFFFFF, not reflected, no final xor."""
    crc = 0xFFFFFFFF
    for b in data:
        crc = (crc << 8 & 0xFFFFFFFF) ^ CRC_TABLE[(crc >> 24) ^ b]
    return crc


def decode_envelope(env):
    """The message of one envelope: a dict with kind, seq and the message's fields."""
    if len(env) < 10:
        raise Reject("envelope too short")
    version, kind, seq, length = struct.unpack_from("<BBHH", env)
    if version != VERSION:
        raise Reject(f"link version {version}")
    if len(env) != 6 + length + 4:
        raise Reject("envelope length disagrees with its header")
    if struct.unpack_from("<I", env, 6 + length)[0] != crc32_mpeg2(env[:6 + length]):
        raise Reject("CRC")
    if kind not in KINDS:
        raise Reject(f"kind {kind}")
    r = Reader(env[6:6 + length])
    fields = decode_value(SHAPES[KINDS[kind]], r)
    if r.at != length:
        raise Reject("bytes left over in the body")
    return {"kind": KINDS[kind], "seq": seq, **fields}


def encode_envelope(message):
    fields = {k: v for k, v in message.items() if k not in ("kind", "seq")}
    body = bytearray()
    encode_value(SHAPES[message["kind"]], fields, body)
    head = struct.pack("<BBHH", VERSION, KIND_IDS[message["kind"]], message["seq"], len(body)) + body
    return head + struct.pack("<I", crc32_mpeg2(head))


def can_frames(env):
    """(identifier, data) of each CAN-FD frame of an envelope."""
    kind, seq = env[1], env[2]
    count = (len(env) + DATA - 1) // DATA
    if count > 255:
        raise ValueError("envelope too long for the identifier scheme")
    frames = []
    for index in range(count):
        chunk = env[index * DATA:(index + 1) * DATA]
        size = next(n for n in FD_LENGTHS if n >= len(chunk))
        frames.append(((kind & 0x1F) << 24 | seq << 16 | count << 8 | index, bytes(chunk) + bytes(size - len(chunk))))
    return frames


class Reassembler:
    """Collects each message's frames in order; a lost, repeated or reordered frame drops its message."""

    def __init__(self):
        self.parts, self.expect, self.rejected = {}, {}, {}

    def reject(self, why):
        self.rejected[why] = self.rejected.get(why, 0) + 1

    def push(self, ident, data):
        """The message completed by this frame, or None."""
        kind, seq, count, index = ident >> 24 & 0x1F, ident >> 16 & 0xFF, ident >> 8 & 0xFF, ident & 0xFF
        if ident >> 29 or count == 0 or index >= count:
            return self.reject("identifier")
        key = (kind, seq, count)
        if index == 0:
            self.parts[key], self.expect[key] = bytearray(), 0
        if self.expect.get(key) != index:
            self.parts.pop(key, None)
            self.expect.pop(key, None)
            return self.reject("out of order")
        if index + 1 < count and len(data) != DATA:
            return self.reject("segment size")
        self.parts[key] += data
        self.expect[key] = index + 1
        if index + 1 < count:
            return None
        env = self.parts.pop(key)
        self.expect.pop(key)
        if len(env) < 6:
            return self.reject("segment size")
        length = 6 + struct.unpack_from("<H", env, 4)[0] + 4
        if not (len(env) - DATA < length <= len(env)):
            return self.reject("segment size")
        try:
            return decode_envelope(bytes(env[:length]))
        except Reject as e:
            return self.reject(str(e))


# ---- the commands ----------------------------------------------------------------------------------------

def write_lines(messages, out):
    stream = open(out, "w") if out else sys.stdout
    try:
        for m in messages:
            stream.write(json.dumps(m) + "\n")
            stream.flush()
    finally:
        if out:
            stream.close()


def decode_log(path):
    import can
    rx = Reassembler()
    messages = []
    with can.LogReader(path) as reader:
        for frame in reader:
            m = rx.push(frame.arbitration_id, bytes(frame.data))
            if m is not None:
                messages.append(m)
    return messages, rx.rejected


def bus(args):
    import can
    return can.Bus(interface=args.interface, channel=args.channel, fd=True)


def cmd_decode(args):
    messages, rejected = decode_log(args.log)
    write_lines(messages, args.json)
    print(f"tandem_can: {len(messages)} messages from {args.log}"
          + (f"; refused: {rejected}" if rejected else ""), file=sys.stderr)
    return 0


def cmd_send(args):
    import can
    with bus(args) as b:
        n = 0
        for line in open(args.messages):
            if line.strip():
                for ident, data in can_frames(encode_envelope(json.loads(line))):
                    b.send(can.Message(arbitration_id=ident, is_extended_id=True, is_fd=True, data=data))
                n += 1
    print(f"tandem_can: sent {n} messages", file=sys.stderr)
    return 0


def cmd_replay(args):
    import can
    with bus(args) as b, can.LogReader(args.log) as reader:
        start, first = time.monotonic(), None
        for frame in reader:
            first = frame.timestamp if first is None else first
            wait = (frame.timestamp - first) / args.speed - (time.monotonic() - start)
            if wait > 0:
                time.sleep(wait)
            b.send(frame)
    return 0


def receive(b, count, timeout, on_message=None):
    """The messages reassembled from bus `b` until `count` of them (None: no limit) or `timeout` seconds
    without a frame."""
    rx, seen = Reassembler(), []
    while count is None or len(seen) < count:
        frame = b.recv(timeout=timeout)
        if frame is None:
            break
        m = rx.push(frame.arbitration_id, bytes(frame.data))
        if m is not None:
            seen.append(m)
            if on_message:
                on_message(m)
    return seen


def cmd_monitor(args):
    with bus(args) as b:
        seen = receive(b, args.count, args.timeout, None if args.json else lambda m: print(json.dumps(m), flush=True))
    if args.json:
        write_lines(seen, args.json)
    return 0 if args.count is None or len(seen) == args.count else 1


def cmd_loopback(args):
    """send and monitor at once on python-can's in-process virtual bus: the encoder, the segmentation and
    the reassembly checked against each other without a bus."""
    import argparse
    import threading
    count = sum(1 for line in open(args.messages) if line.strip())
    channel = f"tandem-loopback-{time.monotonic_ns()}"
    result = {}
    ready = threading.Event()

    def listen():
        import can
        with can.Bus(interface="virtual", channel=channel, fd=True) as b:
            ready.set()
            seen = receive(b, count, 10.0)
        write_lines(seen, args.json)
        result["rc"] = 0 if len(seen) == count else 1

    listener = threading.Thread(target=listen)
    listener.start()
    ready.wait(10.0)
    cmd_send(argparse.Namespace(interface="virtual", channel=channel, messages=args.messages))
    listener.join()
    return result.get("rc", 1)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("decode", help="decode a log (candump .log, .asc, .blf) into JSON lines")
    d.add_argument("log")
    d.add_argument("--json", help="write the JSON lines here (default: stdout)")
    for name, helptext in (("send", "encode JSON-line messages onto a bus"),
                           ("replay", "send a log's frames with their timing"),
                           ("monitor", "reassemble and print the messages on a bus")):
        s = sub.add_parser(name, help=helptext)
        if name == "send":
            s.add_argument("messages", help="JSON lines as decode writes them")
        if name == "replay":
            s.add_argument("log")
            s.add_argument("--speed", type=float, default=1.0, help="time scale (2: twice as fast)")
        if name == "monitor":
            s.add_argument("--json", help="write the messages here at the end (default: print each)")
            s.add_argument("--count", type=int, help="stop after this many messages")
            s.add_argument("--timeout", type=float, default=5.0, help="stop after this long without a frame (s)")
        s.add_argument("-i", "--interface", default="socketcan")
        s.add_argument("-c", "--channel", default="can0")
    lb = sub.add_parser("loopback", help="send and monitor on python-can's in-process virtual bus")
    lb.add_argument("messages", help="JSON lines as decode writes them")
    lb.add_argument("--json", required=True, help="write the messages received here")
    args = p.parse_args(argv)
    commands = {"decode": cmd_decode, "send": cmd_send, "replay": cmd_replay, "monitor": cmd_monitor,
                "loopback": cmd_loopback}
    return commands[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
