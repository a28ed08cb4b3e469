"""Ctrl-C, SIGTERM and SIGKILL during ``aerowrench run``: no run folder or a complete one.

The signal is sent when the run's temporary folder reaches a write stage (log written, metrics
written, first figure written); whenever it arrives, the output folder must afterwards be absent
or hold the same files as an uninterrupted run, with no temporary left beside it (SIGKILL's
leftovers are removed by the next run into the same folder).
"""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aerowrench.cli import main

SCENARIO = "steady_wind_random"  # the shortest shipped scenario (10 s)


def _stage_reached(parent: Path, name: str, stage: str) -> bool:
    for tmp in parent.glob(f".{name}.tmp-*"):
        try:
            files = [p.name for p in tmp.iterdir() if not p.name.startswith(".")]
        except OSError:
            continue
        if stage == "log" and "log.parquet" in files:
            return True
        if stage == "metrics" and "metrics.json" in files:
            return True
        if stage == "figure" and any(f.endswith(".png") for f in files):
            return True
    return False


def _start(out: Path):
    return subprocess.Popen(
        [sys.executable, "-m", "aerowrench.cli", "run", SCENARIO, "--out", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # as in a terminal


def _signal_at_stages(cases):
    """Start one run per ``(out, signal, stage)`` (side by side) and signal each at its stage."""
    procs = [(_start(out), out, sig, stage) for out, sig, stage in cases]
    sent = [False] * len(procs)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        waiting = False
        for i, (p, out, sig, stage) in enumerate(procs):
            if sent[i] or p.poll() is not None:
                continue
            waiting = True
            if _stage_reached(out.parent, out.name, stage):
                p.send_signal(sig)
                sent[i] = True
        if not waiting:
            break
        time.sleep(0.005)
    return [(p.returncode if p.wait(timeout=120) is not None else None, p.stderr.read(), s)
            for (p, *_), s in zip(procs, sent, strict=True)]


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """Each (signal, stage) on its own run; a SIGKILLed run, then an uninterrupted run there."""
    stages = [(signal.SIGINT, "log"), (signal.SIGTERM, "metrics"), (signal.SIGINT, "figure"),
              (signal.SIGKILL, "figure")]
    parents = [tmp_path_factory.mktemp(f"{sig.name}_{stage}") for sig, stage in stages]
    res = _signal_at_stages([(p / "D", sig, stage) for p, (sig, stage) in zip(parents, stages, strict=True)])
    cases = {(sig.name, stage): (p, *r) for p, (sig, stage), r in zip(parents, stages, res, strict=True)}
    parent, rc, _, _ = cases.pop(("SIGKILL", "figure"))
    left = sorted(p.name for p in parent.iterdir())
    assert main(["run", SCENARIO, "--out", str(parent / "D")]) == 0  # the next run, same folder
    ref = sorted(p.name for p in (parent / "D").iterdir())
    return cases, (rc, left, sorted(p.name for p in parent.iterdir())), ref


@pytest.mark.parametrize("sig, stage", [("SIGINT", "log"), ("SIGTERM", "metrics"), ("SIGINT", "figure")])
def test_signal_leaves_no_folder_or_a_complete_one(interrupted, sig, stage):
    cases, _, ref = interrupted
    parent, rc, err, sent = cases[(sig, stage)]
    out = parent / "D"
    if not sent:  # the run ended before the stage was seen: then it must be complete
        assert rc == 0, err
    else:
        assert rc == {"SIGINT": 130, "SIGTERM": 143}[sig], err
        assert err.strip() == {"SIGINT": "aerowrench: interrupted", "SIGTERM": "aerowrench: terminated"}[sig]
    assert sorted(p.name for p in parent.iterdir()) in ([], ["D"]), "no temporary left"
    if out.exists():
        assert sorted(p.name for p in out.iterdir()) == ref
    else:
        assert sent


def test_sigkill_leftovers_are_removed_by_the_next_run(interrupted):
    _, (rc, left, after), ref = interrupted
    assert rc == -signal.SIGKILL
    assert len(left) == 1 and left[0].startswith(".D.tmp-"), left  # killed: its temporary remains
    assert after == ["D"], "the next run removed it"
    assert {"log.parquet", "metrics.json"} <= set(ref) and any(f.endswith(".png") for f in ref)
