#!/usr/bin/env python3
"""Decodes a candump log with cantools and deploy/axlewatch.dbc and compares every signal
with the physical values axlewatch's own decoder produced (JSON lines).

    cantools_check.py DBC LOG OURS.jsonl
Exit 0 when all agree (within half an LSB), 1 with the first differences otherwise.
"""
import json
import sys

import cantools


def main():
    dbc, log, ours = sys.argv[1:4]
    db = cantools.database.load_file(dbc)
    frames = []
    with open(log) as f:
        for line in f:
            _, _, frame = line.split()
            fid, data = frame.split("##")
            frames.append((int(fid, 16), bytes.fromhex(data[1:])))
    with open(ours) as f:
        mine = [json.loads(line) for line in f]
    if len(mine) != len(frames):
        print(f"frame count differs: cantools {len(frames)}, axlewatch {len(mine)}")
        return 1
    bad = 0
    checked = 0
    for i, ((fid, data), m) in enumerate(zip(frames, mine)):
        msg = db.get_message_by_frame_id(fid)
        if not msg.is_fd:
            print(f"frame {i}: message {msg.name} is not CAN FD in the DBC")
            return 1
        dec = msg.decode(data, decode_choices=False, scaling=True)
        if m["id"] != fid:
            print(f"frame {i}: id {fid:#x} vs {m['id']:#x}")
            return 1
        for name, value in m["signals"].items():
            sig = msg.get_signal_by_name(name)
            tol = abs(sig.scale) / 2 + 1e-9 * abs(value)
            checked += 1
            if abs(dec[name] - value) > tol:
                bad += 1
                if bad <= 10:
                    print(f"frame {i} {msg.name}.{name}: cantools {dec[name]} vs axlewatch {value}")
        missing = set(dec) - set(m["signals"])
        if missing:
            print(f"frame {i} {msg.name}: signals not compared: {sorted(missing)}")
            return 1
    print(f"{len(frames)} frames, {checked} signal values compared, {bad} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
