"""A virtual NAO for the tests: libqi (`pip install qi`) hosts an ALMotion
service that records every call, and the services the agent's telemetry
and identify read or drive: ALBattery (64 %), ALMemory (joint
temperatures: 41.5 °C, LKneePitch 72 °C), ALRobotPosture ("Standing") and
ALLeds (its calls recorded with ALMotion's).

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
        self.stiffness = float(stiffnesses)

    def getStiffnesses(self, names):
        return [getattr(self, "stiffness", 0.0)] * 26

    def angleInterpolation(self, names, angles, times, is_absolute):
        self.record("angleInterpolation", names, angles, times, is_absolute)
        if isinstance(times, (int, float)) and times >= 0.5:
            time.sleep(times)

    def setAngles(self, names, angles, fraction):
        self.record("setAngles", names, angles, fraction)

    def rest(self):
        self.record("rest")


class ALBattery:
    def getBatteryCharge(self):
        return 64


class ALMemory:
    def getListData(self, keys):
        return [72.0 if "/LKneePitch/" in k else 41.5 for k in keys]


class ALRobotPosture:
    def getPostureFamily(self):
        return "Standing"


class ALLeds:
    def __init__(self, motion):
        self.motion = motion

    def fadeRGB(self, name, rgb, duration):
        self.motion.record("fadeRGB", name, rgb, duration)

    def reset(self, name):
        self.motion.record("resetLeds", name)


def main():
    out = sys.argv[1]
    port = sys.argv[2] if len(sys.argv) > 2 else "0"
    session = qi.Session()
    session.listenStandalone("tcp://127.0.0.1:" + port)
    motion = ALMotion()
    session.registerService("ALMotion", motion)
    session.registerService("ALBattery", ALBattery())
    session.registerService("ALMemory", ALMemory())
    session.registerService("ALRobotPosture", ALRobotPosture())
    session.registerService("ALLeds", ALLeds(motion))
    print(session.endpoints()[0], flush=True)
    sys.stdin.read()
    with motion.lock:
        calls = list(motion.calls)
    with open(out, "w") as f:
        json.dump(calls, f)
    session.close()


if __name__ == "__main__":
    main()
