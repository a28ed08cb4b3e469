"""Speed of the live path: observer update per sample, message-to-published-estimate latency, samples/s.

    python benchmarks/bench_live.py [--log FILE.ulg] [--speed 2] [--out results.json]

What is measured (the PX4 sample log replayed as MAVLink; the sender runs in its own process):

- **assembler**: ``MeasurementAssembler.feed`` per decoded message (no sockets);
- **observer update**: ``Observer.step`` per assembled sample, the real observer with the
  configuration ``aerowrench live`` uses without an observer file (noise from the first 2 s), here
  given as an observer file so that the observer is ready at the first sample;
- **latency, in process**: what ``run_live`` reports: from reading the IMU message that completes
  a sample to the return of the publish call of its estimate; measured twice: with the sender
  waiting on its socket for the replies (on loopback the kernel then wakes it inside the publish
  call) and with a sender that does not read them (as when the replies go to another machine);
- **latency, end to end on loopback**: in the sender process, from sending a ``HIGHRES_IMU`` to
  receiving the ``AW_F`` ``DEBUG_VECT`` stamped with its ``time_usec`` (two UDP hops, decoding,
  the observer, publishing);
- **sustained samples/s**: the stream sent as fast as possible (``--burst-rate`` messages/s);
  samples estimated per second between the first and the last one, and what was dropped.

Prints a table and writes JSON to ``--out`` (default: a file in the system's temporary folder).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import select
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_LOG = ROOT.parent / "shared" / "data" / "sample_px4_events.ulg"


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _sender(port: int, log: str, speed: float, max_rate: float | None, listen: bool, q) -> None:
    """Child process: send the stream paced by its timestamps; with ``listen``, wait on the socket
    between sends and time the AW_F replies (else sleep and read nothing, like a vehicle whose
    replies go to another machine)."""
    from aerowrench.io.mavlink import connect, ulog_to_mavlink

    stream = ulog_to_mavlink(log)
    conn = connect(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    sock = conn.port
    sent: dict[int, float] = {}
    e2e: list[float] = []

    def drain():
        while True:
            m = conn.recv_msg()
            if m is None:
                return
            if m.get_type() == "DEBUG_VECT" and m.name == "AW_F":
                t_send = sent.pop(int(m.time_usec), None)
                if t_send is not None:
                    e2e.append(time.perf_counter() - t_send)

    fast = speed == 0
    gap = 0.0 if max_rate is None else 1.0 / max_rate
    t_first = stream.messages[0][0]
    w0 = time.perf_counter()
    next_free = w0
    for t_us, msg in stream.messages:
        due = w0 if fast else w0 + (t_us - t_first) * 1e-6 / speed
        due = max(due, next_free)
        while True:
            now = time.perf_counter()
            if due - now <= 0.0002:
                break
            if not listen:
                time.sleep(due - now)
                continue
            r, _, _ = select.select([sock], [], [], due - now)
            if r:
                drain()
        if msg.get_type() == "HIGHRES_IMU":
            sent[int(msg.time_usec)] = time.perf_counter()
        conn.mav.send(msg)
        next_free = due + gap
    t_end = time.perf_counter() + 2.0
    while listen and time.perf_counter() < t_end:
        r, _, _ = select.select([sock], [], [], 0.05)
        if r:
            drain()
    if not listen:
        time.sleep(2.0)
    conn.close()
    q.put({"e2e": e2e, "sent": len(stream.messages), "imu": stream.counts["HIGHRES_IMU"],
           "send_s": time.perf_counter() - w0 - 2.0})


def _live_session(log: str, vehicle, config, speed: float, max_rate: float | None, listen: bool = True):
    from aerowrench.io.live import run_live
    from aerowrench.io.mavlink import connect

    port = _free_port()
    conn = connect(f"udpin:127.0.0.1:{port}")
    q = mp.get_context("fork").Queue()
    proc = mp.get_context("fork").Process(target=_sender, args=(port, log, speed, max_rate, listen, q),
                                        daemon=True)
    proc.start()
    try:
        summary = run_live(f"udpin:127.0.0.1:{port}", vehicle, config, connection=conn, view=False,
                           idle_timeout=2.5, duration=600.0)
    finally:
        conn.close()
    res = q.get(timeout=30.0)
    proc.join(timeout=10.0)
    return summary, res


def _stats(a) -> dict:
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return {"n": 0, "median": None, "p99": None, "max": None}
    return {"n": int(a.size), "median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default=str(DEFAULT_LOG), help="PX4 ULog to replay")
    ap.add_argument("--speed", type=float, default=2.0,
                    help="replay speed of the latency run (1: real time; default 2)")
    ap.add_argument("--burst-rate", type=float, default=10_000.0,
                    help="messages/s of the throughput run (default 10 000, ~8 000 IMU samples/s)")
    ap.add_argument("--out", default=None, help="JSON results (default: the system's temp folder)")
    args = ap.parse_args(argv)
    log = args.log
    if not Path(log).is_file():
        print(f"no log at {log}", file=sys.stderr)
        return 2

    from aerowrench.io import read_ulog
    from aerowrench.io.live import _sensor_noise, live_observer_config, resolved_config
    from aerowrench.io.mavlink import MeasurementAssembler, _dialect, ulog_to_mavlink
    from aerowrench.io.tabular import MeasurementLog
    from aerowrench.observer import Observer

    _, info = read_ulog(log)
    vehicle = info["vehicle"]
    config = live_observer_config()

    # 1. assembler and observer without sockets
    stream = ulog_to_mavlink(log)
    m = _dialect()
    tx, rx = m.MAVLink(None, 1, 1), m.MAVLink(None)
    decoded = [rx.parse_char(msg.pack(tx)) for _, msg in stream.messages]
    asm = MeasurementAssembler(vehicle.n_rotors)
    feed_t, samples = [], []
    for d in decoded:
        t0 = time.perf_counter()
        s = asm.feed(d)
        feed_t.append(time.perf_counter() - t0)
        if s is not None and s.status.usable:
            samples.append(s)
    warm = [s for s in samples if s.t - samples[0].t < 2.0]
    ms = [s.meas for s in warm]
    wl = MeasurementLog(np.array([x.t for x in ms]), np.array([x.acc_B for x in ms]),
                        np.array([x.gyro_B for x in ms]), np.array([x.omega for x in ms]),
                        np.array([x.p_W for x in ms]), np.array([x.v_W for x in ms]),
                        np.array([x.q_WB for x in ms]))
    t0 = time.perf_counter()
    obs = Observer(config, vehicle, dt=float(np.median(np.diff(wl.t))), sensors=_sensor_noise(wl))
    build_s = time.perf_counter() - t0
    upd = []
    t_prev = None
    for s in samples:
        dt = (samples[1].t - samples[0].t) if t_prev is None else s.t - t_prev
        t0 = time.perf_counter()
        obs.step(s.meas, dt)
        upd.append(time.perf_counter() - t0)
        t_prev = s.t

    # 2. loopback sessions: paced (latency) and burst (throughput), the observer ready at the start
    ready = resolved_config(obs)
    paced, paced_tx = _live_session(log, vehicle, ready, args.speed, None)
    quiet, _ = _live_session(log, vehicle, ready, args.speed, None, listen=False)
    burst, burst_tx = _live_session(log, vehicle, ready, 0.0, args.burst_rate)

    res = {
        "log": str(log), "samples": len(samples), "vehicle": vehicle.name,
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count()},
        "assembler_feed_s": _stats(feed_t),
        "observer_build_s": build_s,
        "observer_update_s": _stats(upd),
        "paced": {"speed": args.speed, "imu_rate_hz": 250.0 * args.speed,
                  "latency_in_process_s": {"median": paced.latency_median_s, "p99": paced.latency_p99_s,
                                           "max": paced.latency_max_s},
                  "latency_end_to_end_s": _stats(paced_tx["e2e"]),
                  "update_s": {"median": paced.update_median_s, "p99": paced.update_p99_s},
                  "estimated": paced.estimated, "dropped": paced.dropped, "lost": paced.mav_loss},
        "paced_sender_not_reading": {
            "speed": args.speed,
            "latency_in_process_s": {"median": quiet.latency_median_s, "p99": quiet.latency_p99_s,
                                     "max": quiet.latency_max_s},
            "update_s": {"median": quiet.update_median_s, "p99": quiet.update_p99_s},
            "estimated": quiet.estimated, "dropped": quiet.dropped},
        "burst": {"messages_per_s_sent": args.burst_rate, "send_s": burst_tx["send_s"],
                  "samples_per_s": burst.samples_per_s, "estimated": burst.estimated,
                  "imu_sent": burst_tx["imu"], "dropped": burst.dropped, "lost": burst.mav_loss,
                  "latency_in_process_s": {"median": burst.latency_median_s, "p99": burst.latency_p99_s}},
    }
    out = Path(args.out) if args.out else Path(tempfile.gettempdir()) / "aerowrench_bench_live.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")

    def us(x):
        return "n/a" if x is None else f"{x * 1e6:8.1f} µs"

    rows = [
        ("assembler, per message", res["assembler_feed_s"]["median"], res["assembler_feed_s"]["p99"]),
        ("observer update, per sample", res["observer_update_s"]["median"], res["observer_update_s"]["p99"]),
        (f"latency in process ({250 * args.speed:.0f} Hz IMU)", paced.latency_median_s, paced.latency_p99_s),
        ("  the same, sender not reading replies", quiet.latency_median_s, quiet.latency_p99_s),
        ("  observer update inside the live loop", paced.update_median_s, paced.update_p99_s),
        (f"latency end to end, loopback ({250 * args.speed:.0f} Hz)",
         res["paced"]["latency_end_to_end_s"]["median"], res["paced"]["latency_end_to_end_s"]["p99"]),
    ]
    print(f"{'quantity':<44} {'median':>12} {'p99':>12}")
    for name, med, p99 in rows:
        print(f"{name:<44} {us(med):>12} {us(p99):>12}")
    print(f"{'sustained samples/s (burst)':<44} {burst.samples_per_s:12.0f}   "
          f"({burst.estimated} of {burst_tx['imu']} IMU samples estimated, {burst.dropped} dropped, "
          f"{burst.mav_loss} lost)")
    print(f"observer build (noise calibration): {build_s:.2f} s; paced run: {paced.estimated} estimated, "
          f"{paced.dropped} dropped, {paced.mav_loss} lost")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
