"""One error path: every bad argument, name or output is one line ``aerowrench: error: ...``, status 2.

Errors pickle intact (they cross process boundaries), names get a 'did you mean', outputs are
written whole with the mode a plain ``open`` gives, and temporaries of killed runs are cleaned.
"""

import errno
import os
import pickle
import subprocess
import sys

import pandas as pd
import pytest

from aerowrench.atomic import (
    MANIFEST,
    atomic_dir,
    atomic_path,
    check_output_dir,
    clean_stale,
    file_mode,
    write_frame,
    write_json,
)
from aerowrench.cli import error_message, main
from aerowrench.errors import (
    AerowrenchError,
    LogError,
    OutputError,
    ParameterError,
    ScenarioError,
    did_you_mean,
)

SCENARIO = "steady_wind_random"  # the shortest shipped scenario (10 s)
LOG = "/work/shared/data/sample_px4_events.ulg"


def _one_error_line(capsys, *needles):
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("aerowrench: error: "), err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert "Traceback" not in err
    return lines[0]


def _all_error_classes():
    seen, todo = [], [AerowrenchError]
    while todo:
        c = todo.pop()
        seen.append(c)
        todo.extend(c.__subclasses__())
    return seen


ARGS = {ParameterError: ("VehicleParams.mass", "must be > 0, got -1"),
        OutputError: ("/x/metrics.json", "cannot write: No space left on device", errno.ENOSPC)}


@pytest.mark.parametrize("cls", _all_error_classes(), ids=lambda c: c.__name__)
def test_every_error_class_pickles_intact(cls):
    try:
        e = cls(*ARGS.get(cls, ("scenario.toml: sim.duration: must be > 0",)))
    except TypeError:
        pytest.skip(f"{cls.__name__} needs other constructor arguments")
    e.extra = "kept"
    back = pickle.loads(pickle.dumps(e))
    assert type(back) is cls and str(back) == str(e) and back.args == e.args
    assert back.extra == "kept"
    if cls is ParameterError:
        assert (back.field, back.reason) == ARGS[cls]
    if cls is OutputError:
        assert back.errno == errno.ENOSPC and back.path == "/x/metrics.json"


def _raise(cls):
    raise cls(*ARGS.get(cls, ("bad",)))


def test_errors_from_a_worker_process_arrive_intact():
    """As in ``sweep`` and ``wind-table``: not a BrokenProcessPool in the parent."""
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1) as ex:
        for cls in (ParameterError, ScenarioError, LogError, OutputError):
            with pytest.raises(cls) as ei:
                ex.submit(_raise, cls).result()
            assert str(ei.value) == str(cls(*ARGS.get(cls, ("bad",))))


def test_did_you_mean():
    assert did_you_mean("hybird", ("momentum", "acceleration", "hybrid")) == "; did you mean 'hybrid'?"
    assert did_you_mean("zzz", ("momentum", "hybrid")) == ""


# ---------------------------------------------------------------- CLI arguments


@pytest.mark.parametrize("argv, needle", [
    (["run", SCENARIO, "--seed", "-1"], "--seed"),
    (["run", SCENARIO, "--seed", "1.5"], "--seed"),
    (["reproduce", "--seed", "-1"], "--seed"),
    (["sweep", SCENARIO, "--runs", "0"], "--runs"),
    (["sweep", SCENARIO, "--runs", "-3"], "--runs"),
    (["sweep", SCENARIO, "--workers", "-1"], "--workers"),
    (["sweep", SCENARIO, "--workers", "0"], "--workers"),
    (["sweep", SCENARIO, "--window", "nan"], "--window"),
    (["sweep", SCENARIO, "--window", "0"], "--window"),
    (["sweep", SCENARIO, "--base-seed", "-5"], "--base-seed"),
    (["wind-table", "--speeds", "inf"], "--speeds"),
    (["wind-table", "--duration", "-1"], "--duration"),
    (["wind-table", "--directions", "0"], "--directions"),
    (["wind-table", "--workers", "-2"], "--workers"),
    (["estimate", LOG, "--k-f", "inf"], "--k-f"),
    (["estimate", LOG, "--k-m", "0"], "--k-m"),
    (["estimate", LOG, "--min-force", "nan"], "--min-force"),
    (["estimate", LOG, "--false-alarms-per-hour", "-1"], "--false-alarms-per-hour"),
    (["identify", LOG, "--mass", "-inf"], "--mass"),
    (["wind-tunnel", "--verticals", "nan"], "--verticals"),
    (["wind-tunnel", "--seed", "-1"], "--seed"),
    (["fit-aero", "x.parquet", "--holdout", "1.5"], "--holdout"),
    (["live", "--mavlink", "udpin:0.0.0.0:1", "--duration", "nan"], "--duration"),
    (["replay", LOG, "--mavlink", "udpout:127.0.0.1:1", "--speed", "-1"], "--speed"),
    (["run"], "scenario"),
    ([], "command"),
])
def test_bad_argument_is_one_line_status_2(capsys, argv, needle):
    assert main(argv) == 2
    _one_error_line(capsys, needle)


@pytest.mark.parametrize("argv, needles", [
    (["rnu", SCENARIO], ("'rnu'", "did you mean 'run'")),
    (["run", SCENARIO, "--estimator", "hybird"], ("hybird", "did you mean 'hybrid'")),
    (["run", "steady_wnd_random"], ("steady_wnd_random", "did you mean 'steady_wind_random'")),
    (["wind-table", "--vehicle", "sed"], ("'sed'", "did you mean 'seed'")),
    (["estimate", LOG, "--vehicle", "smal"], ("'smal'", "did you mean 'small'")),
])
def test_unknown_names_say_did_you_mean(capsys, argv, needles):
    assert main(argv) == 2
    _one_error_line(capsys, *needles)


def test_wind_table_unknown_vehicle_is_a_message_not_a_broken_pool(capsys):
    assert main(["wind-table", "--vehicle", "nosuch", "--workers", "2"]) == 2
    line = _one_error_line(capsys, "'nosuch'", "unknown preset")
    assert "BrokenProcessPool" not in line


def test_help_texts_exit_0(capsys):
    assert main(["sweep", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--runs" in out and "integer >= 0" in out


# ---------------------------------------------------------------- outputs


def test_out_existing_file_dev_null_and_long_name_refused_before_running(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("keep")
    assert main(["run", SCENARIO, "--out", str(f)]) == 2
    _one_error_line(capsys, str(f), "not a folder")
    assert f.read_text() == "keep"
    assert main(["run", SCENARIO, "--out", "/dev/null"]) == 2
    _one_error_line(capsys, "/dev/null", "not a folder")
    long = tmp_path / ("n" * 300)
    assert main(["run", SCENARIO, "--out", str(long)]) == 2
    _one_error_line(capsys, "longer than 255 bytes")
    assert main(["wind-table", "--out", "/dev/null"]) == 2
    _one_error_line(capsys, "/dev/null", "not a regular file")
    assert main(["sweep", SCENARIO, "--out", str(f)]) == 2
    _one_error_line(capsys, str(f))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


@pytest.mark.parametrize("name", ["src.py", "thesis.txt", "results.csv", "notes.md"])
def test_foreign_folder_is_not_replaced(tmp_path, capsys, name):
    """A folder with a file the tool did not write is never replaced, whatever the file's suffix
    (an output-looking ``.csv`` or ``.txt`` of the user's included)."""
    (tmp_path / name).write_text("x = 1\n")
    assert main(["run", SCENARIO, "--out", str(tmp_path)]) == 2
    _one_error_line(capsys, "not an earlier aerowrench output folder")
    assert (tmp_path / name).read_text() == "x = 1\n"


def test_user_file_added_to_an_output_folder_is_kept(tmp_path, capsys):
    """An earlier output folder to which the user added a file of their own is not replaced either."""
    out = tmp_path / "r"
    with atomic_dir(out) as tmp:
        write_json(tmp / "metrics.json", {"run": 1})
    (out / "my-notes.txt").write_text("keep me\n")
    with pytest.raises(OutputError, match="not an earlier aerowrench output folder"):
        check_output_dir(out)
    assert (out / "my-notes.txt").read_text() == "keep me\n"


def test_identify_out_existing_folder(tmp_path, capsys):
    assert main(["identify", LOG, "--out", str(tmp_path)]) == 2
    _one_error_line(capsys, str(tmp_path), "is a folder")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder(tmp_path, capsys):  # pragma: no cover - CI runs unprivileged
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main(["run", SCENARIO, "--out", str(ro / "r")]) == 2
        _one_error_line(capsys, str(ro / "r"), "cannot write")
    finally:
        ro.chmod(0o755)


def test_read_only_file_system(tmp_path, monkeypatch, capsys):
    """A read-only disk (EROFS): the folder cannot be created; one line, nothing left."""
    import tempfile

    def erofs(*a, **k):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkdtemp", erofs)
    with pytest.raises(OutputError, match="Read-only file system") as ei:
        with atomic_dir(tmp_path / "a" / "b"):
            pass
    assert ei.value.errno == errno.EROFS
    assert error_message(ei.value).startswith(str(tmp_path / "a" / "b"))
    assert not (tmp_path / "a").exists(), "the parents it made are removed again"


def test_full_disk_during_a_run_leaves_nothing(tmp_path, monkeypatch, capsys):
    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pd.DataFrame, "to_parquet", full)
    out = tmp_path / "r"
    assert main(["run", SCENARIO, "--out", str(out), "--no-figures"]) == 2
    _one_error_line(capsys, str(out / "log.parquet"), "No space left on device")
    assert list(tmp_path.iterdir()) == [], "no folder, no temporary"


def test_full_disk_on_a_file(tmp_path):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    p = tmp_path / "m.json"
    p.write_text("{}\n")
    with pytest.raises(OutputError) as ei:
        with atomic_path(p) as tmp:
            full(tmp)
    assert ei.value.errno == errno.ENOSPC and str(p) in str(ei.value)
    assert p.read_text() == "{}\n" and sorted(x.name for x in tmp_path.iterdir()) == ["m.json"]


def test_validation_error_is_one_line():
    from aerowrench.observer import ObserverConfig

    with pytest.raises(Exception) as ei:  # a pydantic ValidationError (or the project's own)
        ObserverConfig(k_f="fast")
    msg = error_message(ei.value)
    assert msg is not None and "\n" not in msg and "k_f" in msg


def test_files_get_the_mode_open_gives(tmp_path):
    old = os.umask(0o022)
    try:
        assert file_mode() == 0o644
        for p in (write_json(tmp_path / "m.json", {"a": 1}),
                  write_frame(pd.DataFrame({"t": [0.0, 1.0]}), tmp_path / "log.parquet"),
                  write_frame(pd.DataFrame({"t": [0.0, 1.0]}), tmp_path / "log.csv")):
            assert p.stat().st_mode & 0o777 == 0o644, p
        os.umask(0o077)
        assert write_json(tmp_path / "private.json", {}).stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)


def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_stale_temporaries_of_a_killed_process_are_removed(tmp_path):
    dead, alive = _dead_pid(), os.getppid()
    stale_dir = tmp_path / f".r.tmp-{dead}-abcd"
    stale_dir.mkdir()
    (stale_dir / "log.parquet").write_bytes(b"half")
    stale_file = tmp_path / f".m.json.tmp-{dead}-wxyz.json"
    stale_file.write_text("{")
    other = tmp_path / f".r.tmp-{alive}-efgh"  # a run still going on: left alone
    other.mkdir()
    with atomic_dir(tmp_path / "r") as tmp:
        write_json(tmp / "metrics.json", {"ok": True})
    write_json(tmp_path / "m.json", {})
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["r", "m.json", other.name])
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == [MANIFEST, "metrics.json"]


def test_folder_set_aside_by_a_killed_rename_is_put_back(tmp_path):
    old = tmp_path / f".r.old-{_dead_pid()}-abcd"
    (old / "d").mkdir(parents=True)
    (old / "d" / "metrics.json").write_text("{}\n")
    clean_stale(tmp_path / "r")
    assert (tmp_path / "r" / "metrics.json").exists() and not old.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_existing_output_folder_replaced_only_on_success(tmp_path):
    out = tmp_path / "r"
    with atomic_dir(out) as tmp:
        write_json(tmp / "metrics.json", {"run": 1})
        (tmp / "a.png").write_bytes(b"png")
    with pytest.raises(KeyboardInterrupt):
        with atomic_dir(out) as tmp:
            write_json(tmp / "metrics.json", {"run": 2})
            raise KeyboardInterrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "a.png", "metrics.json"]
    assert '"run": 1' in (out / "metrics.json").read_text()
    with atomic_dir(out) as tmp:
        write_json(tmp / "metrics.json", {"run": 3})
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "metrics.json"], "replaced as a whole"
    assert oct(out.stat().st_mode & 0o777) == oct(0o777 & ~_umask())
    check_output_dir(out)  # an aerowrench output folder may be replaced


def _umask():
    old = os.umask(0)
    os.umask(old)
    return old


@pytest.mark.parametrize("kw, field", [
    ({"n_runs": 0}, "n_runs"), ({"n_runs": -3}, "n_runs"), ({"workers": -1}, "workers"),
    ({"window": float("nan")}, "window"), ({"base_seed": -5}, "base_seed"),
    ({"estimator": "hybird"}, "did you mean 'hybrid'"),
])
def test_run_sweep_checks_its_arguments_before_any_worker(kw, field):
    from aerowrench.experiments.sweep import run_sweep

    kw = {"n_runs": 2, **kw}
    with pytest.raises(ParameterError, match=field):
        run_sweep(SCENARIO, kw.pop("n_runs"), None, **kw)
