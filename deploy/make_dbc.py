#!/usr/bin/env python3
"""Writes deploy/axlewatch.dbc, the axlewatch CAN FD protocol for other tools (cantools,
CANdb++, SavvyCAN). The Rust encoder/decoder in crates/wire/src/protocol.rs is the reference; the test
suite decodes rendered frames with cantools and this file and compares physical values.

    python3 deploy/make_dbc.py
"""
import pathlib

OUT = pathlib.Path(__file__).with_name("axlewatch.dbc")
SAMPLES = 29
SCALE = 0.02


def sig(name, start, length, signed=False, factor=1, offset=0, lo=0, hi=0, unit=""):
    sign = "-" if signed else "+"
    return f' SG_ {name} : {start}|{length}@1{sign} ({factor:g},{offset:g}) [{lo:g}|{hi:g}] "{unit}" AXLEWATCH\n'


def main():
    msgs = []
    for ch in range(8):
        s = sig("Channel", 0, 3, hi=7) + sig("Flags", 3, 5, hi=31) + sig("Sequence", 8, 16, hi=65535)
        s += sig("TimestampUs", 24, 24, hi=16777215, unit="us")
        for i in range(SAMPLES):
            s += sig(f"Sample{i:02d}", 48 + 16 * i, 16, True, SCALE, 0, -32768 * SCALE, 32767 * SCALE, "m/s^2")
        msgs.append((0x100 + ch, f"AccelBlock{ch}", 64, s))
    for ch in range(8):
        s = sig("Channel", 0, 8, hi=7) + sig("Health", 8, 8, hi=255) + sig("SamplesPerFrame", 16, 8, hi=255)
        s += sig("Sequence", 24, 8, hi=255) + sig("SampleRate", 32, 16, hi=65535, unit="Hz")
        s += sig("Range", 48, 16, hi=65535, unit="m/s^2") + sig("TimestampUs", 64, 32, hi=4294967295, unit="us")
        s += sig("Uptime", 96, 32, hi=4294967295, unit="s")
        msgs.append((0x180 + ch, f"SensorStatus{ch}", 16, s))
    s = sig("Distance", 0, 32, factor=0.001, hi=4294967.295, unit="m") + sig("Speed", 32, 16, factor=0.001, hi=65.535, unit="m/s")
    s += sig("Reverse", 48, 1, hi=1) + sig("Slip", 49, 1, hi=1) + sig("Slide", 50, 1, hi=1)
    s += sig("Sequence", 56, 8, hi=255) + sig("TimestampUs", 64, 32, hi=4294967295, unit="us")
    msgs.append((0x200, "Odometry", 12, s))
    s = sig("Latitude", 0, 32, True, 1e-7, 0, -90, 90, "deg") + sig("Longitude", 32, 32, True, 1e-7, 0, -180, 180, "deg")
    s += sig("UtcMs", 64, 64, hi=18446744073709551615, unit="ms") + sig("Fix", 128, 8, hi=5)
    s += sig("Hdop", 136, 8, factor=0.1, hi=25.5) + sig("Satellites", 144, 8, hi=255) + sig("Sequence", 152, 8, hi=255)
    msgs.append((0x300, "Gnss", 20, s))

    text = 'VERSION "axlewatch 1"\n\nNS_ :\n\tBA_DEF_\n\tBA_\n\tVAL_\n\nBS_:\n\nBU_: AXLEWATCH\n\n'
    for mid, name, length, body in msgs:
        text += f"BO_ {mid} {name}: {length} AXLEWATCH\n{body}\n"
    text += 'CM_ "axlewatch CAN FD protocol: all frames CAN FD with bit-rate switch, 11-bit ids, little-endian. See docs/protocol.md.";\n'
    text += 'BA_DEF_ "BusType" STRING ;\n'
    text += 'BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","StandardCAN_FD","ExtendedCAN_FD";\n'
    text += 'BA_DEF_DEF_ "BusType" "CAN FD";\nBA_DEF_DEF_ "VFrameFormat" "StandardCAN_FD";\nBA_ "BusType" "CAN FD";\n'
    for mid, _, _, _ in msgs:
        text += f'BA_ "VFrameFormat" BO_ {mid} 14;\n'
    OUT.write_text(text)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
