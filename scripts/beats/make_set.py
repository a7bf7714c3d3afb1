#!/usr/bin/env python3
"""The beat set: songs rendered from chord charts through MMA and a General
MIDI soundfont (Debian's mma, fluidsynth and fluid-soundfont-gm), each with
its exact beats and downbeats read off the MIDI file's own tempo map.

Two sets that share no style: `dev`, the songs the tracker may be tuned
on, and `heldout`, the songs it is measured on and never tuned on (other
styles, tempi and meters; drum-free songs, rubato, ramps and jumps).

    scripts/beats/make_set.py OUT_DIR [--set dev|heldout|dev2|heldout2|heldout3|heldout4|heldout5|heldout6|heldout7|heldout8|heldout9|heldout10|all]

writes OUT_DIR/SET/NAME.wav (mono, 22 050 Hz or --rate) and NAME.json:
{"beats": [...], "downbeats": [...], "meter": N, "bpm": notated median,
 "style": ..., "drums": bool, "tempo": "const" | "ramp" | "jump" | "rubato"}.
Deterministic: each song's chords, rubato and MMA's humanizing (its
random timing and loudness of the notes) come from its own seed, so a
render is the same byte for byte. (Until the twenty-ninth session MMA's
draws were not seeded: every set rendered before it is one draw of them,
and rendering it again gives another; docs/results.md, section i.)
"""

import argparse
import json
import os
import random
import re
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import midi  # noqa: E402

SOUNDFONT = "/usr/share/sounds/sf2/FluidR3_GM.sf2"
RATE = 22050

# name, groove, beats per bar, bpm, bars, drums, tempo plan, seed
DEV = [
    ("dev-rock-120", "Rock128", 4, 120, 16, True, "const", 1),
    ("dev-8beat-96", "8Beat", 4, 96, 16, True, "const", 2),
    ("dev-swing-140", "Swing", 4, 140, 20, True, "const", 3),
    ("dev-waltz-150", "Waltz", 3, 150, 20, True, "const", 4),
    ("dev-ballad-72", "Ballad", 4, 72, 12, True, "const", 5),
    ("dev-bossa-132", "BossaNova", 4, 132, 16, True, "ramp", 6),
    ("dev-folk-110", "Folk", 4, 110, 16, False, "const", 7),
    ("dev-jazzwaltz-180", "JazzWaltz", 3, 180, 24, True, "rubato", 8),
    ("dev-blues-84", "Blues", 4, 84, 12, True, "jump", 9),
    ("dev-calypso-160", "Calypso", 4, 160, 16, True, "const", 10),
]

HELDOUT = [
    ("ho-50srock-138", "50sRock", 4, 138, 16, True, "const", 101),
    ("ho-60srock-126", "60sRock", 4, 126, 16, True, "const", 102),
    ("ho-basicrock-100", "BasicRock", 4, 100, 16, True, "const", 103),
    ("ho-softrock-88", "SoftRock", 4, 88, 12, True, "const", 104),
    ("ho-popballad-66", "PopBallad", 4, 66, 10, True, "const", 105),
    ("ho-funk-104", "BVFunk", 4, 104, 16, True, "const", 106),
    ("ho-ska-152", "Ska", 4, 152, 20, True, "const", 107),
    ("ho-samba-176", "Samba", 4, 176, 24, True, "const", 108),
    ("ho-salsa-190", "Salsa", 4, 190, 24, True, "const", 109),
    ("ho-tango-118", "Tango", 4, 118, 16, True, "const", 110),
    ("ho-rhumba-127", "Rhumba", 4, 127, 16, True, "const", 111),
    ("ho-bigband-168", "BigBand", 4, 168, 20, True, "const", 112),
    ("ho-countrywaltz-105", "CountryWaltz", 3, 105, 20, True, "const", 113),
    ("ho-vienesewaltz-174", "VieneseWaltz", 3, 174, 24, True, "const", 114),
    ("ho-fastjazzwaltz-200", "FastJazzWaltz", 3, 200, 24, True, "const", 115),
    ("ho-jazz54-132", "Jazz54", 5, 132, 16, True, "rubato", 116),
    ("ho-hymn-76", "Hymn", 4, 76, 12, False, "const", 117),
    ("ho-pianoballad-64", "PianoBallad", 4, 64, 10, False, "const", 118),
    ("ho-arpeggio-112", "Arpeggio8", 4, 112, 16, False, "const", 119),
    ("ho-frenchwaltz-132", "FrenchWaltz", 3, 132, 20, False, "const", 120),
    ("ho-slowjazz-80", "SlowJazz", 4, 80, 12, True, "rubato", 121),
    ("ho-polka-122", "Polka", 4, 122, 16, True, "ramp", 122),
    ("ho-foxtrot-116", "Foxtrot", 4, 116, 16, True, "ramp", 123),
    ("ho-merengue-148", "Merengue", 4, 148, 20, True, "jump", 124),
    ("ho-countryswing-136", "CountrySwing", 4, 136, 20, True, "jump", 125),
    ("ho-zydeco-144", "Zydeco", 4, 144, 20, True, "rubato", 126),
]

# A second round (issue 17, after the first held-out scoring): `dev2`, new
# styles the tracker is tuned on next, weighted to what the first held-out
# set found hard (fast songs, drum-free ballads, the bars through ramps and
# jumps); `heldout2`, styles in neither dev set nor the first held-out one,
# generated before the tuning and scored once, after it.
DEV2 = [
    ("d2-bebop-208", "Bebop", 4, 208, 24, True, "const", 201),
    ("d2-fastswing-196", "FastSwing", 4, 196, 24, True, "const", 202),
    ("d2-quickstep-200", "QuickStep", 4, 200, 24, True, "const", 203),
    ("d2-fastwaltz-190", "FastWaltz", 3, 190, 24, True, "const", 204),
    ("d2-spiritual-70", "Spiritual", 4, 70, 10, False, "const", 205),
    ("d2-stringballad-62", "StringBallad", 4, 62, 10, False, "const", 206),
    ("d2-guitarballad-68", "GuitarBallad", 4, 68, 10, False, "const", 207),
    ("d2-rockwaltz-120", "RockWaltz", 3, 120, 20, True, "ramp", 208),
    ("d2-bolero-100", "Bolero", 4, 100, 16, True, "jump", 209),
    ("d2-chacha-118", "ChaCha", 4, 118, 16, True, "ramp", 210),
    ("d2-jive-170", "Jive", 4, 170, 24, True, "jump", 211),
    ("d2-latinwaltz-140", "LatinWaltz", 3, 140, 20, True, "rubato", 212),
    ("d2-mellowjazz-92", "MellowJazz", 4, 92, 12, True, "rubato", 213),
    ("d2-twist-150", "Twist", 4, 150, 20, True, "const", 214),
]

HELDOUT2 = [
    ("h2-beguine-128", "Beguine", 4, 128, 16, True, "const", 301),
    ("h2-mambo-186", "Mambo", 4, 186, 24, True, "const", 302),
    ("h2-charleston-210", "Charleston", 4, 210, 24, True, "const", 303),
    ("h2-ragtime-98", "RagTime", 4, 98, 16, True, "const", 304),
    ("h2-dixie-180", "Dixie", 4, 180, 24, True, "const", 305),
    ("h2-bluegrass-164", "BlueGrass", 4, 164, 24, True, "const", 306),
    ("h2-folkrock-116", "FolkRock", 4, 116, 16, True, "const", 307),
    ("h2-jazzrock-134", "JazzRock", 4, 134, 16, True, "const", 308),
    ("h2-showtune-108", "ShowTune", 4, 108, 16, True, "const", 309),
    ("h2-slowblues-66", "SlowBlues", 4, 66, 10, True, "const", 310),
    ("h2-son-102", "Son", 4, 102, 16, True, "const", 311),
    ("h2-trance-138", "Trance", 4, 138, 16, True, "const", 312),
    ("h2-strut-96", "Strut", 4, 96, 16, True, "const", 313),
    ("h2-westernswing-158", "WesternSwing", 4, 158, 20, True, "const", 314),
    ("h2-modernjazzwaltz-156", "ModernJazzWaltz", 3, 156, 24, True, "const", 315),
    ("h2-broadwaywaltz-112", "BroadwayWaltz", 3, 112, 20, True, "const", 316),
    ("h2-lullaby-72", "Lullaby", 4, 72, 10, False, "const", 317),
    ("h2-slowcountry-78", "SlowCountry", 4, 78, 12, False, "const", 318),
    ("h2-arpeggiowaltz-126", "ArpeggioWaltz", 3, 126, 20, False, "const", 319),
    ("h2-easyswing-124", "EasySwing", 4, 124, 16, True, "rubato", 320),
    ("h2-countryblues-88", "CountryBlues", 4, 88, 12, True, "rubato", 321),
    ("h2-softshoe-112", "Softshoe", 4, 112, 16, False, "rubato", 322),
    ("h2-hillcountry-120", "HillCountry", 4, 120, 16, True, "ramp", 323),
    ("h2-rb-94", "R&B", 4, 94, 16, True, "jump", 324),
]

# A third round (issue 17, after the meter's choice between 2, 4 and 8
# tracked beats was set on dev and dev2): styles in no other set, and a
# ninth field, `split`: in about half the bars two chords, a half bar
# each (the sets before change chords on bar lines only). Generated after
# that tuning and scored once.
HELDOUT3 = [
    ("h3-boggiewoggie-150", "BoggieWoggie", 4, 150, 20, True, "const", 401, False),
    ("h3-broadway-120", "Broadway", 4, 120, 16, True, "const", 402, False),
    ("h3-march-112", "March", 4, 112, 16, True, "const", 403, False),
    ("h3-dixiemarch-126", "DixieMarch", 4, 126, 16, True, "const", 404, True),
    ("h3-fastblues-184", "FastBlues", 4, 184, 24, True, "const", 405, False),
    ("h3-folkballad-76", "FolkBallad", 4, 76, 12, False, "const", 406, False),
    ("h3-jazzcombo-140", "JazzCombo", 4, 140, 20, True, "const", 407, True),
    ("h3-jazzguitar-110", "JazzGuitar", 4, 110, 16, True, "rubato", 408, False),
    ("h3-jazzrhumba-120", "JazzRhumba", 4, 120, 16, True, "const", 409, False),
    ("h3-lighttango-124", "LightTango", 4, 124, 16, True, "ramp", 410, False),
    ("h3-modernjazz-150", "ModernJazz", 4, 150, 20, True, "const", 411, True),
    ("h3-nitejazz-96", "NiteJazz", 4, 96, 16, True, "rubato", 412, False),
    ("h3-popspiritual-84", "PopSpiritual", 4, 84, 12, True, "const", 413, True),
    ("h3-rbballad-70", "R&B-Ballad", 4, 70, 10, True, "const", 414, False),
    ("h3-rockballad-74", "RockBallad", 4, 74, 12, False, "const", 415, False),
    ("h3-shuffleboggie-132", "ShuffleBoggie", 4, 132, 16, True, "ramp", 416, False),
    ("h3-slowbolero-90", "SlowBolero", 4, 90, 16, True, "jump", 417, False),
    ("h3-slowbroadway-86", "SlowBroadway", 4, 86, 12, True, "rubato", 418, True),
    ("h3-slowspiritual-66", "SlowSpiritual", 4, 66, 10, False, "const", 419, False),
    ("h3-bubblerock-128", "BubbleRock", 4, 128, 16, True, "jump", 420, True),
    ("h3-dsoul-100", "DSoul", 4, 100, 16, True, "const", 421, False),
    ("h3-evansish-88", "Evansish", 4, 88, 12, False, "const", 422, True),
    ("h3-cubanguitar-116", "CubanGuitar", 4, 116, 16, True, "const", 423, False),
    ("h3-afrocuban-126", "Afro-Cuban", 3, 126, 20, True, "const", 424, False),
]

# A fourth round: heldout3 showed the meter's choice between 2, 4 and 8
# tracked beats gaining two songs and losing two, the losses both to the
# choice of 2; the choice of 8 alone is then scored on `heldout4`, the
# styles left (three in 6, one in 2), generated before that score and
# scored once. Kept only if it rights more downbeats there than without:
# it did not (3 against 4), and neither choice was kept.
HELDOUT4 = [
    ("h4-boneym-128", "BoneyM", 4, 128, 16, True, "const", 501, False),
    ("h4-bwmarch-116", "BWMarch", 4, 116, 16, True, "const", 502, False),
    ("h4-desert-104", "Desert", 4, 104, 16, True, "const", 503, True),
    ("h4-descendingjazz-136", "DescendingJazz", 4, 136, 20, True, "rubato", 504, False),
    ("h4-folkyjazz-92", "FolkyJazzGuitar", 4, 92, 12, True, "const", 505, False),
    ("h4-gypsyjazz-176", "GypsyJazz", 4, 176, 24, True, "const", 506, False),
    ("h4-lfusion-112", "LFusion", 4, 112, 16, True, "ramp", 507, True),
    ("h4-bluefolk-80", "BlueFolk", 4, 80, 12, True, "const", 508, False),
    ("h4-ballad128-64", "Ballad128", 4, 64, 10, True, "const", 509, False),
    ("h4-blues128-72", "Blues128", 4, 72, 10, True, "jump", 510, False),
    ("h4-ballad68-84", "Ballad68", 4, 84, 12, True, "const", 511, False),
    ("h4-68swing-180", "68Swing", 6, 180, 20, True, "const", 512, False),
    ("h4-blues68-150", "Blues68", 6, 150, 16, True, "const", 513, False),
    ("h4-arpeggio68-160", "Arpeggio68", 6, 160, 16, False, "const", 514, False),
    ("h4-68march-120", "68March", 2, 120, 24, True, "const", 515, False),
]

# A fifth round (issue 17, with the learned bar model of train_bars.py,
# which trains on the dev styles only): heldout3's and heldout4's styles
# again, at other tempi (0.85 to 1.15 times) and chords, through a third
# soundfont no tuning or training has heard (MuseScore General). Defined
# before the model was trained; scored once with each of its two versions
# (docs/results.md, section i).
MUSESCORE = "/usr/share/sounds/sf3/MuseScore_General.sf3"


def _heldout5():
    songs = []
    for name, groove, per_bar, bpm, bars, drums, plan, seed, split in HELDOUT3 + HELDOUT4:
        rng = random.Random(seed + 1000)
        tempo = round(bpm * rng.uniform(0.85, 1.15))
        songs.append(("h5-%s-%d" % (name.split("-")[1], tempo), groove, per_bar, tempo, bars, drums, plan, seed + 1000, split))
    return songs


HELDOUT5 = _heldout5()

# A sixth round (issue 17, before a learned cue for the bar's phase): the
# first two held-out sets' 50 styles again, at other tempi and chords,
# through MuseScore General. Defined before that cue was built, to decide
# whether it is kept (it was: 33 downbeats right against 26).


def again(sets, round_, looped=False):
    """Every song of `sets` again as round `round_`: the tempo 0.85 to 1.15
    times, the seed (so the chords) moved by 1000 a round, two chords in
    half the bars of about a third, and, with `looped`, a repeated
    progression ("half": in about half the songs, drawn after the rest so
    that the earlier rounds' draws stay as they were)."""
    songs = []
    for song in sets:
        name, groove, per_bar, bpm, bars, drums, plan, seed = song[:8]
        rng = random.Random(seed + 1000 * (round_ - 4))
        tempo = round(bpm * rng.uniform(0.85, 1.15))
        split = rng.random() < 0.33
        loops = rng.random() < 0.5 if looped == "half" else looped
        songs.append(("h%d-%s-%d" % (round_, name.split("-")[1], tempo), groove, per_bar, tempo, bars, drums, plan, seed + 1000 * (round_ - 4), split, loops))
    return songs


HELDOUT6 = again(HELDOUT + HELDOUT2, 6)

# A seventh round: every set before this one draws each bar's chord anew,
# so no song repeats a progression, as nearly every real song does; a
# repeated progression of 2 or 4 bars makes every second or fourth bar
# line stand out, which the bar model (trained on such charts) took for
# a bar of 8 on the project's own demo music. `heldout7`: all 89 held-out
# styles again, each with a repeated progression (`looped`), at other
# tempi, through FluidR3. Defined before the model was retrained on
# looped charts too.
HELDOUT7 = again(HELDOUT + HELDOUT2 + HELDOUT3 + HELDOUT4, 7, looped=True)

# An eighth round: the bar model's errors on the seven held-out sets (read
# after their final scoring) were mostly a bar of 2 taken for one of 4;
# `heldout8` decides whether a retraining against that is kept: all 89
# held-out styles again, each with a repeated progression, at other tempi
# and chords, through MuseScore General. Defined before the retraining.
HELDOUT8 = again(HELDOUT + HELDOUT2 + HELDOUT3 + HELDOUT4, 8, looped=True)

# A ninth round, fresh because all eight sets before it have steered the
# bar model (their failures were read): all 89 held-out styles again at
# other tempi and chords, a repeated progression in about half the songs,
# through MuseScore General. Defined before the next change to the bar
# model (a bar of 4 told from one of 2, eighths told from quarters), and
# the one its figure is reported on.
HELDOUT9 = again(HELDOUT + HELDOUT2 + HELDOUT3 + HELDOUT4, 9, looped="half")
SOUNDFONT_OF = {"heldout5": MUSESCORE, "heldout6": MUSESCORE, "heldout8": MUSESCORE, "heldout9": MUSESCORE}


# MMA's other libraries: grooves by other authors, many converted from
# keyboards (Casio, Yamaha, Zoom), that no set above uses. Each file's main
# groove in 4/4 or 3/4 whose name the standard library does not define too
# (a name both define would be ambiguous); every fourth of them, in order,
# is held out (`heldout10`: styles from libraries nothing was tuned or
# trained on), the rest may train the bar model (train_bars.py).
LIBRARY_ROOT = "/usr/share/mma/lib"
LIBRARIES = ["casio", "zoom", "pflib", "yamaha", "kara", "alexis"]


def grooves_in(path):
    """The grooves an MMA file defines, in order, and the meters it sets."""
    with open(path, errors="replace") as f:
        text = f.read()
    grooves = [line.split()[1] for line in text.splitlines() if len(line.split()) > 1 and line.split()[0].lower() == "defgroove"]
    times = set(re.findall(r"^\s*time(?:sig)?\s+(\d+)", text, re.I | re.M))
    return grooves, times


def library_grooves():
    """(groove as LIBRARY/FILE:NAME, beats per bar) for every usable groove
    of LIBRARIES, in order; [] where MMA's libraries are not installed."""
    std = set()
    stdlib = os.path.join(LIBRARY_ROOT, "stdlib")
    if not os.path.isdir(stdlib):
        return []
    for name in os.listdir(stdlib):
        if name.endswith(".mma"):
            std.update(g.lower() for g in grooves_in(os.path.join(stdlib, name))[0])
    found = []
    for lib in LIBRARIES:
        d = os.path.join(LIBRARY_ROOT, lib)
        for name in sorted(os.listdir(d)) if os.path.isdir(d) else []:
            if not name.endswith(".mma"):
                continue
            grooves, times = grooves_in(os.path.join(d, name))
            if not grooves or grooves[0].lower() in std or len(times) != 1:
                continue
            per_bar = int(next(iter(times)))
            if per_bar in (3, 4):
                found.append(("%s/%s:%s" % (lib, name[:-4], grooves[0]), per_bar))
    return found


def drums_only(groove):
    """Whether a library groove (LIBRARY/FILE:NAME) plays drums alone (the
    Zoom library's drum machine patterns): such a song keeps its drums."""
    path = os.path.join(LIBRARY_ROOT, groove.split(":")[0] + ".mma")
    with open(path, errors="replace") as f:
        text = f.read().lower()
    return not re.search(r"^\s*begin\s+(chord|bass|walk|arpeggio|plectrum|scale|aria)", text, re.M)


def library_split():
    """The library grooves to train on and those held out (every fourth)."""
    grooves = library_grooves()
    return [g for i, g in enumerate(grooves) if i % 4 != 3], [g for i, g in enumerate(grooves) if i % 4 == 3]


def library_tempo(groove, per_bar, rng):
    """A tempo for a library groove: slow for a ballad, else a common range."""
    name = groove.lower()
    if per_bar == 3:
        return round(rng.uniform(90, 170))
    if "ballad" in name or "slow" in name:
        return round(rng.uniform(60, 88))
    return round(rng.uniform(80, 160))


def song_bars(tempo, per_bar):
    """Bars for about 30 s of music, 10 to 24 of them."""
    return max(10, min(24, round(30 * tempo / 60 / per_bar)))


def library_song(groove, per_bar, seed, round_, looped=None):
    """A song of a library groove as round `round_`, its tempo, length,
    plan, split and drums drawn from `seed`; a repeated progression where
    `looped` says, drawn too where it is None."""
    rng = random.Random(seed)
    tempo = library_tempo(groove, per_bar, rng)
    bars = song_bars(tempo, per_bar)
    plan = rng.choice(["const", "const", "const", "ramp", "jump", "rubato"])
    split = rng.random() < 0.33
    drums = rng.random() > 0.15 or drums_only(groove)
    if looped is None:
        looped = rng.random() < 0.5
    short = groove.split(":")[1].lower().replace("&", "n")
    return ("h%d-%s-%d%s" % (round_, short, tempo, "-looped" if looped else ""), groove, per_bar, tempo, bars, drums, plan, seed, split, looped)


def _heldout10():
    return [library_song(g, per_bar, 6000 + 10 * i + k, 10, k == 1) for i, (g, per_bar) in enumerate(library_split()[1]) for k in range(2)]


# `heldout10`: the held-out library grooves, twice each (the second with a
# repeated progression), at their own tempo plans, through MuseScore
# General. Defined with heldout9, before the bar model trained on the
# other library grooves.
HELDOUT10 = _heldout10()
SOUNDFONT_OF["heldout10"] = MUSESCORE


def library_and_styles(base, round_, half):
    """Each held-out library groove once (seeds from `base`) and every
    other held-out style again as round `round_`, from the first
    (`half` 0) or the second (1)."""
    songs = [library_song(g, per_bar, base + 10 * i, round_) for i, (g, per_bar) in enumerate(library_split()[1])]
    styles = again(HELDOUT + HELDOUT2 + HELDOUT3 + HELDOUT4, round_, looped="half")
    return songs + styles[half::2]


# The sets from heldout11 on: each held-out library groove once more and
# half of the held-out styles again (the first half and the second in turn),
# new tempi and chords (a repeated progression in about half), through
# MuseScore General (`library_and_styles`); heldout23 and heldout25 with
# every song's tempo jumping by +20 % halfway (chart's "jump"). Each was
# defined, and the rule that it decides by written, before anything scored
# it. A set that has decided a change has steered the work, so the next
# change gets a new one. What each was defined for and what it decided
# follow (the figures: docs/results.md, section i; the rounds named there
# are the analysis's, not the sets').

# heldout11: fresh after ten sets that had all steered the work; defined for
# the beats' level chosen by a model (halve or double the tracked beats),
# and decided it.
HELDOUT11 = library_and_styles(7000, 11, 0)
SOUNDFONT_OF["heldout11"] = MUSESCORE

# heldout12: defined for a level chosen by a small network, not built (the
# training's cross-validation did not favour it over the linear score);
# decided the bar kernel (the eighth round).
HELDOUT12 = library_and_styles(8000, 12, 1)
SOUNDFONT_OF["heldout12"] = MUSESCORE

# heldout13: defined for the level chosen by the harmony's periodicity, and
# decided it.
HELDOUT13 = library_and_styles(9000, 13, 0)
SOUNDFONT_OF["heldout13"] = MUSESCORE

# heldout14: defined for the half of the beats a halving keeps, chosen by a
# learned score; decided the move onto the off-beats.
HELDOUT14 = library_and_styles(10000, 14, 1)
SOUNDFONT_OF["heldout14"] = MUSESCORE

# heldout15: defined for the training's stages in the order their inputs
# need (the move's fit last), and decided it.
HELDOUT15 = library_and_styles(11000, 15, 0)
SOUNDFONT_OF["heldout15"] = MUSESCORE

# heldout16: defined before the next change was chosen; decided the level's
# bar likeness.
HELDOUT16 = library_and_styles(12000, 16, 1)
SOUNDFONT_OF["heldout16"] = MUSESCORE

# heldout17: defined for the check of the beat period at two thirds, and
# decided it.
HELDOUT17 = library_and_styles(13000, 17, 0)
SOUNDFONT_OF["heldout17"] = MUSESCORE

# heldout18: defined for the level refitted on the beats that check gives;
# decided the refit (not kept).
HELDOUT18 = library_and_styles(14000, 18, 1)
SOUNDFONT_OF["heldout18"] = MUSESCORE

# heldout19: defined at a session's start, before its change was chosen;
# decided the level's halved beats.
HELDOUT19 = library_and_styles(15000, 19, 0)
SOUNDFONT_OF["heldout19"] = MUSESCORE

# heldout20: defined before the next change was chosen; decided the bass
# between the beats (not kept).
HELDOUT20 = library_and_styles(16000, 20, 1)
SOUNDFONT_OF["heldout20"] = MUSESCORE

# heldout21: defined at a session's start; could not decide the off-beat
# move's mean ratios (the fifteenth round): it moved the same five songs as
# before.
HELDOUT21 = library_and_styles(17000, 21, 0)
SOUNDFONT_OF["heldout21"] = MUSESCORE

# heldout22: defined because heldout21 could not decide; the suite decided
# that round (not kept) before this set was scored, so it stayed fresh, and
# it then left the sixteenth round undecided (one song changed).
HELDOUT22 = library_and_styles(18000, 22, 1)
SOUNDFONT_OF["heldout22"] = MUSESCORE

# heldout23: tempo jumps alone (7 of heldout22's 79 songs were jumps);
# decided the sixteenth round (the local comb's fourth multiple).
HELDOUT23 = [song[:6] + ("jump",) + song[7:] for song in library_and_styles(19000, 23, 0)]
SOUNDFONT_OF["heldout23"] = MUSESCORE

# heldout24: defined at a session's start, before its change was chosen; the
# seventeenth round failed its gate before reaching it, and it left the
# eighteenth undecided (one of its 11 jumps changed).
HELDOUT24 = library_and_styles(20000, 24, 1)
SOUNDFONT_OF["heldout24"] = MUSESCORE

# heldout25: tempo jumps alone, because heldout24 left the eighteenth round
# (two thirds of the local period after a jump) undecided; decided it.
HELDOUT25 = [song[:6] + ("jump",) + song[7:] for song in library_and_styles(21000, 25, 1)]
SOUNDFONT_OF["heldout25"] = MUSESCORE

# heldout26: defined at a session's start, after its change (the level
# reading where the onsets fall inside the beat) was diagnosed on the
# training songs alone and before it was built; the suite then decided that
# round (the nineteenth, not kept) though its figures here rose.
HELDOUT26 = library_and_styles(22000, 26, 0)
SOUNDFONT_OF["heldout26"] = MUSESCORE

# heldout27: defined because the nineteenth round, which heldout26 was
# scored on, failed the suite, and before the next variant (the attacks'
# beat profile with a higher floor) was built; decided it (the twentieth
# round, not kept: two songs moved each way).
HELDOUT27 = library_and_styles(23000, 27, 1)
SOUNDFONT_OF["heldout27"] = MUSESCORE

# heldout28: defined at a session's start, before its change was chosen;
# decided the twenty-first round (the beat chain's tightness, not kept by
# its rule).
HELDOUT28 = library_and_styles(24000, 28, 0)
SOUNDFONT_OF["heldout28"] = MUSESCORE

# heldout29: defined after heldout28 decided the twenty-first round, before
# the next variant was built. That one (the twenty-second round) failed the
# suite before it was scored; heldout29 then decided the twenty-third (the
# tightness again, by a rule that counts the tempo: kept).
HELDOUT29 = library_and_styles(25000, 29, 1)
SOUNDFONT_OF["heldout29"] = MUSESCORE

# heldout30: defined after heldout29 decided the twenty-third round, before
# the next change was chosen; the twenty-fourth failed the suite before it
# was scored, and it decided the twenty-fifth (the level hears what sounds
# halfway through the beat: kept).
HELDOUT30 = library_and_styles(26000, 30, 0)
SOUNDFONT_OF["heldout30"] = MUSESCORE

# heldout31: defined after heldout30 decided the twenty-fifth round, before
# the next change was chosen; the twenty-sixth failed the suite before it
# was scored, and it decided the twenty-seventh (the bar stages refitted,
# then the level: kept).
HELDOUT31 = library_and_styles(27000, 31, 1)
SOUNDFONT_OF["heldout31"] = MUSESCORE

# heldout32: defined after heldout31 decided the twenty-seventh round,
# before the next change was chosen; it decided the twenty-eighth (a
# halving keeps every third beat where the onsets group in threes: kept).
HELDOUT32 = library_and_styles(28000, 32, 0)
SOUNDFONT_OF["heldout32"] = MUSESCORE

# heldout33: defined after heldout32 decided the twenty-eighth round, before
# the next change was chosen.
HELDOUT33 = library_and_styles(29000, 33, 1)
SOUNDFONT_OF["heldout33"] = MUSESCORE

# heldout34: defined at the start of the twenty-ninth session, before a
# change was chosen, because two of heldout33's songs (jazz54, blues128)
# had their tracked meter and tempo printed while the misses were looked
# at; the same half of the styles as heldout33. No change was found worth
# a round, so it and heldout33 measured the tracker as round 28 left it
# (docs/results.md, section i). Rendered once on this machine before
# MMA's draws were seeded (a render from this file now gives another draw
# of them).
HELDOUT34 = library_and_styles(30000, 34, 1)
SOUNDFONT_OF["heldout34"] = MUSESCORE

# heldout35: defined after heldout33 and heldout34 measured the tracker
# as round 28 left it (the twenty-ninth session changed no stage of it),
# before the next change was chosen; the styles' other half (as heldout32).
HELDOUT35 = library_and_styles(31000, 35, 0)
SOUNDFONT_OF["heldout35"] = MUSESCORE

CHORDS = ["C", "Am", "F", "G", "Dm", "Em", "G7", "E7", "A7", "D7", "Bb", "Fmaj7", "Cmaj7", "Am7"]


def chart(groove, per_bar, bpm, bars, drums, plan, seed, split=False, looped=False):
    """The MMA chart and its tempo plan; with `split`, about half the bars
    hold two chords (MMA divides the bar between them); with `looped`, the
    chords are a progression of 2, 4 or 8 chords of one or two bars each,
    repeated, as songs repeat theirs (else each bar's chord is drawn
    anew)."""
    rng = random.Random(seed)
    progression, span = None, 1
    if looped:
        progression = rng.sample(CHORDS, rng.choice([2, 4, 4, 8]))
        span = rng.choice([1, 1, 2])
    # MMA's own random draws (the grooves' RTime, RVolume, RSkip: a played
    # note's timing, loudness, whether it sounds) from the song's seed too:
    # unseeded, MMA (Python's random) takes a new seed each run, and each
    # render of a song differed from the last (the twenty-ninth session found
    # it).
    lines = ["RndSeed %d" % seed, "Tempo %d" % bpm]
    if ":" in groove:
        # A groove of another library: loaded by its file, then named.
        path, groove = groove.split(":")
        lines.append("Use %s" % path)
    lines.append("Groove %s" % groove)
    if not drums:
        lines.append("AllTracks Drum Off")
    for bar in range(1, bars + 1):
        if plan == "ramp" and bar == 3:
            # +10 % over six bars, then back over six.
            lines.append("Tempo %d 6" % round(bpm * 1.1))
        elif plan == "ramp" and bar == 9:
            lines.append("Tempo %d 6" % bpm)
        elif plan == "jump" and bar == bars // 2 + 1:
            lines.append("Tempo %d" % round(bpm * 1.2))
        elif plan == "rubato" and bar > 1:
            lines.append("Tempo %d" % round(bpm * (1 + rng.uniform(-0.05, 0.05))))
        # (The draws in the order of the sets made before `looped`, so
        # that they stay as they were.)
        def first():
            return progression[((bar - 1) // span) % len(progression)] if progression else rng.choice(CHORDS)

        if split and rng.random() < 0.5:
            lines.append("%d %s %s" % (bar, first(), rng.choice(CHORDS)))
        else:
            lines.append("%d %s" % (bar, first()))
    return "\n".join(lines) + "\n"


# Grooves whose MMA beat is not the notated beat: the notated beats per
# bar and the notated beat in MMA's beats. Ballad68 is written in MMA's
# `Time 4` under a 6/8 signature (its author found triplets easier to
# program): its chords and snare strike six evenly spaced eighths over
# MMA's four beats (1, 1.66, 2.33, 3, 3.66, 4.33), its kick and bass the
# two dotted quarters (1 and 3), and nothing plays on MMA's beats 2 and 4.
# Its notated beats are the eighths, six to the bar, as 68Swing and
# Blues68 (written in `Time 6`) have theirs. (Until the twenty-ninth session
# its references were MMA's four beats: docs/results.md, section i.)
NOTATED_BEATS = {g: (6, 2.0 / 3.0) for g in ("ballad68", "ballad68plus", "ballad68sus", "ballad68susplus")}


def notated(groove, per_bar):
    """The notated beats per bar of a song on `groove` charted with
    `per_bar` of MMA's beats to the bar, and the notated beat in MMA's
    beats (NOTATED_BEATS, else MMA's beat)."""
    return NOTATED_BEATS.get(groove.split(":")[-1].lower(), (per_bar, 1.0))


def reference(mid, per_bar, bars, unit=1.0):
    """The notated beats (s), the downbeats and the median tempo of `mid`:
    `per_bar` beats to each of its `bars` bars, each `unit` of MMA's
    beats (MIDI quarter notes) long."""
    division, tempos, notes = midi.read(mid)
    if not notes:
        raise RuntimeError("%s: no notes" % mid)
    beats = [midi.seconds(k * division * unit, division, tempos) for k in range(per_bar * bars)]
    downbeats = beats[::per_bar]
    gaps = sorted(b - a for a, b in zip(beats, beats[1:]))
    return beats, downbeats, 60.0 / gaps[len(gaps) // 2]


class NoMusic(Exception):
    """MMA made nothing of a song's chart."""


def render(song, out_dir, rate=RATE, soundfont=SOUNDFONT):
    name, groove, per_bar, bpm, bars, drums, plan, seed = song[:8]
    split = len(song) > 8 and song[8]
    looped = len(song) > 9 and song[9]
    os.makedirs(out_dir, exist_ok=True)
    wav = os.path.join(out_dir, name + ".wav")
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, name + ".mma")
        mid = os.path.join(tmp, name + ".mid")
        stereo = os.path.join(tmp, name + ".wav")
        with open(src, "w") as f:
            f.write(chart(groove, per_bar, bpm, bars, drums, plan, seed, split, looped))
        made = subprocess.run(["mma", "-f", mid, src], capture_output=True, text=True)
        if made.returncode != 0:
            # A chart MMA plays nothing of (a drum-free song on a groove
            # whose only tracks are drums): the song does not exist.
            raise NoMusic("%s: MMA made no music of %s (%s)" % (name, groove, (made.stdout + made.stderr).strip().splitlines()[-1:]))
        subprocess.run(
            ["fluidsynth", "-ni", "-g", "0.6", "-r", str(rate), "-F", stereo, soundfont, mid],
            check=True,
            capture_output=True,
        )
        subprocess.run(
            ["sox", stereo, "-c", "1", "-b", "16", wav], check=True, capture_output=True
        ) if has("sox") else mono(stereo, wav)
        meter, unit = notated(groove, per_bar)
        beats, downbeats, median_bpm = reference(mid, meter, bars, unit)
    meta = {
        "beats": beats,
        "downbeats": downbeats,
        "meter": meter,
        "bpm": median_bpm,
        "style": groove,
        "drums": drums,
        "tempo": plan,
        "split": bool(split),
        "looped": bool(looped),
        "soundfont": os.path.basename(soundfont),
    }
    with open(os.path.join(out_dir, name + ".json"), "w") as f:
        json.dump(meta, f)


def has(program):
    return any(
        os.access(os.path.join(d, program), os.X_OK) for d in os.environ.get("PATH", "").split(":")
    )


def mono(stereo, out):
    """Down-mixes a 16-bit stereo WAV (fluidsynth's output) to mono."""
    import wave

    with wave.open(stereo, "rb") as w:
        channels, width, rate, frames = w.getnchannels(), w.getsampwidth(), w.getframerate(), w.getnframes()
        data = w.readframes(frames)
    if width != 2:
        raise RuntimeError("%s: %d-byte samples" % (stereo, width))
    import array

    a = array.array("h", data)
    m = array.array("h", ((sum(a[i : i + channels]) // channels) for i in range(0, len(a), channels)))
    with wave.open(out, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(m.tobytes())


# Every set by its name ("dev", "heldout", "dev2", "heldout2", ...), in the
# order they are defined above.
SETS = {name.lower(): songs for name, songs in list(globals().items()) if re.fullmatch(r"(DEV|HELDOUT)\d*", name)}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out")
    p.add_argument("--set", choices=list(SETS) + ["all"], default="all")
    p.add_argument("--rate", type=int, default=RATE, help="sample rate, Hz (default 22050)")
    a = p.parse_args()
    sets = SETS
    for which in (list(sets) if a.set == "all" else [a.set]):
        for song in sets[which]:
            try:
                render(song, os.path.join(a.out, which), a.rate, SOUNDFONT_OF.get(which, SOUNDFONT))
            except NoMusic as e:
                print("skipped", e, flush=True)
                continue
            print("%s/%s" % (which, song[0]), flush=True)


if __name__ == "__main__":
    main()
