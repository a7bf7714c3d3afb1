#!/usr/bin/env bash
# Remakes the decoder's test files in tests/data: one second of a 440 Hz
# sine (ffmpeg's own generator, amplitude 1/8) at 44.1 kHz, mono, in each
# format the studio plays. Needs ffmpeg; the tests only read the results.
set -euo pipefail
cd "$(dirname "$0")/../tests/data"
gen=(-hide_banner -loglevel error -y -f lavfi -i "sine=frequency=440:duration=1:sample_rate=44100")
ffmpeg "${gen[@]}" -c:a pcm_s16le tone.wav
ffmpeg "${gen[@]}" -c:a flac tone.flac
ffmpeg "${gen[@]}" -c:a libvorbis -q:a 3 tone.ogg
ffmpeg "${gen[@]}" -c:a libmp3lame -b:a 64k tone.mp3
ls -l tone.*
