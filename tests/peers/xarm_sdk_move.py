"""Drive a (simulated) xArm with the vendor's own SDK and print what it saw as JSON.

Usage: xarm_sdk_move.py X Y Z ROLL PITCH YAW [SPEED]
Environment: XARM_UDS_DIR, XARM_REPORT_TYPE (rich, normal or real), XARM_PEER_WATCHDOG_S.

Connects to 127.0.0.1 (the SDK then uses /tmp/xarmcontroller_uds_502 when it exists;
with XARM_UDS_DIR set, the SDK's literal /tmp is replaced by that directory so that tests
can run side by side without sharing /tmp's socket names),
enables, sets mode 0 and state 0, moves with set_position(..., wait=True) and reads the
pose back with get_position. A watchdog thread ends the process with exit code 3 if the
whole sequence takes longer than WATCHDOG_S, so a misbehaving server can never hang the
test suite.
"""
import json
import os
import sys
import threading
import time

WATCHDOG_S = float(os.environ.get("XARM_PEER_WATCHDOG_S", "30"))


def watchdog():
    time.sleep(WATCHDOG_S)
    sys.stdout.write(json.dumps({"error": "watchdog: no result within %.0f s" % WATCHDOG_S}) + "\n")
    sys.stdout.flush()
    os._exit(3)


def redirect_uds(uds_dir):
    """Points the SDK's hard-coded /tmp/xarmcontroller_uds_<port> at `uds_dir`."""
    import types
    import xarm.core.comm.socket_port as socket_port

    prefix = "/tmp/xarmcontroller_uds_"

    def join(path, *rest):
        if path.startswith(prefix):
            path = os.path.join(uds_dir, path[len("/tmp/"):])
        return os.path.join(path, *rest)

    socket_port.os = types.SimpleNamespace(path=types.SimpleNamespace(join=join, exists=os.path.exists))


def main():
    threading.Thread(target=watchdog, daemon=True).start()
    if os.environ.get("XARM_UDS_DIR"):
        redirect_uds(os.environ["XARM_UDS_DIR"])
    target = [float(v) for v in sys.argv[1:7]]
    speed = float(sys.argv[7]) if len(sys.argv) > 7 else 200.0
    from xarm.wrapper import XArmAPI

    report_type = os.environ.get("XARM_REPORT_TYPE", "rich")
    arm = XArmAPI("127.0.0.1", is_radian=False, report_type=report_type)
    out = {"version": arm.version, "connected": arm.connected}
    out["motion_enable"] = arm.motion_enable(enable=True)
    out["set_mode"] = arm.set_mode(0)
    out["set_state"] = arm.set_state(state=0)
    time.sleep(0.3)  # let a report packet with the new state arrive
    t0 = time.monotonic()
    out["set_position"] = arm.set_position(*target, speed=speed, mvacc=2000, wait=True, timeout=20)
    out["move_s"] = time.monotonic() - t0
    code, pose = arm.get_position(is_radian=False)
    out["get_position"] = code
    out["pose"] = pose
    code, state = arm.get_state()
    out["state"] = state
    out["error_code"], out["warn_code"] = arm.error_code, arm.warn_code
    arm.disconnect()
    sys.stdout.write(json.dumps(out) + "\n")
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
