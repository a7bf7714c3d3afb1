"""A small Standard MIDI File reader: the tempo map, the time signature,
and each note's onset, for the beat set's exact references (no
dependency beyond the standard library)."""

import struct


def _varlen(data, i):
    value = 0
    while True:
        b = data[i]
        i += 1
        value = (value << 7) | (b & 0x7F)
        if not b & 0x80:
            return value, i


def read(path):
    """(ticks per quarter, [(tick, microseconds per quarter)], [(tick, channel, note)])"""
    data = open(path, "rb").read()
    if data[:4] != b"MThd":
        raise ValueError("%s: not a MIDI file" % path)
    _fmt, ntracks, division = struct.unpack(">HHH", data[8:14])
    if division & 0x8000:
        raise ValueError("%s: SMPTE time division is not handled" % path)
    i = 14
    tempos, notes = [], []
    for _ in range(ntracks):
        if data[i : i + 4] != b"MTrk":
            raise ValueError("%s: track chunk expected at %d" % (path, i))
        (length,) = struct.unpack(">I", data[i + 4 : i + 8])
        j, end = i + 8, i + 8 + length
        tick, status = 0, 0
        while j < end:
            delta, j = _varlen(data, j)
            tick += delta
            b = data[j]
            if b == 0xFF:
                kind = data[j + 1]
                n, k = _varlen(data, j + 2)
                if kind == 0x51:
                    tempos.append((tick, int.from_bytes(data[k : k + 3], "big")))
                j = k + n
                continue
            if b in (0xF0, 0xF7):
                n, k = _varlen(data, j + 1)
                j = k + n
                continue
            if b & 0x80:
                status = b
                j += 1
            kind, channel = status & 0xF0, status & 0x0F
            size = 1 if kind in (0xC0, 0xD0) else 2
            if kind == 0x90 and data[j + 1] > 0:
                notes.append((tick, channel, data[j]))
            j += size
        i = end
    tempos.sort()
    if not tempos or tempos[0][0] > 0:
        tempos.insert(0, (0, 500000))
    return division, tempos, sorted(notes)


def seconds(tick, division, tempos):
    """The time of `tick`, s, through the tempo map."""
    t, last_tick, us = 0.0, 0, tempos[0][1]
    for at, value in tempos:
        if at > tick:
            break
        t += (at - last_tick) * us / division / 1e6
        last_tick, us = at, value
    return t + (tick - last_tick) * us / division / 1e6
