"""A virtual NAO for the tests: libqi (`pip install qi`) hosts an ALMotion
service that records every call.

    python3 tests/virtual_nao.py CALLS.json [PORT]

Prints its URL on the first line, then serves until its stdin closes, and
writes the calls (JSON: a list of [time, method, args...]) to CALLS.json.
The slow moves (angleInterpolation with a time of 0.5 s or more) take their
time, as on a robot.
"""

import json
import sys
import threading
import time

import qi


class ALMotion:
    def __init__(self):
        self.lock = threading.Lock()
        self.calls = []

    def record(self, *call):
        with self.lock:
            self.calls.append([time.time()] + list(call))

    def setStiffnesses(self, names, stiffnesses):
        self.record("setStiffnesses", names, stiffnesses)

    def angleInterpolation(self, names, angles, times, is_absolute):
        self.record("angleInterpolation", names, angles, times, is_absolute)
        if isinstance(times, (int, float)) and times >= 0.5:
            time.sleep(times)

    def setAngles(self, names, angles, fraction):
        self.record("setAngles", names, angles, fraction)

    def rest(self):
        self.record("rest")


def main():
    out = sys.argv[1]
    port = sys.argv[2] if len(sys.argv) > 2 else "0"
    session = qi.Session()
    session.listenStandalone("tcp://127.0.0.1:" + port)
    motion = ALMotion()
    session.registerService("ALMotion", motion)
    print(session.endpoints()[0], flush=True)
    sys.stdin.read()
    with motion.lock:
        calls = list(motion.calls)
    with open(out, "w") as f:
        json.dump(calls, f)
    session.close()


if __name__ == "__main__":
    main()
