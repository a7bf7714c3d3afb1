#!/usr/bin/env python3
"""Trains the beat net (src/music/beat_net.rs): how much each moment of a
recording sounds like a notated beat, a one-hidden-layer MLP over the
flux of band groups around it, and the out-of-fold cues that the level
(train_bars.py, stage 0) is fitted on.

    scripts/beats/train_beat_net.py OUT_DIR [--chorus BIN] [--write]

Needs numpy and scikit-learn (a virtualenv: `python3 -m venv v &&
v/bin/pip install numpy scikit-learn`); nothing that runs Chorus does.

1. The training songs of train_bars.py (the same styles, seeds and
   soundfonts; rendered into OUT_DIR/train where they are not there yet).
2. `chorus tempo --beat-net` gives each song's net inputs (beat_net.rs's
   `inputs`: 50 frames a second, 12 band groups), the beats as tracked
   before their level is chosen, and the net's activation as the binary
   computes it (its scores: log-odds, within SCORE_LIMIT).
3. Labels: a net frame is a beat where a notated beat falls on it (the
   frame beat_net::at reads a beat frame at); the frames within one of a
   beat are left out. The negatives: the frames a quarter, a half and
   three quarters of the way to the next beat (the eighths and sixteenths
   between beats, what the level's cues weigh the beats against), and two
   per beat drawn at random (seeded).
4. Four nets, each with a quarter of the styles left out (train_bars.py's
   folds), give every song the net's cues (beat_net.rs via
   tempo::level_features: how the alternate tracked beats differ, how the
   points between them compare) from a net that never heard its style:
   OUT_DIR/beat_net_cues.json, which train_bars.py's level stage reads in
   place of the binary's own (an in-sample net would make the cues look
   surer than they are on a new song).
5. The shipped net, fitted on every song. With --write its weights go
   into src/music/beat_net/weights.rs, the binary is rebuilt, and the
   binary's activation is checked against this script's on some songs.
"""

import argparse
import json
import os
import subprocess
import sys

import numpy as np
from sklearn.neural_network import MLPClassifier

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import train_bars  # noqa: E402

ROOT = train_bars.ROOT
WEIGHTS = os.path.join(ROOT, "src", "music", "beat_net", "weights.rs")
# beat_net.rs's shape (checked against the binary's inputs).
GROUPS, FINE, BLOCK, COARSE, HIDDEN, POOL = 12, 10, 5, 20, 32, 4
# Negatives per beat frame: the points between beats (what the level's
# cues compare the beats with: the off-beat eighths, the sixteenths), at
# these fractions of the beat, and as many drawn at random.
BETWEEN = (0.25, 0.5, 0.75)
NEGATIVES = 2
SEED = 0
# beat_net.rs's SCORE_LIMIT.
SCORE_LIMIT = 16.0


def context(x):
    """beat_net.rs's `activation_of` inputs for every frame of `x` (frames
    x groups): the fine view (frames j-FINE..j+FINE), then the coarse one
    (blocks of BLOCK frames, means, the last padded with silence; blocks
    j/BLOCK-COARSE..+COARSE), zeros outside the song."""
    n = len(x)
    pad = np.pad(x, ((FINE, FINE), (0, 0)))
    fine = np.stack([pad[i : i + n] for i in range(2 * FINE + 1)], 1).reshape(n, -1)
    nb = (n + BLOCK - 1) // BLOCK
    blocks = np.pad(x, ((0, nb * BLOCK - n), (0, 0))).reshape(nb, BLOCK, GROUPS).sum(1) / BLOCK
    padb = np.pad(blocks, ((COARSE, COARSE), (0, 0)))
    at = np.arange(n) // BLOCK
    coarse = np.stack([padb[at + i] for i in range(2 * COARSE + 1)], 1).reshape(n, -1)
    return np.concatenate([fine, coarse], 1)


def net_frame(frame):
    """beat_net::at's net frame for a feature frame."""
    return (frame + POOL // 2) // POOL


def at(scores, frame):
    """beat_net::at."""
    j = net_frame(frame)
    w = scores[max(0, min(j - 1, len(scores))) : min(j + 2, len(scores))]
    return float(w.max()) if len(w) else -SCORE_LIMIT


def cues(scores, found):
    """tempo::net_level_cues: the size of the difference of the net's mean
    score at the even and the odd tracked beats, and its mean halfway
    between them less its mean at them."""
    beats = np.array([at(scores, k) for k in found])
    mids = np.array([at(scores, (a + b) // 2) for a, b in zip(found, found[1:])])
    return [abs(float(beats[0::2].mean() - beats[1::2].mean())), float(mids.mean() - beats.mean())]


def analyzed(chorus, out, songs):
    rows = []
    for groove, song, _ in songs:
        name = song[0]
        wav = os.path.join(out, name + ".wav")
        meta = json.load(open(os.path.join(out, name + ".json")))
        run = subprocess.run([chorus, "tempo", wav, "--beat-net"], capture_output=True, text=True)
        if run.returncode != 0:
            print("no beat net inputs:", name, run.stderr.strip(), flush=True)
            continue
        j = json.loads(run.stdout)
        x = np.array(j["inputs"], dtype=np.float64).reshape(-1, GROUPS)
        y = np.zeros(len(x))
        near = np.zeros(len(x), dtype=bool)
        frame = lambda t: net_frame(int(round((t - j["frame0_s"]) * j["frame_rate"])))
        for t in meta["beats"]:
            k = frame(t)
            if 0 <= k < len(x):
                y[k] = 1.0
                near[max(0, k - 1) : k + 2] = True
        between = [frame(a + f * (b - a)) for a, b in zip(meta["beats"], meta["beats"][1:]) for f in BETWEEN]
        between = np.array([k for k in between if 0 <= k < len(x) and not near[k]], dtype=int)
        rows.append({"name": name, "style": groove, "x": x, "y": y, "near": near, "found": j["found"], "binary": np.array(j["scores"]), "between": between})
    return rows


def fit(rows):
    rng = np.random.default_rng(SEED)
    xs, ys = [], []
    for r in rows:
        c = context(r["x"])
        pos = np.flatnonzero(r["y"] == 1.0)
        neg = np.flatnonzero(~r["near"])
        neg = np.concatenate([r["between"], rng.choice(neg, min(len(neg), NEGATIVES * len(pos)), replace=False)])
        xs += [c[pos], c[neg]]
        ys += [np.ones(len(pos)), np.zeros(len(neg))]
    m = MLPClassifier((HIDDEN,), alpha=1e-3, batch_size=512, max_iter=25, early_stopping=True, n_iter_no_change=4, random_state=SEED)
    m.fit(np.concatenate(xs), np.concatenate(ys))
    return m


def scores(m, x):
    """beat_net::scores: the net's log-odds, within SCORE_LIMIT."""
    (w1, w2), (b1, b2) = m.coefs_, m.intercepts_
    z = np.maximum(context(x) @ w1 + b1, 0.0) @ w2[:, 0] + b2[0]
    return np.clip(z, -SCORE_LIMIT, SCORE_LIMIT)


def folds(rows):
    distinct = sorted(set(r["style"] for r in rows))
    for k in range(4):
        held = set(distinct[k::4])
        yield [r for r in rows if r["style"] not in held], [r for r in rows if r["style"] in held]


def f32(v):
    return str(np.float32(v))


def write_weights(m, report):
    w1, w2 = m.coefs_
    b1, b2 = m.intercepts_
    assert w1.shape == ((2 * FINE + 1 + 2 * COARSE + 1) * GROUPS, HIDDEN) and w2.shape == (HIDDEN, 1)
    lines = [
        "//! The beat net's weights, written by scripts/beats/train_beat_net.py --write.",
        "//!",
    ] + ["//! TRAINED: " + line for line in report] + [
        "",
        "use super::{HIDDEN, INPUTS};",
        "",
        "/// The hidden layer's weights: input i, unit k at `i * HIDDEN + k`.",
        "pub static HIDDEN_WEIGHTS: [f32; INPUTS * HIDDEN] = [",
    ]
    flat = w1.reshape(-1)
    for i in range(0, len(flat), 8):
        lines.append("    " + " ".join(f32(v) + "," for v in flat[i : i + 8]))
    lines += ["];", "", "/// The hidden layer's biases.", "pub static HIDDEN_BIAS: [f32; HIDDEN] = ["]
    for i in range(0, HIDDEN, 8):
        lines.append("    " + " ".join(f32(v) + "," for v in b1[i : i + 8]))
    lines += ["];", "", "/// The output's weights, one per hidden unit.", "pub static OUTPUT_WEIGHTS: [f32; HIDDEN] = ["]
    for i in range(0, HIDDEN, 8):
        lines.append("    " + " ".join(f32(v) + "," for v in w2[i : i + 8, 0]))
    lines += ["];", "", "/// The output's bias.", "pub static OUTPUT_BIAS: f32 = %s;" % f32(b2[0]), ""]
    os.makedirs(os.path.dirname(WEIGHTS), exist_ok=True)
    tmp = WEIGHTS + ".tmp"
    with open(tmp, "w") as f:
        f.write("\n".join(lines))
    os.replace(tmp, WEIGHTS)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out")
    p.add_argument("--chorus", default=os.path.join(ROOT, "target", "release", "chorus"))
    p.add_argument("--write", action="store_true", help="write src/music/beat_net/weights.rs and rebuild --chorus (target/release/chorus)")
    a = p.parse_args()
    out = os.path.join(a.out, "train")
    songs = train_bars.rendered_songs(out, 14)
    rows = analyzed(a.chorus, out, songs)
    print("%d songs, %d net frames, %d beat frames" % (len(rows), sum(len(r["y"]) for r in rows), sum(int(r["y"].sum()) for r in rows)), flush=True)
    oof = {}
    hits = total = 0
    for k, (train, test) in enumerate(folds(rows)):
        m = fit(train)
        for r in test:
            z = scores(m, r["x"])
            if len(r["found"]) >= 2:
                oof[r["name"]] = cues(z, r["found"])
            beats = np.flatnonzero(r["y"] == 1.0)
            # The beat frames where the net is higher than at the frames
            # half a beat away (the off-beats).
            for b0, b1 in zip(beats, beats[1:]):
                mid = (b0 + b1) // 2
                hits += z[b0] > z[mid]
                total += 1
        print("fold %d: %d songs held out" % (k, len(test)), flush=True)
    with open(os.path.join(a.out, "beat_net_cues.json"), "w") as f:
        json.dump(oof, f)
    report = [
        "%d training songs (train_bars.py's), %d beat frames; with 4 folds of styles left out, the net is higher at the beat" % (len(rows), sum(int(r["y"].sum()) for r in rows)),
        "than half a beat after it at %.3f of beats." % (hits / max(total, 1)),
    ]
    for line in report:
        print(line, flush=True)
    m = fit(rows)
    if a.write:
        write_weights(m, report)
        subprocess.run(["cargo", "build", "--release", "--no-default-features"], cwd=ROOT, check=True)
        worst = 0.0
        for r in analyzed(a.chorus, out, songs[:: max(1, len(songs) // 20)]):
            worst = max(worst, float(np.abs(scores(m, r["x"]) - r["binary"]).max()))
        print("the binary's scores against this script's on %d songs: at most %.2g apart" % (len(songs[:: max(1, len(songs) // 20)]), worst))
        if worst > 1e-3:
            sys.exit("the binary's beat net differs from the one fitted: check beat_net.rs against context() and scores()")


if __name__ == "__main__":
    main()
