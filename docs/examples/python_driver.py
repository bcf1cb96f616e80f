"""A robot driver in Python for robcap's daemon (iceoryx2 0.10 from PyPI), from docs/ipc.md.

Each 4 ms cycle it does what an RSI robot does: publish the measured joint state, notify the
daemon, wait for the set-point that answers that state (its joint_stamp_ns), and apply it;
here the "robot" follows its set-point with a 30 ms lag. Run it beside
`robcap daemon --services PREFIX --enable` and `robcap sim-mocap --services PREFIX ...`:

    python3 docs/examples/python_driver.py PREFIX SECONDS

It waits for the daemon's services (the daemon creates them; a peer only opens), then prints
how many set-points it received, how many of its cycles were answered once, none or more
than once, and the daemon's last reported state. ROBCAP_IPC_ROOT, if set, is the iceoryx2
root folder, as for every robcap process.
"""

import ctypes
import math
import os
import sys
import time

import iceoryx2 as iox2

JOINTS = 6
MAX_MARKERS = 16
SCHEMA_VERSION = 2
CYCLE_S = 0.004
SERVO_LAG_S = 0.03


class JointState(ctypes.Structure):
    _fields_ = [
        ("schema", ctypes.c_uint32),
        ("applied_setpoint", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("positions_rad", ctypes.c_double * JOINTS),
        ("velocities_rad_s", ctypes.c_double * JOINTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "robcap::JointState::v2"


class SetPoint(ctypes.Structure):
    _fields_ = [
        ("schema", ctypes.c_uint32),
        ("state", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("positions_rad", ctypes.c_double * JOINTS),
        ("velocities_rad_s", ctypes.c_double * JOINTS),
        ("accelerations_rad_s2", ctypes.c_double * JOINTS),
        ("joint_stamp_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "robcap::SetPoint::v2"


STATES = ["idle", "following", "holding", "stopping", "faulted"]


def monotonic_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def opened(make, what):
    """Opens a service the daemon creates, waiting while it does not exist yet."""
    said = False
    while True:
        try:
            return make()
        except (iox2.PublishSubscribeOpenError, iox2.EventOpenError) as e:
            if "DoesNotExist" not in str(e):
                raise
            if not said:
                print(f"waiting for the daemon to create {what}", file=sys.stderr)
                said = True
            time.sleep(0.05)


def pubsub(node, name, payload, max_publishers):
    # exactly the daemon's settings (iceoryx2 takes an opener's values as minimums)
    return opened(
        lambda: node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(payload)
        .max_publishers(max_publishers)
        .max_subscribers(8)
        .max_nodes(16)
        .history_size(0)
        .subscriber_max_buffer_size(16)
        .subscriber_max_borrowed_samples(2)
        .enable_safe_overflow(True)
        .open(),
        name,
    )


def event(node, name):
    return opened(
        lambda: node.service_builder(iox2.ServiceName.new(name))
        .event()
        .max_notifiers(2)
        .max_listeners(8)
        .max_nodes(16)
        .event_id_max_value(255)
        .open(),
        f"{name} (event)",
    )


def main() -> None:
    prefix, seconds = sys.argv[1], float(sys.argv[2])
    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    config = iox2.config.default()
    root = os.environ.get("ROBCAP_IPC_ROOT")
    if root:
        config.global_cfg.root_path = iox2.Path.new(root if root.endswith("/") else root + "/")
    node = iox2.NodeBuilder.new().config(config).create(iox2.ServiceType.Ipc)
    base = f"{prefix}/v{SCHEMA_VERSION}"
    joint_pub = pubsub(node, f"{base}/joint_state", JointState, 2).publisher_builder().create()
    joint_ready = event(node, f"{base}/joint_state").notifier_builder().create()
    setpoint_sub = pubsub(node, f"{base}/setpoint", SetPoint, 1).subscriber_builder().create()

    # KUKA home, the rig's start pose (rad)
    q = [0.0, -math.pi / 2, math.pi / 2, 0.0, 0.0, 0.0]
    qd = [0.0] * JOINTS
    target = list(q)
    alpha = 1.0 - math.exp(-CYCLE_S / SERVO_LAG_S)
    received, sequence, last_state = 0, 0, None
    applied = 0  # the sequence of the set-point the servo moves to, told back in each state
    once = none = more = 0
    end = time.monotonic() + seconds
    cycle_start = monotonic_ns()
    while time.monotonic() < end:
        sequence += 1
        stamp = monotonic_ns()
        joint_pub.send_copy(
            JointState(
                schema=SCHEMA_VERSION,
                applied_setpoint=applied & 0xFFFFFFFF,
                sequence=sequence,
                stamp_ns=stamp,
                positions_rad=(ctypes.c_double * JOINTS)(*q),
                velocities_rad_s=(ctypes.c_double * JOINTS)(*qd),
            )
        )
        joint_ready.notify()
        # wait for the answer until the next cycle
        deadline = cycle_start + int(CYCLE_S * 1e9)
        answers = 0
        while True:
            sample = setpoint_sub.receive()
            if sample is not None:
                sp = sample.payload().contents
                if sp.schema == SCHEMA_VERSION:
                    received += 1
                    target = list(sp.positions_rad)  # follow it in every state
                    applied = sp.sequence
                    last_state = sp.state
                    answers += sp.joint_stamp_ns == stamp
                continue
            now = monotonic_ns()
            if now >= deadline:
                break
            time.sleep(min(0.0002, (deadline - now) * 1e-9))
        if answers == 0:
            none += 1
        elif answers == 1:
            once += 1
        else:
            more += 1
        cycle_start = max(deadline, monotonic_ns() - int(CYCLE_S * 1e9))
        previous = list(q)
        q = [p + (t - p) * alpha for p, t in zip(q, target)]
        qd = [(a - b) / CYCLE_S for a, b in zip(q, previous)]
    state = STATES[last_state] if last_state is not None else "none"
    print(
        f"received {received} set-points; cycles answered once {once}, none {none}, "
        f"more {more}; last state {state}"
    )


if __name__ == "__main__":
    main()
