"""A header-version-1 OpenIGTLink client written from the protocol's specification alone,
as a client built on the OpenIGTLink library before version 3 behaves: it never sends, and
accepts only header version 1 (58-byte header; the body is the content, no extended header).

    igtl_v1_client.py PORT SECONDS   -> one JSON line per message, then a summary line

Each message: VERSION u16, TYPE char[12], DEVICE_NAME char[20], TIMESTAMP u64, BODY_SIZE u64,
CRC u64 (CRC-64 ECMA-182 of the body), all big-endian, then BODY_SIZE bytes of body. A
header of another version ends the run (as the 1.x library refuses it) and is reported.
"""

import json
import socket
import struct
import sys
import time

POLY = 0x42F0E1EBA9EA3693
MASK = (1 << 64) - 1
TABLE = []
for byte in range(256):
    crc = byte << 56
    for _ in range(8):
        crc = ((crc << 1) ^ POLY) & MASK if crc & (1 << 63) else (crc << 1) & MASK
    TABLE.append(crc)


def crc64(data):
    crc = 0
    for b in data:
        crc = TABLE[((crc >> 56) ^ b) & 0xFF] ^ ((crc << 8) & MASK)
    return crc


def name(field):
    return field.split(b"\0")[0].decode("ascii")


def main(port, seconds):
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    sock.settimeout(0.2)
    end = time.time() + seconds
    inbox = b""
    count = {"messages": 0, "crc_bad": 0, "other_version": 0}
    while time.time() < end:
        try:
            chunk = sock.recv(65536)
        except socket.timeout:
            continue
        if not chunk:
            break
        inbox += chunk
        while len(inbox) >= 58:
            version, mtype, device, stamp, size, crc = struct.unpack("> H 12s 20s Q Q Q", inbox[:58])
            if version != 1:
                count["other_version"] += 1
                print(json.dumps({"error": "header version %d" % version}), flush=True)
                print(json.dumps(count), flush=True)
                return
            if len(inbox) < 58 + size:
                break
            body = inbox[58:58 + size]
            inbox = inbox[58 + size:]
            record = {"device": name(device), "type": name(mtype), "header_version": version,
                      "body_size": size, "crc_ok": crc64(body) == crc}
            count["messages"] += 1
            count["crc_bad"] += 0 if record["crc_ok"] else 1
            if record["type"] == "TRANSFORM" and size == 48:
                record["matrix"] = list(struct.unpack("> 12f", body))
            if record["type"] == "STATUS" and size >= 30:
                code, subcode, error_name = struct.unpack("> H q 20s", body[:30])
                record.update(code=code, subcode=subcode, error_name=name(error_name))
            print(json.dumps(record), flush=True)
    sock.close()
    print(json.dumps(count), flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), float(sys.argv[2]))
