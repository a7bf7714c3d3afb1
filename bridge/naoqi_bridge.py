"""Chorus's NAOqi bridge: ALMotion through libqi's Python binding (`qi`).

The robot agent starts this with the NAO's URL and writes one JSON object
per line on its stdin:

    {"op": "start", "names": [...], "angles": [...]}   stiffness on, a slow move there
    {"op": "move", "names": [...], "angles": [...], "duration": 0.15}
    {"op": "rest"}                                      safe rest, stiffness off, exit
    {"op": "identify"}                                  blink the eyes (ALLeds)

It answers with events, one JSON object per line on stdout:
{"event": "connected" | "disconnected" | "rested" | "error", ...}, and once
a second while connected {"event": "telemetry", "battery": 0..1,
"hottest_c": C, "hottest": JOINT, "stiffness": 0..1, "fallen": bool}
(ALBattery, ALMemory's joint temperatures, ALMotion's stiffnesses,
ALRobotPosture's posture family), each left out where the NAO cannot say.

Only the newest move is kept: while a call is on its way, or while the NAO
is away, older moves are dropped, never queued. When the NAO comes back, the
bridge turns the stiffness on again and moves slowly to the newest pose
before it follows the moves again. End of input (the agent died) is a rest.
"""

import json
import sys
import threading
import time

import qi

SLOW_MOVE_S = 2.0
RECONNECT_MOVE_S = 1.0
# While the NAO is away, connect again after this long, doubling to the
# most: not at the rate moves come in (a hundred a second).
RETRY_FIRST_S = 0.2
RETRY_MOST_S = 2.0
# Telemetry: once a second (a low rate: these are remote calls).
TELEMETRY_S = 1.0
TEMPERATURE_KEY = "Device/SubDeviceList/%s/Temperature/Sensor/Value"


EMIT_LOCK = threading.Lock()


def emit(event, **fields):
    fields["event"] = event
    line = json.dumps(fields) + "\n"
    with EMIT_LOCK:
        sys.stdout.write(line)
        sys.stdout.flush()


class Inbox:
    """The newest move, and the control messages in order."""

    def __init__(self):
        self.cond = threading.Condition()
        self.move = None
        self.control = []

    def reader(self):
        for line in sys.stdin:
            try:
                msg = json.loads(line)
            except ValueError as e:
                emit("error", text="bad line from the agent: %s" % e)
                continue
            with self.cond:
                if msg.get("op") == "move":
                    self.move = msg
                else:
                    self.control.append(msg)
                self.cond.notify()
        with self.cond:
            self.control.append({"op": "rest", "why": "the agent's input closed"})
            self.cond.notify()

    def take(self, timeout):
        with self.cond:
            if not self.control and self.move is None:
                self.cond.wait(timeout)
            if self.control:
                return self.control.pop(0)
            msg, self.move = self.move, None
            return msg


def connect(url):
    session = qi.Session()
    session.connect(url)
    return session, session.service("ALMotion")


def telemetry(session, motion, joints):
    """What the NAO says of its body; a service it lacks, or a reading it
    cannot give, is left out."""
    out = {}
    try:
        out["battery"] = float(session.service("ALBattery").getBatteryCharge()) / 100.0
    except Exception:  # a missing service, or a value that is no number
        pass
    if joints:
        try:
            temps = session.service("ALMemory").getListData([TEMPERATURE_KEY % j for j in joints])
            pairs = [(float(t), j) for t, j in zip(temps, joints) if t is not None]
            if pairs:
                c, j = max(pairs)
                out["hottest_c"], out["hottest"] = c, j
        except Exception:
            pass
    try:
        s = [float(v) for v in motion.getStiffnesses("Body")]
        if s:
            out["stiffness"] = sum(s) / len(s)
    except Exception:
        pass
    try:
        family = session.service("ALRobotPosture").getPostureFamily()
        out["fallen"] = str(family).startswith("Lying")
    except Exception:
        pass
    return out


class Telemetry:
    """Reads the body once a second on a thread of its own, so that no
    remote call of it ever delays a move or the rest."""

    def __init__(self):
        self.joints = []
        self.session = self.motion = None
        self.lock = threading.Lock()
        threading.Thread(target=self.run, daemon=True).start()

    def connected(self, session, motion):
        with self.lock:
            self.session, self.motion = session, motion

    def run(self):
        while True:
            time.sleep(TELEMETRY_S)
            with self.lock:
                session, motion, joints = self.session, self.motion, list(self.joints)
            if session is None:
                continue
            try:
                emit("telemetry", **telemetry(session, motion, joints))
            except Exception as e:  # never the end of the bridge
                emit("error", text="telemetry: %s" % e)


def blink(session):
    """The eyes blink three times, then back to their colour."""
    try:
        leds = session.service("ALLeds")
        for _ in range(3):
            leds.fadeRGB("FaceLeds", 0x00FFFFFF, 0.1)
            leds.fadeRGB("FaceLeds", 0x00000000, 0.1)
        leds.reset("FaceLeds")
    except RuntimeError as e:
        emit("error", text="identify: %s" % e)


def rest(motion):
    try:
        motion.rest()
    finally:
        motion.setStiffnesses("Body", 0.0)


def main():
    url = sys.argv[1]
    inbox = Inbox()
    threading.Thread(target=inbox.reader, daemon=True).start()
    session = motion = None
    started = None  # the pose to go back to after a reconnect
    newest = None
    pending = None  # the async call in flight
    retry = RETRY_FIRST_S
    body = Telemetry()
    while True:
        if motion is None:
            try:
                session, motion = connect(url)
                retry = RETRY_FIRST_S
                emit("connected", url=url)
                if started is not None:
                    motion.setStiffnesses("Body", 1.0)
                    pose = newest or started
                    motion.angleInterpolation(pose["names"], pose["angles"], RECONNECT_MOVE_S, True)
                    # What came in during the slow move is stale.
                    with inbox.cond:
                        inbox.move = None
            except RuntimeError as e:
                session = motion = None
                emit("disconnected", reason=str(e), retry_s=retry)
                # Until the next try: a rest ends it, a start or a move is
                # the pose the slow move goes to after the reconnect.
                deadline = time.monotonic() + retry
                retry = min(retry * 2.0, RETRY_MOST_S)
                while True:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    msg = inbox.take(left)
                    if msg is not None and msg.get("op") == "rest":
                        emit("rested", reached=False)
                        return
                    if msg is not None and msg.get("op") == "start":
                        started = msg
                        body.joints = msg.get("names", [])
                    elif msg is not None and msg.get("op") == "move":
                        # The pose to go back to once the NAO is there.
                        newest = msg
                continue
        body.connected(session, motion)
        msg = inbox.take(0.1)
        if msg is None:
            continue
        try:
            op = msg.get("op")
            if op == "identify":
                threading.Thread(target=blink, args=(session,), daemon=True).start()
                continue
            if op == "start":
                # The joints to read the temperatures of: the dance's.
                body.joints = msg.get("names", [])
                motion.setStiffnesses("Body", 1.0)
                motion.angleInterpolation(msg["names"], msg["angles"], SLOW_MOVE_S, True)
                started = msg
                with inbox.cond:
                    inbox.move = None
            elif op == "move":
                if pending is not None and not pending.isFinished():
                    # A call still on its way: this one replaces the next.
                    with inbox.cond:
                        if inbox.move is None:
                            inbox.move = msg
                    time.sleep(0.002)
                    continue
                if pending is not None and pending.hasError():
                    raise RuntimeError(pending.error())
                newest = msg
                pending = motion.angleInterpolation(
                    msg["names"], msg["angles"], msg["duration"], True, _async=True
                )
            elif op == "rest":
                rest(motion)
                emit("rested", reached=True)
                return
        except RuntimeError as e:
            emit("disconnected", reason=str(e))
            try:
                session.close()
            except RuntimeError:
                pass
            session = motion = pending = None
            body.connected(None, None)
            if msg.get("op") == "rest":
                emit("rested", reached=False)
                return


if __name__ == "__main__":
    main()
