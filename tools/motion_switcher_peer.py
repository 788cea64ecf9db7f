#!/usr/bin/env python3
"""Either end of the Go2's ``motion_switcher`` RPC in CycloneDDS Python, behaving as Unitree's SDK does, for
dds/tests/rpc_interop.rs (on loopback only):

    CYCLONEDDS_URI=file://$PWD/tools/cyclonedds-lo.xml \\
        python tools/motion_switcher_peer.py server --domain N [--count K] [--timeout-s T]
    CYCLONEDDS_URI=... python tools/motion_switcher_peer.py client --domain N [--timeout-s T] API_ID...

server: stands in for a Go2. Answers CheckMode (1001) with status 0 and ``{"form":"0","name":"normal"}``, the
name empty once ReleaseMode (1003) was called; ReleaseMode with 0 and ``{}``; any other api id with 3203 (Unitree's
"api not implemented") and empty data; nothing when ``policy.noreply``. After K requests with distinct ids it
goes on answering (repeats too) for a second, then prints one JSON line: every request received, repeats
included, and every answer sent, field for field.

client: calls each API_ID in turn as Unitree's client does: parameter ``{}``, id ``time.monotonic_ns()``, sent
once both endpoints are matched and 0.5 s have passed (Unitree's client sleeps as long after its set-up), then
the answer with that id awaited. Prints one JSON line: the answers, field for field.

Endpoints keep CycloneDDS's default QoS, as Unitree's SDK does (it passes none): writers reliable, readers best
effort, volatile, keep last 1. The types are tools/go2_idl_peer.py's. Exits 0 when done, 1 on a timeout, 2 on
bad usage.
"""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import go2_idl_peer as idl  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402

REQUEST_TOPIC = "rt/api/motion_switcher/request"
RESPONSE_TOPIC = "rt/api/motion_switcher/response"
CHECK_MODE, RELEASE_MODE = 1001, 1003
API_NOT_IMPLEMENTED = 3203
GRACE_S = 1.0


def finish(summary, error):
    summary["error"] = error
    print(json.dumps(summary), flush=True)
    if error:
        print(f"motion_switcher_peer: {error}", file=sys.stderr)
    sys.exit(1 if error else 0)


def endpoints(domain, read_topic, read_type, write_topic, write_type):
    dp = DomainParticipant(domain)
    reader = DataReader(dp, Topic(dp, read_topic, read_type))
    writer = DataWriter(dp, Topic(dp, write_topic, write_type))
    return dp, reader, writer


def take(reader, cls):
    """The samples waiting, without the invalid ones (a writer leaving)."""
    return [s for s in reader.take(N=64) if isinstance(s, cls)]


def serve(args, deadline):
    _dp, reader, writer = endpoints(args.domain, REQUEST_TOPIC, idl.Request_, RESPONSE_TOPIC, idl.Response_)
    summary = {"requests": [], "responses": [], "error": None}
    mode = "normal"
    ids = set()
    stop_at = None
    while stop_at is None or time.monotonic() < stop_at:
        for request in take(reader, idl.Request_):
            summary["requests"].append(idl.to_json(request))
            ids.add(request.header.identity.id)
            api_id = request.header.identity.api_id
            if api_id == CHECK_MODE:
                code, data = 0, json.dumps({"form": "0", "name": mode}, separators=(",", ":"))
            elif api_id == RELEASE_MODE:
                mode = ""
                code, data = 0, "{}"
            else:
                code, data = API_NOT_IMPLEMENTED, ""
            if not request.header.policy.noreply:
                header = idl.ResponseHeader_(identity=request.header.identity, status=idl.ResponseStatus_(code))
                response = idl.Response_(header=header, data=data, binary=[])
                writer.write(response)
                summary["responses"].append(idl.to_json(response))
        if stop_at is None and len(ids) >= args.count:
            stop_at = time.monotonic() + GRACE_S
        if time.monotonic() > deadline:
            finish(summary, f"timeout: {len(ids)} of {args.count} requests received")
        time.sleep(0.002)
    finish(summary, None)


def call(args, deadline):
    _dp, reader, writer = endpoints(args.domain, RESPONSE_TOPIC, idl.Response_, REQUEST_TOPIC, idl.Request_)
    summary = {"responses": [], "error": None}
    while not (writer.get_matched_subscriptions() and reader.get_matched_publications()):
        if time.monotonic() > deadline:
            finish(summary, "timeout: no motion_switcher server matched")
        time.sleep(0.01)
    time.sleep(0.5)
    for api_id in args.api_ids:
        identity = idl.RequestIdentity_(id=time.monotonic_ns(), api_id=api_id)
        header = idl.RequestHeader_(
            identity=identity, lease=idl.RequestLease_(id=0), policy=idl.RequestPolicy_(priority=0, noreply=False)
        )
        writer.write(idl.Request_(header=header, parameter="{}", binary=[]))
        answer = None
        while answer is None:
            answer = next((r for r in take(reader, idl.Response_) if r.header.identity.id == identity.id), None)
            if time.monotonic() > deadline:
                finish(summary, f"timeout: no answer to api {api_id}")
            time.sleep(0.002)
        summary["responses"].append(idl.to_json(answer))
    finish(summary, None)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("role", choices=["server", "client"])
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--count", type=int, default=3, help="server: distinct requests to answer")
    ap.add_argument("--timeout-s", type=float, default=20.0)
    ap.add_argument("api_ids", type=int, nargs="*", help="client: the calls to make")
    args = ap.parse_intermixed_args()
    deadline = time.monotonic() + args.timeout_s
    (serve if args.role == "server" else call)(args, deadline)


if __name__ == "__main__":
    main()
