"""Sweeps spread over workers: on a Dask cluster (loopback), and interrupted then resumed.

The reference is the same sweep run serially in this process; a sweep on a two-worker Dask
``LocalCluster``, one split in other chunks, and one interrupted after two chunks and started
again must give the same runs (bit for bit: each run is seeded by its index) and the same summary.
"""

import json

import pytest

from aerowrench.errors import ParameterError, ScenarioError
from aerowrench.experiments.sweep import run_sweep, state_dir

SCENARIO = "sweep_contact_turbulence"  # the shortest sweep scenario (15 s; its contact starts at 8 s)
KW = {"duration": 9.0}  # cut short: one contact onset per run, ~0.4 s a run
N = 4


TIMING = {"wall_time_s", "wall_s_per_sim_s", "realtime_factor"}  # how long a run took: not a result


def _results(runs):
    return [{**r, "metrics": {k: v for k, v in r["metrics"].items() if k not in TIMING}} for r in runs]


def _same(a, b):
    """Equal runs (but for their timing) and summaries (NaN equal to NaN: compared as JSON text)."""
    assert len(a.runs) == len(b.runs) and TIMING <= set(a.runs[0]["metrics"])
    assert json.dumps(_results(a.runs), sort_keys=True) == json.dumps(_results(b.runs), sort_keys=True)
    assert json.dumps(a.summary, sort_keys=True) == json.dumps(b.summary, sort_keys=True)


@pytest.fixture(scope="module")
def reference():
    return run_sweep(SCENARIO, N, None, workers=1, **KW)


def test_reference_sweep_has_contacts_to_compare(reference):
    assert [r["seed"] for r in reference.runs] == [1000, 1001, 1002, 1003]
    assert reference.summary["detectors"]["contact"]["contacts"] == N  # one onset per run


def test_other_chunks_give_the_same_sweep(reference, tmp_path):
    res = run_sweep(SCENARIO, N, tmp_path / "out", workers=2, chunk_size=3, **KW)
    _same(res, reference)
    assert not state_dir(tmp_path / "out").exists(), "the kept chunks go once the output is written"


def test_interrupted_sweep_resumes_from_its_finished_chunks(reference, tmp_path):
    out = tmp_path / "out"
    seen = []

    def stop_after_two(f):
        seen.append(f)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(SCENARIO, N, out, workers=1, chunk_size=1, progress=stop_after_two, **KW)
    assert not out.exists(), "no output folder from an interrupted sweep"
    kept = sorted(p.name for p in state_dir(out).iterdir())
    assert kept == ["runs-0000000-0000000.json", "runs-0000001-0000001.json"]

    fractions = []
    res = run_sweep(SCENARIO, N, out, workers=1, chunk_size=1, progress=fractions.append, **KW)
    assert res.reused_runs == 2 and fractions == [0.5, 0.75, 1.0]
    _same(res, reference)
    assert not state_dir(out).exists()


def _interrupted_after_one_chunk(out):
    """A two-run sweep stopped (as by Ctrl-C) once its first chunk is kept."""
    def stop(f):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(SCENARIO, 2, out, workers=1, chunk_size=1, progress=stop, duration=2.0)
    assert len(list(state_dir(out).iterdir())) == 1


def test_other_options_do_not_reuse_the_kept_chunks(tmp_path):
    out = tmp_path / "out"
    _interrupted_after_one_chunk(out)
    res = run_sweep(SCENARIO, 2, out, workers=1, chunk_size=1, base_seed=7, duration=2.0)
    assert res.reused_runs == 0 and [r["seed"] for r in res.runs] == [7, 8]
    _interrupted_after_one_chunk(out)
    res = run_sweep(SCENARIO, 2, out, workers=1, resume=False, duration=2.0)
    assert res.reused_runs == 0


def test_changed_package_code_does_not_reuse_the_kept_chunks(tmp_path, monkeypatch):
    """A development install whose code or defaults changed between two starts: the version is the
    same, the package's content is not."""
    from aerowrench.experiments import sweep

    out = tmp_path / "out"
    _interrupted_after_one_chunk(out)
    monkeypatch.setattr(sweep, "code_digest", lambda: "0" * 64)
    res = run_sweep(SCENARIO, 2, out, workers=1, chunk_size=1, duration=2.0)
    assert res.reused_runs == 0


def test_code_digest_follows_the_package_files(tmp_path, monkeypatch):
    from pathlib import Path

    from aerowrench.experiments import sweep

    d = sweep.code_digest()
    assert len(d) == 64 and d == sweep.code_digest()
    # the same function over a copy of the package with one default changed gives another digest
    import shutil

    pkg = Path(sweep.__file__).resolve().parents[1]
    copy = tmp_path / "aerowrench"
    shutil.copytree(pkg, copy, ignore=shutil.ignore_patterns("__pycache__"))
    fake = copy / "experiments" / "sweep.py"
    monkeypatch.setattr(sweep, "__file__", str(fake))
    sweep.code_digest.cache_clear()
    try:
        assert sweep.code_digest() == d  # bytecode caches left out: the same content
        (copy / "estimation" / "wind.py").write_text((copy / "estimation" / "wind.py").read_text() + "\n")
        sweep.code_digest.cache_clear()
        assert sweep.code_digest() != d
    finally:
        sweep.code_digest.cache_clear()


def test_scheduler_without_dask_or_unreachable_is_a_clear_error(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if the extra were not installed
    with pytest.raises(ParameterError, match=r"--scheduler: .*'dask' extra.*aerowrench\[dask\]"):
        run_sweep(SCENARIO, 2, None, scheduler="tcp://127.0.0.1:1", **KW)


def test_cli_scheduler_without_dask_is_one_line_exit_2(monkeypatch, tmp_path, capsys):
    import sys

    from aerowrench.cli import main

    monkeypatch.setitem(sys.modules, "distributed", None)
    rc = main(["sweep", SCENARIO, "--runs", "2", "--scheduler", "tcp://127.0.0.1:1",
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err == ("aerowrench: error: --scheduler: running on a Dask cluster needs the "
                               "'dask' extra: pip install 'aerowrench[dask]'")
    assert list(tmp_path.iterdir()) == []


def test_cli_resumes_and_says_so(tmp_path, capsys):
    from aerowrench.cli import main

    out = tmp_path / "o"

    def stop(f):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):  # what Ctrl-C after the first chunk leaves
        run_sweep(SCENARIO, 2, out, workers=1, chunk_size=1, progress=stop, duration=2.0)
    rc = main(["sweep", SCENARIO, "--runs", "2", "--workers", "1", "--chunk-size", "1",
               "--duration", "2", "--out", str(out)])
    assert rc == 0
    assert "resumed: 1 of 2 runs from the finished chunks of an earlier start" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as c:
        yield c


def test_sweep_on_a_dask_cluster_equals_the_local_run(reference, cluster, tmp_path):
    fractions = []
    res = run_sweep(SCENARIO, N, tmp_path / "out", scheduler=cluster.scheduler_address,
                    chunk_size=1, progress=fractions.append, **KW)
    _same(res, reference)
    assert fractions == [0.25, 0.5, 0.75, 1.0]  # one step per finished chunk, in any order
    assert json.loads((tmp_path / "out" / "sweep.json").read_text())["runs"] == N


def test_errors_in_dask_workers_arrive_as_the_projects_errors(cluster):
    with pytest.raises(ScenarioError, match="sim"):  # raised by the worker's SimConfig
        run_sweep(SCENARIO, 2, None, scheduler=cluster.scheduler_address, dt_control=-1.0)


def test_unreachable_scheduler_is_a_clear_error():
    dask = pytest.importorskip("dask")
    pytest.importorskip("distributed")
    with (dask.config.set({"distributed.comm.timeouts.connect": "0.5s"}),
          pytest.raises(ParameterError, match="cannot reach the Dask scheduler at 'tcp://127.0.0.1:1'")):
        run_sweep(SCENARIO, 1, None, scheduler="tcp://127.0.0.1:1", duration=1.0)
