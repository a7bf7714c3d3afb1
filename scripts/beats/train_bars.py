#!/usr/bin/env python3
"""Trains the bar model (src/music/bar_model.rs): the beats' level
(the tracked beats kept, halved or doubled), their place (left, or moved
halfway on where they were tracked on the off-beats), where a song's bars start
(the phase cue) and how many of those beats (2 to 6) they hold.

    scripts/beats/train_bars.py OUT_DIR [--chorus BIN] [--songs-per-style K] [--library-per-style L] [--write] [--only-level | --only-offbeat | --only-bars]

1. Generates the training songs into OUT_DIR/train: the styles of the dev
   sets (`dev`, `dev2` of make_set.py; never a held-out style), each
   K times (default 14), cycling through its variants in MMA's library
   (Sus, Plus, Walk, ...), at its own tempo times 0.75 to 1.3 (with
   --fast-per-style N, N more at 1.4 to 1.8 times, up to 250 BPM), with a random
   tempo plan (steady, ramp, jump, rubato), chords changing on bar lines
   or, in about a third of the songs, twice in half the bars; in half the
   songs a progression of 2, 4 or 8 chords repeats (make_set.chart's
   `looped`: a repeated progression makes every second or fourth bar line
   stand out, which must not pass for a longer bar), through two
   soundfonts (FluidR3 and TimGM6mb; MuseScore General is left for the
   held-out sets; Debian's fluid-soundfont-gm and timgm6mb-soundfont);
   and the grooves of MMA's other libraries (casio, zoom, ...; other
   authors) that make_set.library_split does not hold out, L times each
   (--library-per-style, default 3), the same way at a tempo of their
   kind: 24 dev styles alone did not teach the bar a style they lack
   (a bass on beats 1 and 3 of a bar of 4 passed for a bar of 2).
   Deterministic: every song has its own seed. Songs already there are
   kept.
2. Asks `chorus tempo --bar-features` for each song's tracked beats, the
   phase cue's inputs at every beat and the features of every bar length
   (the same Rust code that analyzes). Each song is labelled with the bar
   length and phase whose downbeats match the notated ones best (songs
   where none reaches F 0.8, i.e. the beats themselves are wrong, are
   left out), each beat with whether a notated downbeat falls on it.
3. Stage 0, the level: each song whose tracked beats (before the level
   is chosen) have a median spacing within 5 % of the notated beat's, of
   half of it (eighths tracked: halve) or of twice it (half notes
   tracked: double) is labelled so; a softmax over the three levels
   (keeping scores 0), and the margin a change must win by, chosen among
   LEVEL_MARGINS by the 4 folds of styles left out. With --write its
   weights go into the source and the binary is rebuilt. Its features
   include how bar-like the beats are kept, halved and doubled, read by
   the bar model as the file holds it; with --only-level this stage alone
   runs (its TRAINED line rewritten), so that the level is fitted reading
   the bar model it will run with. The shipped weights are, from those of
   the twenty-fifth round (this stage alone, the level's 24 features),
   a run of --only-bars and then of --only-level, on the training songs
   as this machine rendered them (docs/results.md, section i, the
   twenty-seventh round; MMA drew its humanizing unseeded until the
   twenty-ninth session, so a render of those songs now differs a little,
   and so would the weights).
   Stage 0b, the off-beats: each song whose beats at that level miss the
   notated ones (F under 0.5) while the points halfway between them hit
   them (F 0.8) is labelled "move", each song whose beats hit them
   "leave"; a softmax over the two (leaving scores 0; the moves repeated
   to weigh as much as the rest), and the margin the move must win by,
   chosen among OFFBEAT_MARGINS by the same folds as the one with the
   most right moves less wrong ones. Its features read how bar-like each
   grid is to the bar model as the file holds it when the stage runs,
   which stages 1 to 2 then refit: the move then runs with bar scores it
   was not fitted to, and a second run gives other weights (the shipped
   ones are one run from the weights before the move; running this stage
   last instead was tried: docs/results.md, section i, the tenth round).
   With --write its weights go into the source and the binary is
   rebuilt. With --only-offbeat this stage alone runs, at the level the
   file holds (its TRAINED line rewritten).
4. Stage 1, the phase cue: a logistic regression of "a bar starts here"
   on the beat's inputs. With --write its weights go into the source and
   the binary is rebuilt (each length's phase, where its features are
   read, follows the cue), and the features are read again.
   Stage 1b, the bar kernel: the phase of a bar of four, from a kernel
   over the beats -2 to +3 around each beat (bar_model.rs's
   KERNEL_OFFSETS; five inputs each), fitted as a softmax over each
   song's four phases on the songs labelled with a bar of four, the
   score of a phase being the mean kernel cue over its beats. With
   --write its weights go into the source. It phases the bars once the
   length is chosen; the length's features are read at the phase cue's
   phase.
5. Stage 2, the length: a softmax over the five lengths (a linear score per
   length, L2-penalized). Both fits are gradient descent in pure Python,
   no dependency. Reports the accuracy with 4 folds of styles left out;
   with --write, writes the weights and rebuilds. With --only-bars
   stages 1 to 2 alone run, at the level and the off-beat move the file
   holds (their TRAINED lines kept).
"""

import argparse
import json
import math
import os
import random
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import make_set  # noqa: E402
from evaluate import f_measure, median_period  # noqa: E402

BAR_LENGTHS = [2, 3, 4, 5, 6]
SOUNDFONTS = ["/usr/share/sounds/sf2/FluidR3_GM.sf2", "/usr/share/sounds/sf2/TimGM6mb.sf2"]
PLANS = ["const", "const", "const", "ramp", "jump", "rubato"]
MODEL = os.path.join(HERE, "..", "..", "src", "music", "bar_model.rs")
L2 = 0.01
# The bar kernel's fit (its length and offsets are bar_model.rs's). The
# phase means differ by little, so the features are scaled by
# KERNEL_SCALE for Adam's steps (the weights written are scaled back) and
# hardly penalized: the style cross-validation of the prototype (L-BFGS)
# rose from 293 to 346 of 352 songs as the penalty fell from 0.01 to
# 1e-5 (here 1e-3 on the scaled features).
KERNEL_SCALE = 10.0
KERNEL_L2 = 1e-3
STEPS = 3000
PHASE_STEPS = 300
# Songs per style at 1.4 to 1.8 times its tempo: 4 was tried and tied
# (docs/results.md, section i), so none by default.
FAST_PER_STYLE = 0
RATE = 0.1
# Songs per groove of MMA's other libraries (make_set.library_split's
# training part: 105 grooves by other authors, where the dev sets have 24).
LIBRARY_PER_STYLE = 3
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
# The beats' level: what a song's tracked beats become (bar_model::Level),
# and the ratio of their spacing to the notated beat's that asks for it.
LEVELS = [("keep", 1.0), ("halve", 0.5), ("double", 2.0)]
# The margins a change of level must win by that the cross-validation
# chooses between (the largest of the best, on a tie).
LEVEL_MARGINS = [0.0, 0.5, 1.0, 1.5, 2.0, 3.0]
# The move onto the off-beats: the margins the cross-validation chooses
# between (the largest of the best, on a tie; a margin is judged by the
# songs it moves rightly less those it moves wrongly), and the penalty of
# its fit (its prototype, scikit-learn with the classes balanced, moved 10
# of 25 songs rightly and none wrongly with styles left out at a weak
# penalty and a high margin).
OFFBEAT_MARGINS = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0]
OFFBEAT_L2 = 1e-3


STYLES_DIR = "/usr/share/mma/lib/stdlib"


def variants(groove):
    """The groove and its variants in MMA's library (Sus, Plus, Walk, ...;
    not the intros, endings and fills), the groove first."""
    for name in sorted(os.listdir(STYLES_DIR)):
        if not name.endswith(".mma"):
            continue
        with open(os.path.join(STYLES_DIR, name), errors="replace") as f:
            defined = [line.split()[1] for line in f if line.strip().lower().startswith("defgroove") and len(line.split()) > 1]
        if any(d.lower() == groove.lower() for d in defined):
            return playable(groove, defined)
    return [groove]


def playable(groove, defined):
    """`groove`, then the other grooves `defined` beside it that are not
    intros, endings or fills."""
    return [groove] + [d for d in defined if d.lower() != groove.lower() and not any(x in d.lower() for x in ("intro", "end", "fill"))]


def training_songs(per_style, fast_per_style=FAST_PER_STYLE, library_per_style=LIBRARY_PER_STYLE):
    """The training songs: (style, make_set song, soundfont). The last
    `fast_per_style` of each style are played at 1.4 to 1.8 times its
    tempo (up to 250 BPM), where the beat is often tracked at half notes:
    without them only the four fast dev styles show a bar of 2."""
    songs = []
    for style_index, (name, groove, per_bar, bpm, _bars, drums, _plan, seed) in enumerate(make_set.DEV + make_set.DEV2):
        kinds = variants(groove)
        for k in range(per_style + fast_per_style):
            variant = kinds[k % len(kinds)]
            rng = random.Random(10_000 + 100 * style_index + k)
            factor = rng.uniform(0.75, 1.3) if k < per_style else rng.uniform(1.4, 1.8)
            tempo = round(min(220 if k < per_style else 250, max(56, bpm * factor)))
            bars = make_set.song_bars(tempo, per_bar)
            plan = rng.choice(PLANS)
            split = rng.random() < 0.33
            soundfont = SOUNDFONTS[k % len(SOUNDFONTS)]
            seed = rng.randrange(1 << 30)
            looped = rng.random() < 0.5
            name = "tr-%s-%d-%d%s" % (variant.lower(), tempo, k, "-looped" if looped else "")
            song = (name, variant, per_bar, tempo, bars, drums, plan, seed, split, looped)
            songs.append((groove, song, soundfont))
    for style_index, (groove, per_bar) in enumerate(make_set.library_split()[0]):
        path, main = groove.split(":")
        kinds = library_variants(path, main)
        for k in range(library_per_style):
            variant = kinds[k % len(kinds)]
            rng = random.Random(20_000 + 100 * style_index + k)
            tempo = make_set.library_tempo(main, per_bar, rng)
            bars = make_set.song_bars(tempo, per_bar)
            plan = rng.choice(PLANS)
            split = rng.random() < 0.33
            soundfont = SOUNDFONTS[(style_index + k) % len(SOUNDFONTS)]
            seed = rng.randrange(1 << 30)
            looped = rng.random() < 0.5
            drums = rng.random() > 0.15 or make_set.drums_only(groove)
            name = "tl-%s-%d-%d%s" % (variant.lower().replace("&", "n"), tempo, k, "-looped" if looped else "")
            song = (name, "%s:%s" % (path, variant), per_bar, tempo, bars, drums, plan, seed, split, looped)
            songs.append((groove, song, soundfont))
    return songs


def library_variants(path, groove):
    """The groove and its variants in its own library file (not the intros,
    endings and fills), the groove first."""
    return playable(groove, make_set.grooves_in(os.path.join(make_set.LIBRARY_ROOT, path + ".mma"))[0])


def label(meta, beats):
    """The bar length whose downbeats at the best constant phase match the
    notated ones best: (that F, the length, the phase)."""
    best = (0.0, None, None)
    for length in BAR_LENGTHS:
        for phase in range(length):
            f = f_measure(meta["downbeats"], beats[phase::length])
            if f > best[0]:
                best = (f, length, phase)
    return best


def downbeat_labels(meta, beats):
    """1 for each tracked beat within the F-measure's window of a notated
    downbeat, else 0."""
    down = meta["downbeats"]
    return [1.0 if any(abs(b - d) <= 0.07 for d in down) else 0.0 for b in beats]


def adam_step(w, g, m, v, step):
    """One step of Adam (its usual moments, the rate decaying as
    1/sqrt(step)) on the weights `w` along the gradient `g`, in place."""
    for i in range(len(w)):
        m[i] = 0.9 * m[i] + 0.1 * g[i]
        v[i] = 0.999 * v[i] + 0.001 * g[i] * g[i]
        mh, vh = m[i] / (1 - 0.9**step), v[i] / (1 - 0.999**step)
        w[i] -= RATE * mh / (math.sqrt(vh) + 1e-8) / math.sqrt(step)


def fit_logistic(rows):
    """rows: [(inputs, 0 or 1)]: weights of a logistic regression with no
    intercept (the cue is compared within a song), L2-penalized, by Adam."""
    n = len(rows[0][0])
    w = [0.0] * n
    m, v = [0.0] * n, [0.0] * n
    for step in range(1, PHASE_STEPS + 1):
        g = [2 * L2 * x for x in w]
        for x, y in rows:
            z = sum(a * b for a, b in zip(w, x))
            p = 1 / (1 + math.exp(-max(-30.0, min(30.0, z))))
            d = (p - y) / len(rows)
            for i, xi in enumerate(x):
                g[i] += d * xi
        adam_step(w, g, m, v, step)
    return w


def bars_led(w, songs):
    """The share of whole bars (at each song's labelled length and phase)
    whose first beat has the highest cue of the bar."""
    led = total = 0
    for s in songs:
        cue = [sum(a * b for a, b in zip(w, x)) for x in s["phase_inputs"]]
        length, start = s["length"], s["phase"]
        for a in range(start, len(cue) - length + 1, length):
            bar = cue[a : a + length]
            led += bar.index(max(bar)) == 0
            total += 1
    return led / max(1, total)


def fit(data, n_features, l2=L2):
    """data: [(candidate feature lists, index of the right one)]: the
    weights of a softmax over each item's candidates (a linear score per
    candidate), L2-penalized by `l2`, by Adam."""
    w = [0.0] * n_features
    # Most features are zero for most lengths (those of one length only):
    # each candidate as its nonzero (index, value) pairs.
    sparse = [([[(i, x) for i, x in enumerate(c) if x != 0.0] for c in cands], right) for cands, right in data]
    # Adam on the mean cross-entropy plus L2.
    m, v = [0.0] * n_features, [0.0] * n_features
    for step in range(1, STEPS + 1):
        g = [2 * l2 * x for x in w]
        for cands, right in sparse:
            s = [sum(w[i] * x for i, x in c) for c in cands]
            top = max(s)
            e = [math.exp(x - top) for x in s]
            z = sum(e)
            for j, c in enumerate(cands):
                d = (e[j] / z - (1.0 if j == right else 0.0)) / len(data)
                for i, x in c:
                    g[i] += d * x
        adam_step(w, g, m, v, step)
    return w


def accuracy(w, data):
    right = 0
    for cands, r in data:
        s = [sum(a * b for a, b in zip(w, c)) for c in cands]
        right += s.index(max(s)) == r
    return right / max(1, len(data))


def read_model():
    with open(MODEL) as f:
        return f.read()


def write_model(text):
    """Replaces src/music/bar_model.rs with `text`, atomically."""
    tmp = MODEL + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, MODEL)


def write_weights(name, w, names, report=None):
    """Rewrites `pub const NAME` (and, with a report, the TRAINED lines)
    in src/music/bar_model.rs, atomically."""
    text = read_model()
    start = text.index("pub const %s:" % name)
    end = text.index("];", start) + 2
    decl = text[start : text.index("= [", start)]
    body = decl + "= [\n" + "".join("    %.6f, // %s\n" % (x, n) for x, n in zip(w, names)) + "];"
    text = text[:start] + body + text[end:]
    if report:
        start = text.index("//! TRAINED:")
        end = text.index("\n\n", start)
        text = text[:start] + "\n".join("//! TRAINED: " + line for line in report) + text[end:]
    write_model(text)


def names_of(const):
    text = open(MODEL).read().split("pub const %s:" % const)[1]
    body = text.split("= [", 1)[1].split("];", 1)[0]
    return [line.strip().strip('",') for line in body.splitlines() if line.strip()]


def build():
    """Formats the written model as `cargo fmt` would and rebuilds the
    headless binary."""
    subprocess.run(["cargo", "fmt", "--", MODEL], cwd=ROOT, check=True)
    subprocess.run(["cargo", "build", "--release", "--no-default-features"], cwd=ROOT, check=True)


def collect(chorus, out, songs):
    """Each song's tracked beats, bar candidates and phase inputs, with
    its labels; songs whose beats allow no bar at F 0.8 are left out."""
    kept = []
    for groove, meta, found in analyzed(chorus, out, songs):
        f, length, phase = label(meta, found["beats"])
        if length is None or f < 0.8:
            continue
        lengths = [c["beats"] for c in found["candidates"]]
        kept.append({
            "style": groove,
            "candidates": [c["features"] for c in found["candidates"]],
            "right": lengths.index(length),
            "length": length,
            "phase": phase,
            "phase_inputs": found["phase_inputs"],
            "is_downbeat": downbeat_labels(meta, found["beats"]),
            "kernel_inputs": found["kernel_inputs"],
        })
    return kept, len(songs) - len(kept)


def level_label(meta, found):
    """The index in LEVELS of the level the tracked beats `found` need to
    be at the notated one, or None (neither: a 3:2 error, a tempo lost)."""
    ratio = median_period(found) / median_period(meta["beats"])
    for i, (_, r) in enumerate(LEVELS):
        if abs(ratio / r - 1) < 0.05:
            return i
    return None


def analyzed(chorus, out, songs):
    """(style, notated beats and bars, `chorus tempo --bar-features`) for
    each song the binary finds beats in."""
    for groove, song, _ in songs:
        wav = os.path.join(out, song[0] + ".wav")
        meta = json.load(open(os.path.join(out, song[0] + ".json")))
        run = subprocess.run([chorus, "tempo", wav, "--bar-features"], capture_output=True, text=True)
        if run.returncode == 0:
            yield groove, meta, json.loads(run.stdout)


def collect_levels(chorus, out, songs):
    """Each song's level features and label (songs whose tracked beats no
    level puts right, or too few to weigh, are left out)."""
    kept = []
    for groove, meta, found in analyzed(chorus, out, songs):
        right = level_label(meta, found["found"])
        if right is None or found["level_features"] is None:
            continue
        kept.append({"style": groove, "features": found["level_features"], "right": right})
    return kept


def choice_candidates(x, blocks):
    """The softmax's candidates for one song: leaving the beats as they
    are scores 0, each change (halving and doubling for the level; the
    move onto the off-beats) has its own weights, a block each."""
    n = len(x)
    return [[0.0] * (blocks * n)] + [[0.0] * (b * n) + list(x) + [0.0] * ((blocks - 1 - b) * n) for b in range(blocks)]


def choose_level(w, x, margin):
    """bar_model::level: keep unless a change scores above `margin`."""
    n = len(x)
    halve = sum(a * b for a, b in zip(w[:n], x))
    double = sum(a * b for a, b in zip(w[n:], x))
    if max(halve, double) <= margin:
        return 0
    return 1 if halve >= double else 2


def standardized_fit(part, blocks=2, l2=L2, balanced=False):
    """The softmax's weights over `part` (each song's change as one of
    `blocks`), fitted on its features as z-scores (the features' scales
    differ tenfold; the last, the bias, is left as it is) and given back
    as weights of the raw features. `balanced`: each change counts as
    much in all as the songs left as they are (its songs repeated)."""
    n = len(part[0]["features"])
    cols = list(zip(*(s["features"] for s in part)))
    mu = [sum(c) / len(c) for c in cols[:-1]]
    sd = [math.sqrt(sum((x - m) ** 2 for x in c) / len(c)) or 1.0 for c, m in zip(cols[:-1], mu)]
    z = lambda x: [(a - m) / d for a, m, d in zip(x, mu, sd)] + [x[-1]]
    repeat = [1] * (blocks + 1)
    if balanced:
        counts = [sum(s["right"] == i for s in part) for i in range(blocks + 1)]
        repeat = [1] + [max(1, round(counts[0] / c)) if c else 1 for c in counts[1:]]
    data = [(choice_candidates(z(s["features"]), blocks), s["right"]) for s in part for _ in range(repeat[s["right"]])]
    w = fit(data, blocks * n, l2)
    raw = []
    for b in range(blocks):
        block = w[b * n : (b + 1) * n]
        scaled = [a / d for a, d in zip(block, sd)]
        raw += scaled + [block[-1] - sum(a * m for a, m in zip(scaled, mu))]
    return raw


def train_level(songs):
    """Weights for halving and doubling, the margin, and the report."""
    n = len(songs[0]["features"])
    right = [0] * len(LEVEL_MARGINS)
    for train, test in folds(songs):
        w = standardized_fit(train)
        fold = [sum(choose_level(w, s["features"], margin) == s["right"] for s in test) for margin in LEVEL_MARGINS]
        right = [a + b for a, b in zip(right, fold)]
        print("level fold: right on %s of %d songs at the margins %s (kept: %d)" % (fold, len(test), LEVEL_MARGINS, sum(s["right"] == 0 for s in test)), flush=True)
    best = max(right)
    margin = max(m for m, r in zip(LEVEL_MARGINS, right) if r == best)
    w = standardized_fit(songs)
    counts = [sum(s["right"] == i for s in songs) for i in range(len(LEVELS))]
    report = "level: %d songs (%s), right on %d with 4 folds of styles left out (kept as tracked: %d), margin %.1f" % (
        len(songs),
        ", ".join("%s %d" % (name, c) for (name, _), c in zip(LEVELS, counts)),
        best,
        counts[0],
        margin,
    )
    return w[:n], w[n:], margin, report


def offbeat_label(meta, found):
    """1 where the beats at their level miss the notated ones (F under
    0.5) and the points halfway between them hit them (F 0.8 or more), 0
    where the beats hit them (F 0.8 or more), else None (the beats are
    wrong some other way)."""
    leveled = found["leveled"]
    on = f_measure(meta["beats"], leveled)
    off = f_measure(meta["beats"], [(a + b) / 2 for a, b in zip(leveled, leveled[1:])])
    if on >= 0.8:
        return 0
    return 1 if on < 0.5 and off >= 0.8 else None


def collect_offbeats(chorus, out, songs):
    """Each song's off-beat features and label, at the level the binary
    chooses (songs labelled None, or too short to weigh, left out)."""
    kept = []
    for groove, meta, found in analyzed(chorus, out, songs):
        right = offbeat_label(meta, found)
        if right is None or found["offbeat_features"] is None:
            continue
        kept.append({"style": groove, "features": found["offbeat_features"], "right": right})
    return kept


def train_offbeat(songs):
    """Weights for the move onto the off-beats, its margin, and the
    report: a balanced softmax (leave or move) with styles left out, the
    margin the one whose moves are most often right."""
    n = len(songs[0]["features"])
    net = [0] * len(OFFBEAT_MARGINS)
    moved = [[0, 0] for _ in OFFBEAT_MARGINS]
    for train, test in folds(songs):
        w = standardized_fit(train, 1, OFFBEAT_L2, balanced=True)
        for k, margin in enumerate(OFFBEAT_MARGINS):
            for s in test:
                if sum(a * b for a, b in zip(w, s["features"])) > margin:
                    moved[k][s["right"] == 0] += 1
            net[k] = moved[k][0] - moved[k][1]
    best = max(net)
    k = max(i for i, v in enumerate(net) if v == best)
    w = standardized_fit(songs, 1, OFFBEAT_L2, balanced=True)
    report = "off-beats: %d songs (%d tracked on the off-beats), %d moved rightly and %d wrongly with 4 folds of styles left out, margin %.1f" % (
        len(songs),
        sum(s["right"] for s in songs),
        moved[k][0],
        moved[k][1],
        OFFBEAT_MARGINS[k],
    )
    for margin, (right, wrong) in zip(OFFBEAT_MARGINS, moved):
        print("off-beat margin %.1f: %d moved rightly, %d wrongly" % (margin, right, wrong), flush=True)
    return w[:n], OFFBEAT_MARGINS[k], report


def write_report_line(line):
    """Rewrites the one TRAINED line in src/music/bar_model.rs that starts
    as `line` does (up to its colon), atomically."""
    text = read_model()
    head = "//! TRAINED: " + line.split(":", 1)[0] + ":"
    start = text.index(head)
    end = text.index("\n", start)
    text = text[:start] + "//! TRAINED: " + line + text[end:]
    write_model(text)


def trained_line(head):
    """The TRAINED line of src/music/bar_model.rs that starts with `head`,
    without its prefix and its closing punctuation."""
    for line in read_model().splitlines():
        if line.startswith("//! TRAINED: " + head):
            return line[len("//! TRAINED: ") :].rstrip(";.")
    raise SystemExit("no TRAINED line starts with %r in %s" % (head, MODEL))


def write_margin(margin, const="LEVEL_MARGIN"):
    """Rewrites `pub const CONST: f64` in src/music/bar_model.rs, atomically."""
    text = read_model()
    start = text.index("pub const %s: f64 = " % const)
    end = text.index(";", start)
    text = text[:start] + "pub const %s: f64 = %.1f" % (const, margin) + text[end:]
    write_model(text)


def folds(songs):
    distinct = sorted(set(s["style"] for s in songs))
    for k in range(4):
        held = set(distinct[k::4])
        yield [s for s in songs if s["style"] not in held], [s for s in songs if s["style"] in held]


def train_phase(songs):
    rows = lambda part: [(x, y) for s in part for x, y in zip(s["phase_inputs"], s["is_downbeat"])]
    base = [0.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]
    cv = []
    for train, test in folds(songs):
        w = fit_logistic(rows(train))
        cv.append((bars_led(w, test), bars_led(base, test)))
        print("phase fold: bars led by their first beat %.3f (the hand-set cue %.3f)" % cv[-1], flush=True)
    w = fit_logistic(rows(songs))
    report = "phase cue: the bar's first beat leads %.3f of bars with styles left out (the hand-set cue %.3f)" % (
        sum(a for a, _ in cv) / len(cv),
        sum(b for _, b in cv) / len(cv),
    )
    return w, report


def kernel_rows(inputs):
    """Each beat's window for the bar kernel: the inputs at every offset
    of KERNEL_OFFSETS in turn, zeros past either end (as
    tempo::BeatCues::cue_for reads them)."""
    n = len(inputs)
    width = len(inputs[0]) if inputs else 0
    return [[x for o in KERNEL_OFFSETS for x in (inputs[i + o] if 0 <= i + o < n else [0.0] * width)] for i in range(n)]


def phase_means(rows, length, scale=1.0):
    """The mean of `rows` over the beats of each phase of a bar of
    `length`, times `scale`."""
    out = []
    for p in range(length):
        part = rows[p::length]
        out.append([scale * sum(col) / max(1, len(part)) for col in zip(*part)])
    return out


def train_kernel(songs):
    """The bar kernel (bar_model::KERNEL_WEIGHTS): a softmax over the
    phases of each song labelled with a bar of KERNEL_LENGTH, the score of
    a phase being the mean kernel cue over its beats. Reports how often
    the right phase wins with 4 folds of styles left out, beside the
    per-beat cue as shipped (trained on every song, which favours it)."""
    songs = [s for s in songs if s["length"] == KERNEL_LENGTH]
    data = lambda part: [(phase_means(kernel_rows(s["kernel_inputs"]), KERNEL_LENGTH, KERNEL_SCALE), s["phase"]) for s in part]
    n_features = len(KERNEL_OFFSETS) * len(songs[0]["kernel_inputs"][0])
    right = 0
    for train, test in folds(songs):
        w = fit(data(train), n_features, KERNEL_L2)
        right += accuracy(w, data(test)) * len(test)
    shipped = current_weights("PHASE_WEIGHTS")
    per_beat = 0
    for s in songs:
        means = [m[0] for m in phase_means([[sum(a * b for a, b in zip(shipped, x))] for x in s["phase_inputs"]], KERNEL_LENGTH)]
        per_beat += means.index(max(means)) == s["phase"]
    w = [KERNEL_SCALE * x for x in fit(data(songs), n_features, KERNEL_L2)]
    report = "bar kernel: the phase of a bar of %d right on %.3f of %d songs with styles left out (the per-beat cue %.3f)" % (
        KERNEL_LENGTH,
        right / len(songs),
        len(songs),
        per_beat / len(songs),
    )
    return w, report


def model_constant(const):
    """The value of a one-line `pub const CONST: ... = VALUE;` of
    bar_model.rs, as Python reads it (a number or a list of numbers)."""
    line = open(MODEL).read().split("pub const %s:" % const)[1].split(";\n", 1)[0]
    return json.loads(line.rsplit("=", 1)[1].strip())


KERNEL_LENGTH = model_constant("KERNEL_LENGTH")
KERNEL_OFFSETS = model_constant("KERNEL_OFFSETS")


def kernel_names():
    """The name of each kernel weight, as bar_model.rs comments it."""
    return ["%s: %s" % ("beat %+d" % o if o else "beat", n) for o in KERNEL_OFFSETS for n in names_of("KERNEL_INPUT_NAMES")]


def current_weights(const):
    """The weights of `pub const CONST` as src/music/bar_model.rs has them."""
    text = open(MODEL).read().split("pub const %s:" % const)[1]
    body = text.split("= [", 1)[1].split("];", 1)[0]
    return [float(line.split(",")[0]) for line in body.splitlines() if line.strip()]


def train_lengths(songs):
    data = lambda part: [(s["candidates"], s["right"]) for s in part]
    n_features = len(songs[0]["candidates"][0])
    right = total = 0
    for train, test in folds(songs):
        w = fit(data(train), n_features)
        acc = accuracy(w, data(test))
        print("length fold: right on %.3f of %d songs" % (acc, len(test)), flush=True)
        right += acc * len(test)
        total += len(test)
    w = fit(data(songs), n_features)
    return w, right / total, accuracy(w, data(songs))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out")
    p.add_argument("--chorus", default=os.path.join(ROOT, "target", "release", "chorus"))
    p.add_argument("--songs-per-style", type=int, default=14)
    p.add_argument("--fast-per-style", type=int, default=FAST_PER_STYLE, help="more per style at 1.4-1.8 times its tempo (default 0; 4 was tried)")
    p.add_argument("--library-per-style", type=int, default=LIBRARY_PER_STYLE, help="songs per groove of MMA's other libraries (default %d; 0: the dev styles alone)" % LIBRARY_PER_STYLE)
    p.add_argument(
        "--write",
        action="store_true",
        help="write the weights into src/music/bar_model.rs, rebuilding --chorus (target/release/chorus) after each stage",
    )
    p.add_argument("--only-level", action="store_true", help="run stage 0 (the level) alone, reading the bar model the file holds")
    p.add_argument("--only-offbeat", action="store_true", help="run stage 0b (the off-beats) alone, at the level the file holds")
    p.add_argument(
        "--only-bars",
        action="store_true",
        help="run stages 1, 1b and 2 (the phase cue, the bar kernel, the length) alone, at the level and the off-beat move the file holds",
    )
    a = p.parse_args()
    if sum((a.only_level, a.only_offbeat, a.only_bars)) > 1:
        p.error("--only-level, --only-offbeat and --only-bars run one stage each: give one")
    out = os.path.join(a.out, "train")
    songs = training_songs(a.songs_per_style, a.fast_per_style, a.library_per_style)
    for groove, song, soundfont in songs:
        if not os.path.exists(os.path.join(out, song[0] + ".json")):
            try:
                make_set.render(song, out, soundfont=soundfont)
            except make_set.NoMusic as e:
                print("skipped", e, flush=True)
                continue
            print("rendered", song[0], flush=True)
    songs = [s for s in songs if os.path.exists(os.path.join(out, s[1][0] + ".json"))]
    # Stage 0: the beats' level (the bars are read from the beats it gives).
    if a.only_offbeat:
        offbeat_w, offbeat_margin, offbeat_report = train_offbeat(collect_offbeats(a.chorus, out, songs))
        print(offbeat_report, flush=True)
        for x, n in zip(offbeat_w, names_of("OFFBEAT_FEATURE_NAMES")):
            print("  %+.4f  %s (off-beats)" % (x, n))
        if a.write:
            write_weights("OFFBEAT_WEIGHTS", offbeat_w, names_of("OFFBEAT_FEATURE_NAMES"))
            write_margin(offbeat_margin, "OFFBEAT_MARGIN")
            write_report_line(offbeat_report + ".")
            build()
        return
    if a.only_bars:
        # The level's and the off-beats' lines stay as the file has them.
        level_report, offbeat_report = (trained_line("level:"), trained_line("off-beats:"))
        halve_w, double_w, offbeat_w = [], [], []
    else:
        halve_w, double_w, margin, level_report = train_level(collect_levels(a.chorus, out, songs))
        print(level_report, flush=True)
        if a.write:
            write_weights("HALVE_WEIGHTS", halve_w, names_of("LEVEL_FEATURE_NAMES"))
            write_weights("DOUBLE_WEIGHTS", double_w, names_of("LEVEL_FEATURE_NAMES"))
            write_margin(margin)
            build()
        if a.only_level:
            if a.write:
                write_report_line(level_report + ";")
            return
        # Stage 0b: the beats moved onto the off-beats (read at the level
        # stage 0 gives, and by the bar model as it stands: how bar-like
        # each grid is).
        offbeat_w, offbeat_margin, offbeat_report = train_offbeat(collect_offbeats(a.chorus, out, songs))
        print(offbeat_report, flush=True)
        if a.write:
            write_weights("OFFBEAT_WEIGHTS", offbeat_w, names_of("OFFBEAT_FEATURE_NAMES"))
            write_margin(offbeat_margin, "OFFBEAT_MARGIN")
            build()
    # Stage 1: the phase cue (it picks each length's phase, which the
    # length's features are read at).
    data, skipped = collect(a.chorus, out, songs)
    phase_w, phase_report = train_phase(data)
    print(phase_report)
    if a.write:
        write_weights("PHASE_WEIGHTS", phase_w, names_of("PHASE_INPUT_NAMES"))
    # Stage 1b: the bar kernel, the phase of a bar of four (its inputs do
    # not depend on the phase cue).
    kernel_w, kernel_report = train_kernel(data)
    print(kernel_report)
    if a.write:
        write_weights("KERNEL_WEIGHTS", kernel_w, kernel_names())
        build()
        data, skipped = collect(a.chorus, out, songs)
    # Stage 2: the bar's length.
    w, cv, fitted = train_lengths(data)
    counts = {}
    for s in data:
        counts[s["length"]] = counts.get(s["length"], 0) + 1
    report = [
        "%d training songs (%d styles of dev, dev2 and the library grooves, %d left out: no bar length reaches F 0.8)," % (len(data), len(set(s["style"] for s in data)), skipped),
        "labels %s;" % ", ".join("%d beats: %d" % kv for kv in sorted(counts.items())),
        "bar length right on %.3f after fitting, %.3f with 4 folds of styles left out;" % (fitted, cv),
        phase_report + ";",
        kernel_report + ";",
        level_report + ";",
        offbeat_report + ".",
    ]
    for line in report:
        print(line)
    for x, n in zip(w, names_of("FEATURE_NAMES")):
        print("  %+.4f  %s" % (x, n))
    for x, n in zip(phase_w, names_of("PHASE_INPUT_NAMES")):
        print("  %+.4f  %s (phase)" % (x, n))
    for x, n in zip(kernel_w, kernel_names()):
        print("  %+.4f  %s (bar kernel)" % (x, n))
    for name, ws in (("halve", halve_w), ("double", double_w)):
        for x, n in zip(ws, names_of("LEVEL_FEATURE_NAMES")):
            print("  %+.4f  %s (%s)" % (x, n, name))
    for x, n in zip(offbeat_w, names_of("OFFBEAT_FEATURE_NAMES")):
        print("  %+.4f  %s (off-beats)" % (x, n))
    if a.write:
        write_weights("WEIGHTS", w, names_of("FEATURE_NAMES"), report)
        build()
        print("wrote", os.path.normpath(MODEL))


if __name__ == "__main__":
    main()
