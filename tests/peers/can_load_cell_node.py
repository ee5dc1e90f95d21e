#!/usr/bin/env python3
"""A CiA 404 load cell on a CAN bus, for quama-dose's CAN driver tests.

A `canopen` LocalNode (object dictionary from load_cell.eds beside this file) on a python-can
bus: slcan on a serial port / pty, or a socketcand server. Once the driver sends NMT start,
TPDO1 (net value INTEGER32 counts + status byte) goes out every 100 ms. The SDO server
answers reads and writes; writing the autotare signature to 0x6139 tares the present gross
load, writing 0x6138 sets the tare value (0 clears it).

Control on stdin, one command a line; each is answered on stdout:
  set <gross_counts> <status>   ->  ok <net_counts> <status>
  state                         ->  state <NMT state> <gross> <tare> <net>
  quit                          ->  bye
Lines printed unasked: `ready` once on the bus, `operational` after NMT start.
A watchdog ends the process after --watchdog-s seconds whatever happens.
"""

import argparse
import os
import pathlib
import sys
import threading
import time

import canopen

AUTOTARE_SIGNATURE = 0x61726174
EDS = pathlib.Path(__file__).with_name("load_cell.eds")


def say(line):
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--interface", choices=["slcan", "socketcand"], required=True)
    parser.add_argument("--channel", required=True, help="pty path (slcan) or CAN channel (socketcand)")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=0)
    parser.add_argument("--node-id", type=int, default=1)
    parser.add_argument("--watchdog-s", type=float, default=60.0)
    args = parser.parse_args()

    watchdog = threading.Timer(args.watchdog_s, lambda: os._exit(3))
    watchdog.daemon = True
    watchdog.start()

    network = canopen.Network()
    if args.interface == "slcan":
        network.connect(interface="slcan", channel=args.channel, bitrate=500000, sleep_after_open=0)
    else:
        network.connect(interface="socketcand", channel=args.channel, host=args.host, port=args.port)

    node = canopen.LocalNode(args.node_id, str(EDS))
    network.add_node(node)
    lock = threading.Lock()
    cell = {"gross": 0, "tare": 0, "status": 0x01}
    tpdo = node.tpdo[1]

    def publish():
        # Caller holds the lock. The TPDO and the object dictionary show the same net value.
        net = cell["gross"] - cell["tare"]
        tpdo["Net value"].raw = net
        tpdo["Status"].raw = cell["status"]
        tpdo.update()
        node.data_store.setdefault(0x6140, {})[0] = net.to_bytes(4, "little", signed=True)
        node.data_store.setdefault(0x6150, {})[0] = bytes([cell["status"]])
        return net

    def on_write(index, subindex, od, data):
        with lock:
            if index == 0x6139 and int.from_bytes(data, "little") == AUTOTARE_SIGNATURE:
                cell["tare"] = cell["gross"]
            elif index == 0x6138:
                cell["tare"] = int.from_bytes(data, "little", signed=True)
            else:
                return
            publish()

    node.add_write_callback(on_write)
    tpdo.read(from_od=True)
    with lock:
        publish()
    say("ready")

    def start_when_operational():
        while node.nmt.state != "OPERATIONAL":
            time.sleep(0.01)
        with lock:
            tpdo.start(0.1)
        say("operational")

    threading.Thread(target=start_when_operational, daemon=True).start()

    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        if words[0] == "set" and len(words) == 3:
            with lock:
                cell["gross"] = int(words[1])
                cell["status"] = int(words[2], 0)
                net = publish()
            say(f"ok {net} {cell['status']}")
        elif words[0] == "state":
            with lock:
                say(f"state {node.nmt.state} {cell['gross']} {cell['tare']} {cell['gross'] - cell['tare']}")
        elif words[0] == "quit":
            break
        else:
            say(f"error unknown command {line.strip()!r}")
    tpdo.stop()
    network.disconnect()
    say("bye")


if __name__ == "__main__":
    main()
