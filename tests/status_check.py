#!/usr/bin/env python3
"""Subscribe to the daemon's status service and print its samples as JSON lines.

    status_check.py SERVICE --ready FILE --max-s S --out FILE
The layout mirrors axlewatch::bus::StatusPayload (type name AxlewatchStatus).
"""
import argparse
import ctypes
import json
import pathlib
import time

import iceoryx2 as iox2

F64 = ["time_s", "chainage_m", "lat", "lon", "speed_mps", "frames_per_s", "windows_per_s"]
U64 = ["frames", "windows", "flagged_windows", "lost_blocks", "decode_errors", "dropped_frames", "alarms",
       "undelivered", "corrupt_blocks", "repaired_samples", "rejected_position"]


class StatusPayload(ctypes.Structure):
    _fields_ = ([(n, ctypes.c_double) for n in F64] + [(n, ctypes.c_uint64) for n in U64]
                + [("healthy", ctypes.c_uint8), ("position_valid", ctypes.c_uint8),
                   ("channels_heard", ctypes.c_uint8), ("channels_silent", ctypes.c_uint8),
                   ("reserved", ctypes.c_uint8 * 4)])

    @staticmethod
    def type_name() -> str:
        return "AxlewatchStatus"


assert ctypes.sizeof(StatusPayload) == 152

ap = argparse.ArgumentParser()
ap.add_argument("service")
ap.add_argument("--ready", type=pathlib.Path, required=True)
ap.add_argument("--out", type=pathlib.Path, required=True)
ap.add_argument("--max-s", type=float, default=60.0)
a = ap.parse_args()
iox2.set_log_level(iox2.LogLevel.Error)
node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
svc = (node.service_builder(iox2.ServiceName.new(a.service)).publish_subscribe(StatusPayload)
       .subscriber_max_buffer_size(4).history_size(1).max_publishers(4).max_subscribers(8).open_or_create())
sub = svc.subscriber_builder().buffer_size(4).create()
a.ready.write_text("ready\n")
t0 = time.monotonic()
with a.out.open("w") as out:
    while time.monotonic() - t0 < a.max_s:
        while (s := sub.receive()) is not None:
            p = s.payload().contents
            out.write(json.dumps({n: getattr(p, n) for n in F64 + U64 + ["healthy", "position_valid", "channels_heard", "channels_silent"]}) + "\n")
            out.flush()
            s.delete()
        time.sleep(0.05)
sub.delete()
