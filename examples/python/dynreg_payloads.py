"""ctypes mirrors of dynreg's wire payloads, for iceoryx2's Python package (0.10).

The layouts are docs/payloads.md's, which a test keeps equal to the Rust types
(messages/src/lib.rs); tests/python_example.rs also compares these structures' offsets
with the Rust ones (`follow.py --layout`). iceoryx2 opens a service only when the type
name (`type_name()`), the size and the alignment all match the publisher's.
"""

import ctypes

MAX_JOINTS = 8

# A pose: the top three rows of its homogeneous matrix, row-major, translation in mm:
# [r11, r12, r13, x, r21, r22, r23, y, r31, r32, r33, z].
PoseRows = ctypes.c_double * 12

# GateState codes (Command.state), messages/src/codes.rs.
GATE_STATES = {1: "disarmed", 2: "tracking", 3: "holding", 4: "faulted"}
# HeaderFlags bits (Header.flags).
HEADER_SYNTHETIC = 0x1


class Timeline(ctypes.Structure):
    """When each stage touched a sample, CLOCK_MONOTONIC ns (0 = not reached)."""

    _fields_ = [
        ("t_sample_ns", ctypes.c_uint64),
        ("t_acq_send_ns", ctypes.c_uint64),
        ("t_reg_recv_ns", ctypes.c_uint64),
        ("t_reg_send_ns", ctypes.c_uint64),
        ("t_gate_recv_ns", ctypes.c_uint64),
        ("t_gate_send_ns", ctypes.c_uint64),
        ("t_out_recv_ns", ctypes.c_uint64),
        ("t_out_sent_ns", ctypes.c_uint64),
        ("t_out_ack_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name():
        return "dynreg.Timeline"


class Header(ctypes.Structure):
    """The header every pipeline payload starts with."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("session", ctypes.c_uint64),
        ("source", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("timeline", Timeline),
    ]

    @staticmethod
    def type_name():
        return "dynreg.Header"


class JointSample(ctypes.Structure):
    """One reading of the digitizer's encoders (`<instance>/joints`)."""

    _fields_ = [
        ("header", Header),
        ("n_joints", ctypes.c_uint32),
        ("buttons", ctypes.c_uint32),
        ("quality", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("q_rad", ctypes.c_double * MAX_JOINTS),
        ("counts", ctypes.c_int64 * MAX_JOINTS),
        ("device_time_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name():
        return "dynreg.JointSample"


class Command(ctypes.Structure):
    """What the gate lets the robot do for one sample (`<instance>/command`)."""

    _fields_ = [
        ("header", Header),
        ("state", ctypes.c_uint32),
        ("mode", ctypes.c_uint32),
        ("reasons", ctypes.c_uint32),
        ("motion_allowed", ctypes.c_uint32),
        ("T_D0_D6", PoseRows),
        ("p_denso", ctypes.c_double * 6),
        ("fig", ctypes.c_int32),
        ("reserved", ctypes.c_uint32),
        ("q_robot_rad", ctypes.c_double * 6),
        ("command_count", ctypes.c_uint64),
        ("registration_id", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name():
        return "dynreg.Command"


def layout(structure):
    """{"size", "align", "fields": {name: [offset, size]}} of a structure, nested fields
    flattened as `header.timeline.t_sample_ns`: what the test compares with Rust."""
    fields = {}

    def walk(s, prefix, base):
        for name, ftype in s._fields_:
            f = getattr(s, name)
            fields[prefix + name] = [base + f.offset, f.size]
            if isinstance(ftype, type) and issubclass(ftype, ctypes.Structure):
                walk(ftype, prefix + name + ".", base + f.offset)

    walk(structure, "", 0)
    return {
        "size": ctypes.sizeof(structure),
        "align": ctypes.alignment(structure),
        "fields": fields,
    }
