"""Drives a balance with mettler-toledo-device (a third-party MT-SICS client) for
tests/mtsics_peers.rs.

Usage: mettler_client.py PORT

Phase 1 prints one JSON object with what the library reads from the balance, then waits
for a line "next" on stdin (the test changes the load meanwhile); phase 2 zeroes and
prints a second JSON object. Any exception is printed as {"error": ...} with exit code 1.
"""
import json
import sys
import traceback


def main() -> int:
    port = sys.argv[1]
    try:
        from mettler_toledo_device import MettlerToledoDevice

        # The library's 50 ms read timeout is tight for a loaded machine; 1 s is still far
        # below the test's watchdog.
        dev = MettlerToledoDevice(port=port, timeout=1.0)
        first = {
            "serial_number": dev.get_serial_number(),
            "balance_data": dev.get_balance_data(),
            "software_version": dev.get_software_version(),
            "weight_stable": dev.get_weight_stable(),
            "weight": dev.get_weight(),
            # 25 g is outside the zero range of a 220 g balance: Z is refused with Z +.
            "zero_stable_loaded": dev.zero_stable(),
        }
        print(json.dumps(first), flush=True)
        if sys.stdin.readline().strip() != "next":
            raise RuntimeError("expected 'next' on stdin")
        second = {
            "zero_stable": dev.zero_stable(),
            "weight_after_zero": dev.get_weight(),
            "zero_immediate": dev.zero(),
        }
        print(json.dumps(second), flush=True)
        dev.close()
        return 0
    except Exception as error:  # reported to the test, which fails with it
        print(json.dumps({"error": repr(error), "trace": traceback.format_exc()}), flush=True)
        return 1


if __name__ == "__main__":
    sys.exit(main())
