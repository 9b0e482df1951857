#!/usr/bin/env python3
"""Stalls running hexapod processes now and then, as a busy host does.

A loaded CI machine or a hypervisor taking the CPU stops a process for tens
of milliseconds at a time. This stops every running process whose binary
lies in BIN_DIR (and whose name contains --only, if given) with SIGSTOP for
about STOP_MS, continues it, waits about PERIOD_MS - STOP_MS, and repeats
(both jittered by +-50 %, from --seed), until no such process is left.
hexapod-trial itself, the judge, is never stopped.

Run it beside a trial through the bus, for example:

    scripts/stall-processes.py target/release 60 300 --only hexapod-sim &
    target/release/hexapod-trial run --scenario flat --gait adaptive \\
        --via-bus --latency-timer-ms 1

Stopping the simulator alone is the harsh case: its servos stop while the
bus master's goals go on, which is what a contact looks like.
"""
import argparse
import os
import random
import signal
import time


def running(bin_dir, only):
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            exe = os.readlink(f"/proc/{entry}/exe")
        except OSError:
            continue
        name = os.path.basename(exe)
        if os.path.dirname(exe) == bin_dir and name != "hexapod-trial" and only in name:
            found.append(int(entry))
    return found


def signal_all(pids, sig):
    for pid in pids:
        try:
            os.kill(pid, sig)
        except OSError:
            pass


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bin_dir")
    parser.add_argument("stop_ms", type=float)
    parser.add_argument("period_ms", type=float)
    parser.add_argument("--only", default="", help="stop only binaries whose name contains this")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--start-after-s", type=float, default=3.0)
    args = parser.parse_args()
    if not 0 < args.stop_ms < args.period_ms:
        parser.error("need 0 < stop_ms < period_ms")
    bin_dir = os.path.realpath(args.bin_dir)
    rng = random.Random(args.seed)
    time.sleep(args.start_after_s)
    seen = False
    while True:
        pids = running(bin_dir, args.only)
        if not pids:
            if seen:
                return
            time.sleep(0.1)
            continue
        seen = True
        time.sleep(rng.uniform(0.5, 1.5) * (args.period_ms - args.stop_ms) / 1000)
        pids = running(bin_dir, args.only)
        try:
            signal_all(pids, signal.SIGSTOP)
            time.sleep(rng.uniform(0.5, 1.5) * args.stop_ms / 1000)
        finally:
            # Never leave a process stopped, even when interrupted here.
            signal_all(pids, signal.SIGCONT)


if __name__ == "__main__":
    main()
