#!/usr/bin/env python3
"""Writes a candump log with python-can's CanutilsLogWriter: a load cell's TPDOs and a mix
of the frame kinds python-can can log (extended ids, remote frames, an error frame, sent
frames). Prints one JSON object per message written, for comparison with the Rust reader."""

import json
import sys

import can
from can.io.canutils import CanutilsLogWriter


def main():
    t0 = 1700000000.0
    messages = [
        can.Message(timestamp=t0, arbitration_id=0x000, data=[1, 1], is_extended_id=False, is_rx=False),
        can.Message(timestamp=t0 + 0.05, arbitration_id=0x701, data=[0x05], is_extended_id=False),
    ]
    for i, counts in enumerate([0, 1234, 2500, 2500, 2501, -120]):
        status = 0x01 if i >= 3 else 0x00
        data = counts.to_bytes(4, "little", signed=True) + bytes([status])
        messages.append(can.Message(timestamp=t0 + 0.1 * (i + 1), arbitration_id=0x181, data=data,
                                    is_extended_id=False, channel="can0"))
    messages += [
        can.Message(timestamp=t0 + 0.75, arbitration_id=0x1ABCDEF0, data=b"\xde\xad", is_extended_id=True),
        can.Message(timestamp=t0 + 0.8, arbitration_id=0x601, is_remote_frame=True, dlc=0, is_extended_id=False),
        can.Message(timestamp=t0 + 0.85, is_error_frame=True, data=bytes(8)),
        can.Message(timestamp=t0 + 0.9, arbitration_id=0x181, data=bytes([0x10, 0x27, 0, 0, 1]),
                    is_extended_id=False, channel="can1"),
    ]
    with CanutilsLogWriter(sys.argv[1], channel="can0") as writer:
        for msg in messages:
            writer.on_message_received(msg)
    for msg in messages:
        print(json.dumps({
            "timestamp": msg.timestamp,
            "id": msg.arbitration_id,
            "extended": msg.is_extended_id,
            "remote": msg.is_remote_frame,
            "error": msg.is_error_frame,
            "rx": msg.is_rx,
            "data": bytes(msg.data or b"").hex(),
            "channel": msg.channel or "can0",
        }))


if __name__ == "__main__":
    main()
