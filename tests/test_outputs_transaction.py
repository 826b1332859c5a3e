"""Outputs as one transaction (issue "Nothing lost, nothing lies"): a run is published in
one step, the run before it is kept, a second run into the same folder is refused, a
killed or failing run leaves the previous one whole, and a camera that fails keeps its
earlier calibration under cameras.json's ``history``."""

from __future__ import annotations

import errno
import json
import os
import random
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import pytest

from cli_checks import flat, localize, output
from outputs_checks import Zygote, assert_complete_run, published, small_site, tree
from roadsync.errors import OutputError
from roadsync.io.outputs import OutputFolder
from roadsync.io.site import load_site
from roadsync.sim import simulate_to
from roadsync.sync import SyncConfig, sync_site, write_outputs
from roadsync.sync.common import CameraOutcome

KILLS = 30  # at least this many runs killed at random moments, over two output folders


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_to(tmp_path_factory.mktemp("scene") / "s", seed=0, duration_s=15.0).parent


@pytest.fixture(scope="module")
def site_file(scene: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return small_site(scene, tmp_path_factory.mktemp("site") / "s", ("cam-south", "cam-west"))


@pytest.fixture(scope="module")
def result(site_file: Path):  # type: ignore[no-untyped-def]
    res = sync_site(load_site(site_file), SyncConfig(), jobs=1)
    assert all(o.status in ("ok", "degraded") for o in res.outcomes.values())
    res.extra["site_file"] = str(site_file)
    return res


def _with_failed(result, cid: str, reason: str = "the reference broke"):  # type: ignore[no-untyped-def]
    outcomes = dict(result.outcomes)
    outcomes[cid] = CameraOutcome(cid, None, {"status": "failed", "reason": reason})
    return replace(result, outcomes=outcomes)


@pytest.fixture(scope="module")
def zygote():  # type: ignore[no-untyped-def]
    z = Zygote()
    yield z
    z.close()


# ------------------------------------------------------------------ layout and history


def test_runs_are_published_through_current_and_the_previous_is_kept(
    result, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    first = write_outputs(result, out)
    run1, view1 = published(out, report=False)
    assert first["run"].name == run1 and first["cameras"] == out / "cameras.json"
    assert (out / "cameras.json").is_symlink() and os.readlink(out / "cameras.json") == (
        "current/cameras.json"
    )
    write_outputs(result, out)
    run2, _ = published(out, report=False)
    assert run2 != run1 and os.path.realpath(out / "previous") == str(out / "runs" / run1)
    assert tree(out / "previous") == view1  # the previous run is whole, unchanged
    write_outputs(result, out)
    run3, _ = published(out, report=False)
    assert sorted(p.name for p in (out / "runs").iterdir()) == sorted([run2, run3])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["run"] == run3 and metrics["previous_run"] == run2


def test_a_run_without_report_leaves_no_report_of_an_earlier_run(
    result, site_file: Path, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    write_outputs(result, out, report=True, site_file=site_file)
    published(out, report=True)
    assert (out / "report.html").is_file()
    write_outputs(result, out)
    published(out, report=False)
    assert not (out / "report.html").exists() and not (out / "report").exists()
    assert (out / "previous" / "report.html").is_file()  # kept with its own run


def test_report_on_a_published_folder_is_published_as_a_new_run(
    result, site_file: Path, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    from typer.testing import CliRunner

    from roadsync.cli import app

    out = tmp_path / "out"
    write_outputs(result, out)
    run1, view1 = published(out, report=False)
    res = CliRunner().invoke(app, ["report", str(out), "--site", str(site_file)])
    assert res.exit_code == 0, output(res)
    run2, _ = published(out, report=True)
    assert run2 != run1 and tree(out / "previous") == view1
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["rebuilt_from"] == run1 and metrics["previous_run"] == run1


def test_a_failed_camera_keeps_its_earlier_calibration_under_history(
    result, scene: Path, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    write_outputs(result, out)
    run1, _ = published(out, report=False)
    good = json.loads((out / "cameras.json").read_text())["cameras"]["cam-west"]
    write_outputs(_with_failed(result, "cam-west"), out)
    run2, _ = published(out, report=False)
    data = json.loads((out / "cameras.json").read_text())
    assert "cam-west" not in data["cameras"] and "cam-south" in data["cameras"]
    (kept,) = data["history"]["cam-west"]
    assert kept["from_run"] == run1 and run2 in kept["kept_because"]
    assert "the reference broke" in kept["kept_because"]
    assert kept["K"] == good["K"] and kept["R_enu_to_cam"] == good["R_enu_to_cam"]
    assert "valid_from" in kept and kept["valid_to"] is None
    # failed again: the same earlier calibration is carried over, not lost
    write_outputs(_with_failed(result, "cam-west", "again"), out)
    data = json.loads((out / "cameras.json").read_text())
    assert [h["from_run"] for h in data["history"]["cam-west"]] == [run1]
    # localize names the failure, its stored reason and the kept calibration
    res = localize(out / "cameras.json", "cam-west", scene / "cam-west.csv", tmp_path / "p.csv")
    text = flat(output(res))
    assert res.exit_code == 2
    assert "failed" in text and "again" in text and "history" in text and run1 in text
    # synchronised again: the history that stood in for it goes
    write_outputs(result, out)
    assert "history" not in json.loads((out / "cameras.json").read_text())


def test_no_camera_synchronised_keeps_the_published_run(result, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    write_outputs(result, out)
    run1, view1 = published(out, report=False)
    bad = _with_failed(_with_failed(result, "cam-west"), "cam-south")
    paths = write_outputs(bad, out)
    assert published(out, report=False) == (run1, view1)
    assert "rejected" in paths and os.path.realpath(out / "rejected") == str(paths["run"])
    assert_complete_run(paths["run"], report=False)
    # the first run of a folder is published even when it has no camera (nothing to keep)
    first = tmp_path / "first"
    write_outputs(bad, first)
    assert json.loads((first / "cameras.json").read_text())["cameras"] == {}


# ------------------------------------------------------------------ what killed runs leave


def test_what_a_killed_run_left_is_removed_by_the_next(result, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    write_outputs(result, out)
    run1, _ = published(out, report=False)
    stage = out / "runs" / ".staging-20260101T000000.000000Z-1"
    (stage / "report").mkdir(parents=True)
    (stage / "cameras.json").write_text("{half")
    orphan = out / "runs" / "20260101T000000.000000Z-2"  # complete, never published
    orphan.mkdir()
    os.symlink("runs/x", out / ".current.99999999.abcd.tmp")
    (out / ".roadsync.lock").write_text(json.dumps({"pid": 99999999, "host": "h", "since": "t"}))
    write_outputs(result, out)  # a stale lock (dead process) is taken over
    run2, _ = published(out, report=False)
    assert sorted(p.name for p in (out / "runs").iterdir()) == sorted([run1, run2])
    assert not list(out.glob(".*.tmp"))


def test_a_folder_of_an_older_roadsync_becomes_the_previous_run(result, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    (out / "diagnostics").mkdir(parents=True)
    (out / "cameras.json").write_text('{"cameras": {}}')
    (out / "metrics.json").write_text("{}")
    (out / "diagnostics" / "cam-gone.json").write_text("{}")
    (out / ".roadsync-abc123").mkdir()  # an older roadsync's staging folder
    write_outputs(result, out)
    published(out, report=False)
    assert (out / "previous" / "diagnostics" / "cam-gone.json").is_file()
    assert not (out / "diagnostics" / "cam-gone.json").exists()
    assert not (out / ".roadsync-abc123").exists()


def test_a_write_error_fails_and_leaves_the_previous_run(
    result, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    write_outputs(result, out)
    before = published(out, report=False)
    import roadsync.io.cameras_json as cj

    def full(path, write, mode=0o644):  # type: ignore[no-untyped-def]
        if Path(path).name == "cameras.json":
            raise OSError(errno.ENOSPC, "No space left on device")
        return original(path, write, mode)

    original = cj.atomic_write
    monkeypatch.setattr(cj, "atomic_write", full)
    with pytest.raises(OutputError, match="No space") as err:
        write_outputs(result, out)
    assert str(out) in str(err.value) and ".staging" not in str(err.value)
    assert published(out, report=False) == before
    assert not list((out / "runs").glob(".staging-*"))


# ------------------------------------------------------------------ locking


def test_a_second_writer_is_refused_while_the_first_holds_the_folder(
    result, site_file: Path, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    with OutputFolder(out):
        with pytest.raises(OutputError, match="already writing"):
            write_outputs(result, out)  # the same process, another writer
        proc = subprocess.run(  # another process: a real `roadsync sync`
            [sys.executable, "-m", "roadsync", "sync", str(site_file), "--out", str(out)],
            capture_output=True,
            text=True,
            timeout=120,
        )
    text = flat(proc.stdout + proc.stderr)
    assert proc.returncode == 2, text
    assert f"anotherroadsyncrun(pid{os.getpid()}" in text and flat(str(out)) in text
    assert not (out / "current").exists()
    write_outputs(result, out)  # released: the next run goes ahead
    published(out, report=False)


def test_two_concurrent_syncs_one_is_refused(zygote, site_file: Path, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    args = ["sync", str(site_file), "--out", str(out), "--jobs", "1"]
    first = zygote.start(args, tmp_path / "a.log")
    lock = out / ".roadsync.lock"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # until the first run holds the folder
        if lock.is_file() and f'"pid": {first}' in lock.read_text():
            break
        time.sleep(0.01)
    second = zygote.run(args, tmp_path / "b.log")
    assert os.waitstatus_to_exitcode(zygote.wait(first)) == 0, (tmp_path / "a.log").read_text()
    log = flat((tmp_path / "b.log").read_text())
    assert second == 2, log
    assert f"anotherroadsyncrun(pid{first}" in log and "nothingwaschanged" in log
    published(out, report=True)


# ------------------------------------------------------------------ faults


def test_a_full_disk_while_the_report_is_drawn_exits_2_and_keeps_the_previous_run(
    zygote, site_file: Path, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "out"
    args = ["sync", str(site_file), "--out", str(out), "--jobs", "1"]
    assert zygote.run(args, tmp_path / "1.log") == 0
    before = published(out)
    # files larger than 150 kB cannot be written: the JSON can, the report's figures not
    code = zygote.run(args, tmp_path / "2.log", fsize=150_000)
    log = (tmp_path / "2.log").read_text()
    assert code == 2, log
    assert "cannotwrite" in flat(log) and flat(str(out)) in flat(log)
    assert "previousrun" in flat(log) and ".staging" not in log
    assert published(out) == before
    assert not list((out / "runs").glob(".staging-*"))


def _kill_chain(zygote: Zygote, site: Path, out: Path, kills: int, seed: int) -> dict:
    """Kill `roadsync sync` into ``out`` at random moments until ``kills`` runs died;
    after each, the folder must show one complete run: the old one unchanged, or a new
    one. Two in three moments fall where the run writes its outputs."""
    rng = random.Random(seed)
    args = ["sync", str(site), "--out", str(out), "--jobs", "1"]
    log = out.parent / f"{out.name}.log"
    t0 = time.monotonic()
    pid = zygote.start(args, log)
    staged = 0.0
    while time.monotonic() - t0 < 120:  # when does it start writing its outputs?
        if list(out.glob("runs/*")) or list(out.glob("runs/.staging-*")):
            staged = time.monotonic() - t0
            break
        time.sleep(0.005)
    assert os.waitstatus_to_exitcode(zygote.wait(pid)) == 0, log.read_text()
    total = time.monotonic() - t0
    old = published(out)
    done = {"killed": 0, "finished": 0, "new_runs": 0, "total_s": total, "staged_s": staged}
    while done["killed"] < kills:
        late = rng.uniform(staged, 1.1 * total)  # the outputs are written from `staged` on
        delay = rng.uniform(0, 1.1 * total) if rng.random() < 1 / 3 else late
        pid = zygote.start(args, log)
        time.sleep(delay)
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        status = zygote.wait(pid)
        if os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL:
            done["killed"] += 1
        else:
            assert os.waitstatus_to_exitcode(status) == 0, log.read_text()
            done["finished"] += 1
        now = published(out)  # a complete run, whatever the moment
        if now[0] == old[0]:
            assert now == old, f"run {old[0]} changed after a kill at {delay:.3f} s"
        else:
            done["new_runs"] += 1
            old = now
    assert zygote.run(args, log) == 0, log.read_text()
    published(out)
    assert not list((out / "runs").glob(".staging-*")) and not list(out.glob(".*.tmp"))
    assert len(list((out / "runs").iterdir())) == 2  # current and previous, nothing else
    return done


def test_killed_at_random_moments_the_folder_is_always_one_whole_run(
    scene: Path, tmp_path: Path
) -> None:
    site_file = small_site(scene, tmp_path / "one", ("cam-south",))  # one camera: short runs
    seed = int(os.environ.get("ROADSYNC_KILL_SEED", time.time_ns() % 10_000))
    zygotes = [Zygote(), Zygote()]
    try:
        with ThreadPoolExecutor(2) as pool:  # two folders at once: one core each
            futures = [
                pool.submit(_kill_chain, z, site_file, tmp_path / f"out{k}", KILLS // 2, seed + k)
                for k, z in enumerate(zygotes)
            ]
            chains = [f.result() for f in futures]
    finally:
        for z in zygotes:
            z.close()
    killed = sum(c["killed"] for c in chains)
    assert killed >= KILLS, (seed, chains)
    print(f"kill test (ROADSYNC_KILL_SEED={seed}): {chains}")
