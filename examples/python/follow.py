#!/usr/bin/env python3
"""Follow a running dynreg set from Python: print every joint sample and every command.

    PYTHONPATH=target/pydeps python3 examples/python/follow.py --instance dynreg --seconds 5

One JSON object a line, e.g.
    {"topic": "joints", "session": 123, "seq": 42, "t_sample_ns": ..., "q_rad": [...]}
    {"topic": "command", "session": 123, "seq": 42, "command_count": 40, "state": "tracking",
     "motion_allowed": 1, "synthetic": false, "T_D0_D6": [...12 numbers, mm...]}

It reads dynreg's shared memory with the `iceoryx2` package (pip install iceoryx2==0.10.0)
by polling: dynreg's processes wake each other with their own event (a futex, see
docs/payloads.md), which iceoryx2's Python `ipc` service does not speak, but the
publish-subscribe data is iceoryx2's own and needs no event to be read.

It only reads. It opens the services (never creates them: a service created here with
iceoryx2's default settings would keep dynreg's stages from opening theirs) and asks for a
subscriber buffer of its own; dynreg's publishers drop a slow reader's oldest samples
rather than wait for it, so this script can never slow the pipeline down.
"""

import argparse
import ctypes
import json
import os
import sys
import time

import iceoryx2 as iox2

from dynreg_payloads import GATE_STATES, HEADER_SYNTHETIC, Command, JointSample, layout

# Where dynreg keeps iceoryx2's node and service files (dynreg_runtime::ports::IPC_ROOT).
IPC_ROOT = "/dev/shm/iceoryx2/"
# 256 samples: half a second at 500 Hz, as deep as a dynreg stage's own buffer.
BUFFER = 256
POLL_S = 0.001


def parse():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--instance", default=os.environ.get("DYNREG_INSTANCE", "dynreg"))
    p.add_argument("--seconds", type=float, default=None, help="stop after this long")
    p.add_argument(
        "--count", type=int, default=None, help="stop after this many joint samples"
    )
    p.add_argument(
        "--wait", type=float, default=10.0, help="seconds to wait for the set's services"
    )
    p.add_argument(
        "--layout", action="store_true", help="print the ctypes layouts as JSON and exit"
    )
    return p.parse_args()


def open_subscriber(node, name, payload, deadline):
    """A subscriber on an existing service, retried until `deadline` (the set may still be
    starting)."""
    service_name = iox2.ServiceName.new(name)
    while True:
        try:
            service = node.service_builder(service_name).publish_subscribe(payload).open()
            return service.subscriber_builder().buffer_size(BUFFER).create()
        except Exception as e:  # iceoryx2 raises its own exception types per error
            if time.monotonic() >= deadline:
                raise SystemExit(f"follow.py: cannot open {name!r}: {e!r}")
            time.sleep(0.05)


def joints_line(s):
    h = s.header
    return {
        "topic": "joints",
        "session": h.session,
        "seq": h.seq,
        "t_sample_ns": h.timeline.t_sample_ns,
        "q_rad": list(s.q_rad[: s.n_joints]),
    }


def command_line(c):
    h = c.header
    return {
        "topic": "command",
        "session": h.session,
        "seq": h.seq,
        "command_count": c.command_count,
        "state": GATE_STATES.get(c.state, f"unknown-{c.state}"),
        "motion_allowed": c.motion_allowed,
        "synthetic": bool(h.flags & HEADER_SYNTHETIC),
        "T_D0_D6": list(c.T_D0_D6),
    }


def drain(subscriber, to_line, out):
    n = 0
    while True:
        sample = subscriber.receive()
        if sample is None:
            return n
        # Copy out of the shared memory before handing the sample back.
        value = type(sample.payload().contents).from_buffer_copy(sample.payload().contents)
        sample.delete()
        out.write(json.dumps(to_line(value)) + "\n")
        n += 1


def run(args):
    if args.layout:
        print(json.dumps({"JointSample": layout(JointSample), "Command": layout(Command)}))
        return 0
    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    # dynreg's iceoryx2 files are on tmpfs, not in iceoryx2's default /tmp/iceoryx2/
    # (docs/payloads.md, "The root folder").
    config = iox2.config.default()
    config.global_cfg.root_path = iox2.Path.new(IPC_ROOT)
    node = (
        iox2.NodeBuilder.new()
        .config(config)
        .name(iox2.NodeName.new("python.follow"))
        .create(iox2.ServiceType.Ipc)
    )
    deadline = time.monotonic() + args.wait
    joints = open_subscriber(node, f"{args.instance}/joints", JointSample, deadline)
    command = open_subscriber(node, f"{args.instance}/command", Command, deadline)
    # Both subscribers exist now: say so, so that a caller knows from when on nothing
    # published is missed.
    print(json.dumps({"topic": "ready", "instance": args.instance}), flush=True)
    end = None if args.seconds is None else time.monotonic() + args.seconds
    seen = 0
    out = sys.stdout
    while (end is None or time.monotonic() < end) and (
        args.count is None or seen < args.count
    ):
        seen += drain(joints, joints_line, out)
        drain(command, command_line, out)
        out.flush()
        time.sleep(POLL_S)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(run(parse()))
    except KeyboardInterrupt:
        sys.exit(0)
