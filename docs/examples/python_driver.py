"""A robot driver in Python for robcap's daemon (iceoryx2 0.10 from PyPI).

Subscribes to the daemon's set-points and publishes the robot's joint state every 4 ms, as
a real driver would; here the "robot" follows its set-point with a 30 ms lag. Run it beside
`robcap daemon --services PREFIX --enable` and `robcap sim-mocap --services PREFIX ...`:

    python3 docs/examples/python_driver.py PREFIX SECONDS

It prints how many set-points it received and the daemon's last reported state. The message
layouts are those of docs/ipc.md; the type names must match exactly.
"""

import ctypes
import math
import sys
import time

import iceoryx2 as iox2

JOINTS = 6
SCHEMA_VERSION = 1
CYCLE_S = 0.004
SERVO_LAG_S = 0.03


class JointState(ctypes.Structure):
    _fields_ = [
        ("schema", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("positions_rad", ctypes.c_double * JOINTS),
        ("velocities_rad_s", ctypes.c_double * JOINTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "robcap::JointState::v1"


class SetPoint(ctypes.Structure):
    _fields_ = [
        ("schema", ctypes.c_uint32),
        ("state", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("positions_rad", ctypes.c_double * JOINTS),
        ("velocities_rad_s", ctypes.c_double * JOINTS),
        ("accelerations_rad_s2", ctypes.c_double * JOINTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "robcap::SetPoint::v1"


STATES = ["idle", "following", "holding", "stopping", "faulted"]


def service(node, name, payload, max_publishers):
    # the same settings as every robcap process, or opening fails
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(payload)
        .max_publishers(max_publishers)
        .max_subscribers(8)
        .history_size(0)
        .subscriber_max_buffer_size(16)
        .open_or_create()
    )


def main() -> None:
    prefix, seconds = sys.argv[1], float(sys.argv[2])
    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    joint_pub = service(node, f"{prefix}/v{SCHEMA_VERSION}/joint_state", JointState, 2).publisher_builder().create()
    setpoint_sub = service(node, f"{prefix}/v{SCHEMA_VERSION}/setpoint", SetPoint, 1).subscriber_builder().create()

    # KUKA home, the rig's start pose (rad)
    q = [0.0, -math.pi / 2, math.pi / 2, 0.0, 0.0, 0.0]
    target = list(q)
    alpha = 1.0 - math.exp(-CYCLE_S / SERVO_LAG_S)
    received, sequence, last_state = 0, 0, None
    end = time.monotonic() + seconds
    next_tick = time.monotonic()
    while time.monotonic() < end:
        while True:
            sample = setpoint_sub.receive()
            if sample is None:
                break
            sp = sample.payload().contents
            if sp.schema == SCHEMA_VERSION:
                received += 1
                target = list(sp.positions_rad)
                last_state = sp.state
        previous = list(q)
        q = [p + (t - p) * alpha for p, t in zip(q, target)]
        sequence += 1
        msg = JointState(
            schema=SCHEMA_VERSION,
            reserved=0,
            sequence=sequence,
            stamp_ns=time.clock_gettime_ns(time.CLOCK_MONOTONIC),
            positions_rad=(ctypes.c_double * JOINTS)(*q),
            velocities_rad_s=(ctypes.c_double * JOINTS)(*[(a - b) / CYCLE_S for a, b in zip(q, previous)]),
        )
        joint_pub.send_copy(msg)
        next_tick += CYCLE_S
        time.sleep(max(0.0, next_tick - time.monotonic()))
    state = STATES[last_state] if last_state is not None else "none"
    print(f"received {received} set-points; last state {state}")


if __name__ == "__main__":
    main()
