"""The run store: marker, ledger, lock, --force that deletes only softarm's files, resume, stops."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import typer
import yaml

import softarm
from softarm import store
from softarm.cli_common import AllowChangedConfigOpt, UserError, guarded, setup_run
from softarm.ilc.storage import append_record, read_records
from softarm.results import append_manifest, read_manifest, write_config
from softarm.store import RunDirError, StorageError, open_run

SRC = str(Path(softarm.__file__).resolve().parents[1])


def make_run(path: Path, files: tuple[str, ...] = ("metrics.json", "figures/a.png")) -> None:
    """A completed run written through the store, one line of content per file."""
    with open_run(path, command=["test"]) as st:
        for f in files:
            st.write_bytes(f, f"softarm {f}\n".encode())
        st.complete()


def open_elsewhere(path: Path) -> str:
    """The error of ``open_run(path, force=True)`` in another process ("" if it opened)."""
    code = (
        "import sys\n"
        "from softarm.store import RunDirError, open_run\n"
        "try:\n"
        "    open_run(sys.argv[1], force=True, command=['other']).close()\n"
        "except RunDirError as exc:\n"
        "    print(exc)\n"
    )
    env = {**os.environ, "PYTHONPATH": SRC}
    res = subprocess.run(
        [sys.executable, "-c", code, str(path)], env=env, capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    return res.stdout.strip()


def ledger(path: Path) -> list[dict]:
    return store.read_jsonl(path / store.LEDGER)


# -- marker and ledger ----------------------------------------------------------------------


def test_marker_is_written_and_every_file_is_in_the_ledger(tmp_path: Path) -> None:
    run = tmp_path / "run"
    with open_run(run, command=["lissajous"], config={"a": 1}, provenance={"seed": 0}) as st:
        marker = json.loads((run / store.MARKER).read_text())
        assert marker["format"] == "softarm.run" and marker["command"] == ["lissajous"]
        st.write_json("metrics.json", {"x": float("nan")})
        with st.atomic("signals.h5") as tmp:
            tmp.write_bytes(b"hdf5")
        png = st.path("figures/x.png")
        png.write_bytes(b"png")
        st.complete()
    files = {r["file"] for r in ledger(run) if "file" in r}
    assert files == {
        "config.yaml",
        "provenance.json",
        "manifest.jsonl",
        "metrics.json",
        "signals.h5",
        "figures/x.png",
    }
    assert {r["dir"] for r in ledger(run) if "dir" in r} == {"figures"}
    assert json.loads((run / "metrics.json").read_text()) == {"x": None}
    events = [r["event"] for r in read_manifest(run / "manifest.jsonl")]
    assert events == ["started", "completed"]


def test_path_based_writers_record_into_the_open_run(tmp_path: Path) -> None:
    run = tmp_path / "run"
    with open_run(run, command=["t"]) as st:
        from softarm.results import write_json

        write_json(st.dir / "deep" / "m.json", {"a": 1})
        append_record(st.dir / "learning" / "manifest.jsonl", {"trial": 1})
    files = {r["file"] for r in ledger(run) if "file" in r}
    assert {"deep/m.json", "learning/manifest.jsonl"} <= files


def test_child_runs_share_lock_and_ledger_and_open_alone(tmp_path: Path) -> None:
    run = tmp_path / "run"
    with open_run(run, command=["pick-and-place"]) as st:
        sub = open_run(run / "identify", command=["identify"])  # inside an open run: a child
        assert sub.root == st.dir and sub.rel == "identify"
        sub.write_json("model.json", {"eta": 1})
        sub.complete()
    files = {r["file"] for r in ledger(run) if "file" in r}
    assert "identify/model.json" in files and "identify/.softarm-run.json" in files
    assert store.is_run_dir(run / "identify")
    assert not (run / "identify" / store.LEDGER).exists()
    # opened alone, the sub-run locks its root: the root is busy meanwhile
    with open_run(run / "identify", force=True, command=["identify"]) as alone:
        assert alone.root == run.resolve()
        assert f"in use by pid {os.getpid()}" in open_elsewhere(run)
        assert not (run / "identify" / "model.json").exists()  # its own files replaced
    assert (run / "metrics.json").exists() is False and (run / "manifest.jsonl").exists()


# -- --force -------------------------------------------------------------------------------


def test_force_deletes_only_what_softarm_wrote(tmp_path: Path) -> None:
    run = tmp_path / "run"
    make_run(run, ("metrics.json", "figures/a.png", "figures/b.png", "empty/x.json"))
    (run / "thesis.tex").write_text("mine")
    (run / "figures" / "mine.png").write_bytes(b"mine")
    (run / "userdir").mkdir()
    with open_run(run, force=True, command=["t"]) as st:
        assert st.kept == ["figures/mine.png", "thesis.tex", "userdir/"]
    assert (run / "thesis.tex").read_text() == "mine"
    assert (run / "figures" / "mine.png").read_bytes() == b"mine"
    assert (run / "userdir").is_dir()
    assert not (run / "metrics.json").exists() and not (run / "figures" / "a.png").exists()
    assert not (run / "empty").exists()  # softarm made it and it was empty: removed


def test_a_run_is_not_replaced_without_force(tmp_path: Path) -> None:
    run = tmp_path / "run"
    make_run(run)
    with pytest.raises(RunDirError, match="--force"):
        open_run(run, command=["t"])
    assert (run / "metrics.json").exists()


@pytest.mark.parametrize("kind", ["empty", "dot", "root", "home", "parent", "file", "proc"])
def test_protected_paths_are_refused(
    kind: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    home = tmp_path / "home"
    (home / "work").mkdir(parents=True)
    (home / "work" / "notes.txt").write_text("x")
    (home / "f.txt").write_text("x")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(home / "work")
    out = {
        "empty": "",
        "dot": ".",
        "root": "/",
        "home": str(home),
        "parent": "..",
        "file": "../f.txt/run",
        "proc": "/proc/softarm-test/run",
    }[kind]
    with pytest.raises(RunDirError, match=r"^--out "):
        open_run(out, force=True, command=["t"])
    assert (home / "work" / "notes.txt").read_text() == "x"
    assert sorted(p.name for p in home.iterdir()) == ["f.txt", "work"]


def test_a_directory_that_is_not_a_run_is_refused_even_with_force(tmp_path: Path) -> None:
    d = tmp_path / "d"
    d.mkdir()
    (d / "thesis.tex").write_text("x")
    with pytest.raises(RunDirError, match="not a softarm run directory"):
        open_run(d, force=True, command=["t"])
    assert sorted(os.listdir(d)) == ["thesis.tex"]


def test_a_claim_killed_inside_its_marker_write_is_taken_again(tmp_path: Path) -> None:
    """A process killed inside the marker's atomic write (a campaign worker killed mid-cell)
    leaves the lock and the marker's temporary file, nothing else: the next open takes the
    directory (the temporary removed), and a user's file beside it still refuses it."""
    d = tmp_path / "cell"
    d.mkdir()
    (d / store.LOCK).write_text("")
    stale = d / f".{store.MARKER}.tmp-12345-0123abcd"
    stale.write_text('{"format": ')
    with open_run(d, command=["t"]) as st:
        st.write_json("metrics.json", {"ok": 1})
    assert not stale.exists()
    assert store.read_marker(d) is not None
    e = tmp_path / "other"
    e.mkdir()
    (e / f".{store.MARKER}.tmp-12345-0123abcd").write_text("")
    (e / "notes.txt").write_text("mine")
    with pytest.raises(RunDirError, match="not a softarm run directory"):
        open_run(e, command=["t"])
    assert (e / "notes.txt").read_text() == "mine"


def test_softarm_never_overwrites_a_file_it_did_not_write(tmp_path: Path) -> None:
    run = tmp_path / "run"
    make_run(run)
    (run / "notes.json").write_text("mine")
    with open_run(run, force=True, command=["t"]) as st, pytest.raises(RunDirError, match="not"):
        st.write_json("notes.json", {})
    assert (run / "notes.json").read_text() == "mine"


def test_a_failed_run_is_replaced_by_a_plain_rerun_an_interrupted_one_is_not(
    tmp_path: Path,
) -> None:
    failed, stopped = tmp_path / "failed", tmp_path / "stopped"
    for run, exc in ((failed, UserError("--model: bad")), (stopped, KeyboardInterrupt())):

        def body(run: Path = run, exc: BaseException = exc) -> None:
            open_run(run, command=["t"]).write_json("metrics.json", {})
            raise exc

        with pytest.raises(typer.Exit):
            guarded(body)
    with open_run(failed, command=["t"]) as st:  # no --force needed
        assert not (st.dir / "metrics.json").exists()
    with pytest.raises(RunDirError, match="--force"):
        open_run(stopped, command=["t"])


# -- torn lines ----------------------------------------------------------------------------


@pytest.mark.parametrize("append", [append_manifest, append_record])
def test_a_torn_last_line_is_ignored_and_repaired_before_appending(
    tmp_path: Path, append: object
) -> None:
    path = tmp_path / "manifest.jsonl"
    path.write_bytes(b'{"trial": 1}\n{"trial": 2}\n{"tri')
    assert [r["trial"] for r in read_manifest(path)] == [1, 2]
    assert [r["trial"] for r in read_records(path)] == [1, 2]
    append(path, {"trial": 3})  # type: ignore[operator]
    assert [r["trial"] for r in read_manifest(path)] == [1, 2, 3]
    assert path.read_bytes().count(b"\n") == 3


def test_a_corrupt_complete_line_is_an_error_everywhere(tmp_path: Path) -> None:
    from softarm.report.rundir import read_jsonl as report_read

    path = tmp_path / "manifest.jsonl"
    path.write_bytes(b'{"trial": 1}\nnot json\n{"trial": 3}\n')
    for read in (read_manifest, read_records, store.read_jsonl):
        with pytest.raises(StorageError, match="line 2"):
            read(path)
    assert report_read(path) is None  # the report shows "not in this run"


# -- lock ----------------------------------------------------------------------------------


def hold(run: Path, command: str = "holder") -> subprocess.Popen[str]:
    """A process holding run `run` open (until killed), started and ready."""
    code = (
        "import sys, time\n"
        "from softarm.store import open_run\n"
        "st = open_run(sys.argv[1], force=True, command=[sys.argv[2]])\n"
        "print('ready', flush=True)\n"
        "time.sleep(60)\n"
    )
    env = {**os.environ, "PYTHONPATH": SRC}
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(run), command], env=env, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    return proc


def test_a_second_writer_is_refused_naming_the_holder(tmp_path: Path) -> None:
    run = tmp_path / "run"
    make_run(run)
    proc = hold(run)
    try:
        for kw in ({"force": True}, {"resume": True}):
            with pytest.raises(RunDirError, match=rf"in use by pid {proc.pid} \(softarm holder"):
                open_run(run, command=["t"], **kw)  # type: ignore[arg-type]
    finally:
        proc.kill()
        proc.wait()
    with open_run(run, force=True, command=["t"]):  # released by the holder's end
        pass


# -- resume --------------------------------------------------------------------------------


def test_resume_of_a_missing_or_foreign_directory_is_refused(tmp_path: Path) -> None:
    with pytest.raises(RunDirError, match="holds no softarm run"):
        open_run(tmp_path / "missing", resume=True, command=["t"])
    assert not (tmp_path / "missing").exists()
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "x").write_text("x")
    with pytest.raises(RunDirError, match="holds no softarm run"):
        open_run(tmp_path / "d", resume=True, command=["t"])


def test_resume_refuses_changed_settings_unless_allowed(tmp_path: Path) -> None:
    run = tmp_path / "run"
    setting = ["experiments.lissajous.periods=3"]
    _, d = setup_run(run, False, 0, None, setting)
    store.store_of(d).close()  # type: ignore[union-attr]
    original = (run / "config.yaml").read_bytes()
    changes = ((1, setting, ": seed;"), (0, ["experiments.lissajous.periods=4"], "periods;"))
    for seed, over, key in changes:
        with pytest.raises(RunDirError, match=key) as err:
            setup_run(run, False, seed, None, over, resume=True)
        assert "--allow-changed-config" in str(err.value)
    _, d = setup_run(run, False, 0, None, setting, resume=True)  # same settings: fine
    store.store_of(d).close()  # type: ignore[union-attr]
    _, d = setup_run(run, False, 1, None, setting, resume=True, allow_changed_config=True)
    store.store_of(d).close()  # type: ignore[union-attr]
    assert (run / "config.yaml").read_bytes() == original
    assert (run / "config_resume_1.yaml").is_file()
    changed = [r for r in read_manifest(run / "manifest.jsonl") if r["event"] == "config_changed"]
    assert changed[0]["changes"] == {"seed": {"old": 0, "new": 1}}


def test_resume_never_rewrites_config_yaml(tmp_path: Path) -> None:
    run = tmp_path / "run"
    with open_run(run, config={"a": 1, "b": {"c": 2}}, command=["t"]):
        pass
    before = (run / "config.yaml").read_bytes()
    with open_run(run, resume=True, command=["t"]) as st:
        write_config(st.dir / "config.yaml", {"a": 1, "b": {"c": 2}})  # same: nothing written
        with pytest.raises(RunDirError, match=r"b\.c"):
            write_config(st.dir / "config.yaml", {"a": 1, "b": {"c": 3}})
    assert (run / "config.yaml").read_bytes() == before


def test_allow_changed_config_option_is_a_typer_flag() -> None:
    from typer.testing import CliRunner

    app = typer.Typer()

    @app.command()
    def cmd(allow_changed_config: AllowChangedConfigOpt = False) -> None:
        typer.echo(f"allow={allow_changed_config}")

    res = CliRunner().invoke(app, ["--allow-changed-config"])
    assert res.exit_code == 0 and "allow=True" in res.output


# -- stops and file modes ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("exc", "code", "cause"),
    [
        (UserError("--model: missing"), 2, "error: --model: missing"),
        (KeyboardInterrupt(), 130, "interrupted"),
        (store.Terminated(), 143, "terminated"),
    ],
)
def test_guarded_records_the_stop_and_releases_the_run(
    tmp_path: Path, exc: BaseException, code: int, cause: str
) -> None:
    run = tmp_path / "run"

    def body() -> None:
        setup_run(run, False, 0, None, None)
        raise exc

    with pytest.raises(typer.Exit) as err:
        guarded(body)
    assert err.value.exit_code == code
    last = read_manifest(run / "manifest.jsonl")[-1]
    assert last["event"] == "stopped" and last["cause"] == cause
    assert store.open_stores() == []  # closed, lock released


@pytest.mark.parametrize("umask", [0o022, 0o002])
def test_run_files_get_the_mode_of_a_normal_file(tmp_path: Path, umask: int) -> None:
    old = os.umask(umask)
    try:
        run = tmp_path / "run"
        with open_run(run, config={"a": 1}, provenance={"seed": 0}, command=["t"]) as st:
            st.write_json("metrics.json", {})
            write_config(st.dir / "other.yaml", {})
            st.append("manifest.jsonl", {"event": "x"})
    finally:
        os.umask(old)
    for name in ("config.yaml", "provenance.json", "metrics.json", "other.yaml", "manifest.jsonl"):
        assert (run / name).stat().st_mode & 0o777 == 0o666 & ~umask, name


def test_yaml_of_the_config_round_trips(tmp_path: Path) -> None:
    run = tmp_path / "run"
    cfg = {"twin": {"x": [1.0, 2.0]}, "seed": 3}
    with open_run(run, config=cfg, command=["t"]):
        pass
    assert yaml.safe_load((run / "config.yaml").read_text()) == cfg
