"""An OpenIGTLink client that is not dynreg's own code (pyigtl 0.3.4) against dynreg-igtl.

    igtl_client.py PORT receive SECONDS   -> says it speaks header version 2 (a GET_STATUS),
                                             then one JSON line per message received
    igtl_client.py PORT plan X Y Z        -> sends the plan (T_M6_implant, identity rotation,
                                             translation in mm) as device ImplantPlan and
                                             prints the STATUS the server answers with

pyigtl neither checks the CRC nor knows STATUS: the CRC is checked here with pyigtl's own
CRC-64 (crcmod) over each body as received, and STATUS is a small MessageBase subclass.
"""

import json
import struct
import sys
import time

import numpy as np
import pyigtl
from pyigtl import messages as igtl_messages

crc_seen = []  # (device, type, crc in header, crc of body)

_parse_header = igtl_messages.MessageBase.parse_header
_unpack = igtl_messages.MessageBase.unpack


def parse_header(header):
    fields = _parse_header(header)
    fields["crc"] = struct.unpack("> Q", header[50:58])[0]
    return fields


def unpack(self, header_fields, body):
    crc_seen.append(
        (header_fields["device_name"], header_fields["message_type"], header_fields["crc"],
         igtl_messages.CRC64(body)))
    _unpack(self, header_fields, body)


igtl_messages.MessageBase.parse_header = staticmethod(parse_header)
igtl_messages.MessageBase.unpack = unpack


class StatusMessage(igtl_messages.MessageBase):
    def __init__(self, timestamp=None, device_name=None):
        igtl_messages.MessageBase.__init__(self, timestamp=timestamp, device_name=device_name)
        self._message_type = "STATUS"
        self.code = 0
        self.subcode = 0
        self.error_name = ""
        self.status_message = ""
        self._valid_message = True

    def _unpack_content(self, content):
        self.code, self.subcode, name = struct.unpack("> H q 20s", content[:30])
        self.error_name = name.decode().rstrip("\0")
        self.status_message = content[30:].split(b"\0")[0].decode()


igtl_messages.message_type_to_class_constructor["STATUS"] = StatusMessage


def connect(port):
    client = pyigtl.OpenIGTLinkClient(host="127.0.0.1", port=port)
    deadline = time.time() + 10
    while not client.is_connected():
        if time.time() > deadline:
            sys.exit("cannot connect to 127.0.0.1:%d" % port)
        time.sleep(0.01)
    return client


def emit(message):
    record = {"device": message.device_name, "type": message.message_type,
              "message_id": message.message_id, "header_version": message.header_version}
    if message.message_type == "TRANSFORM":
        record["matrix"] = np.asarray(message.matrix, dtype=float).tolist()
    if message.message_type == "STATUS":
        record.update(code=message.code, subcode=message.subcode,
                      error_name=message.error_name, status_message=message.status_message)
    print(json.dumps(record), flush=True)


class GetStatusMessage(igtl_messages.MessageBase):
    """GET_STATUS (no content) in header version 2: tells the server this client speaks
    version 2 (until a client does, dynreg-igtl sends it version 1)."""

    def __init__(self, device_name=None):
        igtl_messages.MessageBase.__init__(self, device_name=device_name)
        self._message_type = "GET_STATUS"
        self.header_version = 2
        self._valid_message = True

    def _pack_content(self):
        return b""


def receive(port, seconds):
    client = connect(port)
    client.send_message(GetStatusMessage(device_name="GateStatus"), wait=True)
    end = time.time() + seconds
    while time.time() < end:
        for message in client.get_latest_messages():
            emit(message)
        time.sleep(0.002)
    client.stop()
    bad = [c for c in crc_seen if c[2] != c[3]]
    print(json.dumps({"crc_checked": len(crc_seen), "crc_bad": len(bad)}), flush=True)


def plan(port, x, y, z):
    client = connect(port)
    matrix = np.eye(4)
    matrix[:3, 3] = [x, y, z]
    client.send_message(pyigtl.TransformMessage(matrix, device_name="ImplantPlan"), wait=True)
    reply = client.wait_for_message("ImplantPlan", timeout=10)
    client.stop()
    if reply is None:
        sys.exit("no STATUS for ImplantPlan within 10 s")
    emit(reply)


if __name__ == "__main__":
    port = int(sys.argv[1])
    if sys.argv[2] == "receive":
        receive(port, float(sys.argv[3]))
    else:
        plan(port, *(float(v) for v in sys.argv[3:6]))
