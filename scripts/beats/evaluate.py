#!/usr/bin/env python3
"""Scores beat trackers on a beat set (scripts/beats/make_set.py): Chorus's
`chorus tempo --json` and, where the Python running this has librosa,
librosa's `beat_track`, on the same files in one run.

    scripts/beats/evaluate.py SET_DIR --chorus BIN [--json OUT] [--live]

With --live it scores the causal tracker instead (`chorus tempo --live`:
each song heard from its start as if live, every beat announced before it
falls), over the whole song and after its first 8 s (the time a listener
needs to find the beat), with how long before its beat each was announced.

Per song: the beat F-measure (MIREX: ±70 ms, each reference beat matched
once) against the notated beats, and allowing the beat at double or half
the notated level (the best of the notated beats, their doubling, and
every other beat at either phase); the tempo right (the median beat
period within 4 % of the notated one, or of its double or half); the
downbeat F-measure (±70 ms) where the tracker gives downbeats.
Summary: mean F, songs with F ≥ 0.9, tempo right, downbeats right
(downbeat F ≥ 0.8).
"""

import argparse
import glob
import json
import os
import subprocess
import sys

WINDOW = 0.07


def f_measure(ref, est, window=WINDOW):
    if not ref or not est:
        return 0.0
    used = [False] * len(est)
    hits = 0
    j0 = 0
    est_sorted = sorted(est)
    for r in ref:
        best, best_d = None, window
        for i in range(j0, len(est_sorted)):
            d = est_sorted[i] - r
            if d > window:
                break
            if d < -window:
                j0 = i + 1
                continue
            if not used[i] and abs(d) <= best_d:
                best, best_d = i, abs(d)
        if best is not None:
            used[best] = True
            hits += 1
    p, rc = hits / len(est), hits / len(ref)
    return 0.0 if p + rc == 0 else 2 * p * rc / (p + rc)


def levels(beats):
    """The notated beats, their double and their halves."""
    double = []
    for a, b in zip(beats, beats[1:]):
        double += [a, (a + b) / 2]
    double += beats[-1:]
    return [beats, double, beats[0::2], beats[1::2]]


def median_period(beats):
    gaps = sorted(b - a for a, b in zip(beats, beats[1:]))
    return gaps[len(gaps) // 2] if gaps else None


def local_periods(beats):
    """At each beat, the median of the (up to) five spacings around it."""
    gaps = [b - a for a, b in zip(beats, beats[1:])]
    out = []
    for i in range(len(beats)):
        around = sorted(gaps[max(0, i - 2) : i + 3])
        out.append(around[len(around) // 2] if around else None)
    return out


def tempo_right(ref, est):
    """The local tempo within 4 % of the notated one (or of its double or
    half, the same level for the whole song) at 90 % of the notated beats:
    a song whose tempo changes is right only where it is followed."""
    if len(est) < 3 or len(ref) < 3:
        return False
    pr, pe = local_periods(ref), local_periods(est)
    near = []
    j = 0
    for t, p in zip(ref, pr):
        while j + 1 < len(est) and abs(est[j + 1] - t) <= abs(est[j] - t):
            j += 1
        near.append((p, pe[j]))
    for k in (1.0, 2.0, 0.5):
        ok = sum(1 for p, q in near if p and q and abs(q / (p * k) - 1) <= 0.04)
        if ok >= 0.9 * len(near):
            return True
    return False


def chorus(binary, wav, live=False):
    args = [binary, "tempo", wav, "--json"] + (["--live"] if live else [])
    out = subprocess.run(args, capture_output=True, text=True)
    if out.returncode != 0:
        return {"beats": [], "downbeats": []}
    return json.loads(out.stdout)


def librosa_beats(wav):
    import librosa

    y, sr = librosa.load(wav, sr=None, mono=True)
    _, frames = librosa.beat.beat_track(y=y, sr=sr)
    return {"beats": [float(t) for t in librosa.frames_to_time(frames, sr=sr)], "downbeats": None}


def score(meta, found):
    ref, est = meta["beats"], found.get("beats") or []
    row = {
        "f": f_measure(ref, est),
        "f_octave": max(f_measure(level, est) for level in levels(ref)),
        "tempo_right": tempo_right(ref, est),
    }
    down = found.get("downbeats")
    row["downbeat_f"] = None if down is None else f_measure(meta["downbeats"], down)
    return row


def summary(rows):
    n = len(rows)
    if n == 0:
        print("no songs in", a.set_dir)
        return
    s = {
        "songs": n,
        "mean_f": sum(r["f"] for r in rows) / n,
        "mean_f_octave": sum(r["f_octave"] for r in rows) / n,
        "f_at_least_0_9": sum(1 for r in rows if r["f"] >= 0.9),
        "f_octave_at_least_0_9": sum(1 for r in rows if r["f_octave"] >= 0.9),
        "tempo_right": sum(1 for r in rows if r["tempo_right"]),
    }
    downs = [r["downbeat_f"] for r in rows if r["downbeat_f"] is not None]
    s["downbeats_right"] = sum(1 for d in downs if d >= 0.8) if downs else None
    return s


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("set_dir")
    p.add_argument("--chorus", required=True)
    p.add_argument("--json")
    p.add_argument("--no-librosa", action="store_true")
    p.add_argument("--live", action="store_true", help="score the causal tracker")
    a = p.parse_args()
    if a.live:
        return live(a)
    try:
        if a.no_librosa:
            raise ImportError
        import librosa  # noqa: F401

        trackers = ["chorus", "librosa"]
    except ImportError:
        trackers = ["chorus"]
    results = {t: [] for t in trackers}
    for wav in sorted(glob.glob(os.path.join(a.set_dir, "*.wav"))):
        name = os.path.basename(wav)[:-4]
        meta = json.load(open(wav[:-4] + ".json"))
        line = ["%-26s %-5s %-6s" % (name, meta["meter"], meta["tempo"])]
        for t in trackers:
            found = chorus(a.chorus, wav) if t == "chorus" else librosa_beats(wav)
            row = score(meta, found)
            row["song"] = name
            results[t].append(row)
            d = "  -  " if row["downbeat_f"] is None else "%.2f" % row["downbeat_f"]
            line.append("%s F %.2f (oct %.2f) tempo %s down %s" % (t, row["f"], row["f_octave"], "ok" if row["tempo_right"] else "NO", d))
        print(" | ".join(line), flush=True)
    out = {t: {"songs": results[t], "summary": summary(results[t])} for t in trackers}
    for t in trackers:
        print(t, json.dumps(out[t]["summary"]))
    if a.json:
        json.dump(out, open(a.json, "w"), indent=1)


WARM_UP_S = 8.0


def median(xs):
    xs = sorted(xs)
    return xs[len(xs) // 2] if xs else None


def live(a):
    """The causal tracker: F over the whole song and after WARM_UP_S, the
    tempo right after WARM_UP_S, and how far ahead beats are announced."""
    rows = []
    for wav in sorted(glob.glob(os.path.join(a.set_dir, "*.wav"))):
        name = os.path.basename(wav)[:-4]
        meta = json.load(open(wav[:-4] + ".json"))
        found = chorus(a.chorus, wav, live=True)
        est = found.get("beats") or []
        ahead = [b - n for b, n in zip(est, found.get("announced") or [])]
        ref = meta["beats"]
        ref_late = [t for t in ref if t >= WARM_UP_S]
        est_late = [t for t in est if t >= WARM_UP_S - WINDOW]
        row = {
            "song": name,
            "f": f_measure(ref, est),
            "f_after_warm_up": f_measure(ref_late, est_late),
            "f_octave_after_warm_up": max(f_measure([t for t in lv if t >= WARM_UP_S], est_late) for lv in levels(ref)),
            "tempo_right_after_warm_up": tempo_right(ref_late, est_late),
            "ahead_ms": None if not ahead else 1e3 * median(ahead),
        }
        rows.append(row)
        print("%-26s %-5s %-6s live F %.2f, after %.0f s %.2f (oct %.2f) tempo %s, announced %s ms ahead" % (
            name, meta["meter"], meta["tempo"], row["f"], WARM_UP_S, row["f_after_warm_up"], row["f_octave_after_warm_up"],
            "ok" if row["tempo_right_after_warm_up"] else "NO",
            "-" if row["ahead_ms"] is None else "%.0f" % row["ahead_ms"]), flush=True)
    n = len(rows)
    if n == 0:
        print("no songs in", a.set_dir)
        return
    s = {
        "songs": n,
        "mean_f": sum(r["f"] for r in rows) / n,
        "mean_f_after_warm_up": sum(r["f_after_warm_up"] for r in rows) / n,
        "mean_f_octave_after_warm_up": sum(r["f_octave_after_warm_up"] for r in rows) / n,
        "f_after_warm_up_at_least_0_9": sum(1 for r in rows if r["f_after_warm_up"] >= 0.9),
        "tempo_right_after_warm_up": sum(1 for r in rows if r["tempo_right_after_warm_up"]),
        "median_ahead_ms": median([r["ahead_ms"] for r in rows if r["ahead_ms"] is not None]),
    }
    print("chorus live", json.dumps(s))
    if a.json:
        json.dump({"live": {"songs": rows, "summary": s}}, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    main()
