#!/usr/bin/env python3
"""Reads a candump log with python-can's CanutilsLogReader and prints one JSON object per
message, so quama-dose's tests can compare python-can's reading with what the driver saw."""

import json
import sys

from can.io.canutils import CanutilsLogReader


def main():
    for msg in CanutilsLogReader(sys.argv[1]):
        print(json.dumps({
            "timestamp": msg.timestamp,
            "channel": msg.channel,
            "id": msg.arbitration_id,
            "extended": msg.is_extended_id,
            "remote": msg.is_remote_frame,
            "error": msg.is_error_frame,
            "rx": msg.is_rx,
            "dlc": msg.dlc,
            "data": bytes(msg.data or b"").hex(),
        }))


if __name__ == "__main__":
    main()
