#!/usr/bin/env python3
"""Receive axlewatch alarms over iceoryx2 (PyPI `iceoryx2` 0.10, the crate's version).

    python3 examples/subscriber.py [--service axlewatch/alarms] [--buffer 1024] [--out alarms.jsonl]
                                   [--root-path /run/axlewatch/iceoryx2/]

Woken by the alarm event service (no polling). The payload layout mirrors
`axlewatch::bus::AlarmPayload`; the service settings must be the daemon's
(`[iceoryx2]` in its configuration), or opening fails or alarms are dropped.
"""
import argparse
import ctypes
import json
import math
import pathlib
import sys
import time

import iceoryx2 as iox2

TSS = ["none", "local squats", "rail corrugation", "rail joints", "joint squats", "welding irregularity",
       "fastener defects", "rail corrugation & fastener defects", "local squats & fastener defects",
       "joint squats & fastener defects"]


class AlarmPayload(ctypes.Structure):
    _fields_ = [
        ("time_s", ctypes.c_double),
        ("chainage_m", ctypes.c_double),
        ("lat", ctypes.c_double),
        ("lon", ctypes.c_double),
        ("position_sigma_m", ctypes.c_double),
        ("speed_mps", ctypes.c_double),
        ("route_chainage_m", ctypes.c_double),
        ("probabilities", ctypes.c_float * 10),
        ("confidence", ctypes.c_float),
        ("confirmations", ctypes.c_uint32),
        ("revision", ctypes.c_uint32),
        ("tss", ctypes.c_uint8),
        ("rail", ctypes.c_uint8),
        ("axles_mask", ctypes.c_uint8),
        ("route_rail", ctypes.c_uint8),
        ("id", ctypes.c_uint8 * 96),
        ("model", ctypes.c_uint8 * 48),
    ]

    @staticmethod
    def type_name() -> str:
        return "AxlewatchAlarm"  # the Rust type's #[type_name]


assert ctypes.sizeof(AlarmPayload) == 256, ctypes.sizeof(AlarmPayload)


def text(field) -> str:
    return bytes(field).split(b"\0", 1)[0].decode("utf-8", "replace")


def record(a: AlarmPayload) -> dict:
    return {
        "id": text(a.id), "time_s": a.time_s, "chainage_m": a.chainage_m, "lat": a.lat, "lon": a.lon,
        "position_sigma_m": a.position_sigma_m, "speed_mps": a.speed_mps,
        **({} if math.isnan(a.route_chainage_m) else {"route_chainage_m": a.route_chainage_m}),
        **({} if a.route_rail > 1 else {"route_rail": "left" if a.route_rail == 0 else "right"}),
        "revision": a.revision,
        "rail": "left" if a.rail == 0 else "right",
        "axles": [i + 1 for i in range(8) if a.axles_mask >> i & 1], "tss": a.tss,
        "class": TSS[max(1, min(10, a.tss)) - 1], "confidence": a.confidence,
        "probabilities": list(a.probabilities), "confirmations": a.confirmations, "model": text(a.model),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--service", default="axlewatch/alarms")
    ap.add_argument("--buffer", type=int, default=1024, help="the daemon's iceoryx2.subscriber_buffer")
    ap.add_argument("--root-path", default="", help="the daemon's iceoryx2.root_path (empty: iceoryx2's own)")
    ap.add_argument("--out", type=pathlib.Path, help="append every alarm as a JSON line")
    ap.add_argument("--ready", type=pathlib.Path, help="create this file once subscribed")
    ap.add_argument("--max-s", type=float, default=3600.0, help="stop after this long")
    ap.add_argument("--idle-s", type=float, default=0.0, help="stop this long after the last alarm (0: never)")
    a = ap.parse_args()
    iox2.set_log_level(iox2.LogLevel.Error)
    config = iox2.config.default()
    if a.root_path:
        config.global_cfg.root_path = iox2.Path.new(a.root_path)
    node = iox2.NodeBuilder.new().config(config).create(iox2.ServiceType.Ipc)
    name = iox2.ServiceName.new(a.service)
    # The daemon's settings (axlewatch::bus::alarm_service), identical everywhere.
    svc = (node.service_builder(name).publish_subscribe(AlarmPayload)
           .enable_safe_overflow(False).subscriber_max_buffer_size(a.buffer).history_size(0)
           .max_publishers(4).max_subscribers(8).open_or_create())
    evt = node.service_builder(name).event().open_or_create()
    sub = svc.subscriber_builder().buffer_size(a.buffer).create()
    listener = evt.listener_builder().create()
    out = a.out.open("a") if a.out else None
    if a.ready:
        a.ready.write_text("ready\n")
    t0, last, n = time.monotonic(), None, 0
    try:
        while True:
            while (sample := sub.receive()) is not None:
                r = record(sample.payload().contents)
                sample.delete()
                n, last = n + 1, time.monotonic()
                line = json.dumps(r)
                if out:
                    out.write(line + "\n")
                    out.flush()
                else:
                    print(line, flush=True)
            now = time.monotonic()
            if now - t0 > a.max_s or (a.idle_s > 0 and last is not None and now - last > a.idle_s):
                break
            listener.timed_wait(iox2.Duration.from_millis(200))
    except (KeyboardInterrupt, iox2.NodeWaitFailure):
        pass
    finally:
        sub.delete()
        listener.delete()
    print(f"received {n} alarms", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
