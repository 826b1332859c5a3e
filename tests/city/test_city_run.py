"""A city on Dask distributed: outputs per site and city.json, isolation of a bad site and
a bad camera, the same results on an existing scheduler, after a worker is killed, and
from the cache after an interrupted run or with a site added."""

from __future__ import annotations

import json
import os
import signal
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from conftest import comparable, results

from roadsync.city import sync_city
from roadsync.io.site import load_site
from roadsync.sync import SyncConfig, sync_site

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def local(city: Path, tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The reference run: a LocalCluster of 2 worker processes, no cache."""
    return sync_city(city, tmp_path_factory.mktemp("local"), workers=2, cache=False)


@pytest.fixture(scope="module")
def cluster() -> Iterator[Any]:
    """A LocalCluster of 2 worker processes, started here, for --scheduler runs."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)  # sockets at Dask's shutdown
        with distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as c:
            yield c


def test_city_outputs(local: Any) -> None:
    out = local.out
    summary = json.loads((out / "city.json").read_text())
    assert summary["summary"]["cameras"] == 8 and summary["summary"]["computed"] == 8
    sites = summary["sites"]
    assert sites["city-000-default"]["status"] == "ok"
    assert sites["city-001-rotated"]["status"] == "partial"
    west = sites["city-001-rotated"]["sensors"]["cam-west"]
    assert west["status"] == "failed" and "cam-west.csv" in west["reason"]
    assert sites["sites[2]"]["status"] == "failed" and "broken" in sites["sites[2]"]["reason"]
    assert sites["city-000-default"]["sensors"]["lidar-1"]["kind"] == "reference"
    for srun in local.sites[:2]:
        cams = json.loads((out / srun.load.key / "cameras.json").read_text())
        ids = {"cam-north", "cam-east", "cam-south", "cam-west"}
        assert set(cams["cameras"]) | set(cams.get("failed", {})) == ids
        metrics = json.loads((out / srun.load.key / "metrics.json").read_text())
        assert metrics["site_file"] == str(srun.load.file) and metrics["city"]["name"] == "city"
    assert not (out / "sites[2]").exists()


def test_same_as_single_site(local: Any) -> None:
    srun = local.sites[0]
    single = sync_site(load_site(srun.load.file), SyncConfig(), jobs=1)
    for cid, outcome in single.outcomes.items():
        assert comparable(outcome) == comparable(srun.outcomes[cid])
    assert all(o.status in ("ok", "degraded") for o in srun.outcomes.values())


def test_existing_scheduler_gives_the_same(local: Any, city: Path, cluster: Any, tmp_path: Path):
    run = sync_city(city, tmp_path, scheduler=cluster.scheduler_address, cache=False)
    assert run.workers == 2 and run.scheduler == cluster.scheduler_address
    assert results(run) == results(local)


def test_killed_worker_is_retried(local: Any, city: Path, cluster: Any, tmp_path: Path) -> None:
    with distributed.Client(cluster.scheduler_address) as client:
        pids = client.run(os.getpid)
    killed: list[int] = []

    def kill_one(site: str, outcome: Any, cached: bool) -> None:
        if not killed:  # the other cameras are on the workers now
            pid = next(iter(pids.values()))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    run = sync_city(
        city, tmp_path, scheduler=cluster.scheduler_address, cache=False, on_done=kill_one
    )
    assert killed and results(run) == results(local)
    with distributed.Client(cluster.scheduler_address) as client:
        client.wait_for_workers(2, timeout=30)
        assert killed[0] not in client.run(os.getpid).values()


def test_interrupted_run_resumes_with_the_missing_cameras(
    local: Any, city: Path, cluster: Any, tmp_path: Path
) -> None:
    done: list[str] = []

    def stop_after_three(site: str, outcome: Any, cached: bool) -> None:
        done.append(site)
        if len(done) == 3:
            raise KeyboardInterrupt

    address = cluster.scheduler_address
    with pytest.raises(KeyboardInterrupt):
        sync_city(city, tmp_path, scheduler=address, on_done=stop_after_three)
    stopped = json.loads((tmp_path / "city.json").read_text())
    assert stopped["complete"] is False and "KeyboardInterrupt" in stopped["interrupted"]
    cams = [
        v for s in stopped["sites"].values() for v in s["sensors"].values() if v["kind"] == "camera"
    ]
    done = [v for v in cams if v["status"] != "not run"]
    assert len(cams) == 8 and len(done) == 3 and stopped["summary"]["not_run"] == 5
    for key, site in stopped["sites"].items():  # a site is published whole or not at all
        if site["status"] == "not run":
            assert site["cameras"]["not run"] and not (tmp_path / key).exists()
        else:
            assert site["published"] or site["status"] == "failed"
    run = sync_city(city, tmp_path, scheduler=address)
    assert (run.cached, run.computed) == (3, 5)
    assert results(run) == results(local)
    assert json.loads((tmp_path / "city.json").read_text())["complete"] is True
    again = sync_city(city, tmp_path, scheduler=address)
    assert (again.cached, again.computed) == (8, 0) and results(again) == results(local)


def test_cache_key_holds_the_code_a_worker_ran(city: Path, cluster: Any) -> None:
    """Every roadsync module a worker has loaded to synchronise a camera is in the key's
    code (``code_files``), but for the client's side of a city run that
    ``roadsync/city/__init__`` imports."""
    from roadsync.city.cache import code_files
    from roadsync.city.manifest import load_city, load_sites
    from roadsync.city.tasks import load_site_reference, sync_one_camera

    def loaded() -> dict[str, str]:
        import sys

        mods = [(k, getattr(m, "__file__", None)) for k, m in list(sys.modules.items())]
        return {k: f for k, f in mods if k.split(".")[0] == "roadsync" and f}

    site = load_sites(load_city(city))[0].site
    with distributed.Client(cluster.scheduler_address) as client:
        ref = client.submit(load_site_reference, site)
        fut = client.submit(sync_one_camera, site, site.cameras[0], ref, SyncConfig())
        assert fut.result().status in ("ok", "degraded")
        (worker,) = client.who_has(fut)[fut.key]
        modules = client.run(loaded, workers=[worker])[worker]
    key = {str(p) for p in code_files()[0]}
    assert "roadsync.sync.roadsync_method" in modules  # the camera was synchronised there
    outside = {k for k, f in modules.items() if str(Path(f).resolve()) not in key}
    client_side = {"roadsync.city.runner", "roadsync.city.manifest", "roadsync.city.summary",
                   "roadsync.city.cache"}  # fmt: skip
    assert outside <= client_side, outside - client_side


def test_added_site_alone_is_computed(city: Path, cluster: Any, tmp_path: Path) -> None:
    data = yaml.safe_load(city.read_text())
    first = tmp_path / "one.yaml"
    first.write_text(yaml.safe_dump({"name": "c", "sites": [str(city.parent / data["sites"][0])]}))
    both = tmp_path / "two.yaml"
    both.write_text(
        yaml.safe_dump({"name": "c", "sites": [str(city.parent / s) for s in data["sites"][:2]]})
    )
    cache = tmp_path / "cache"
    address = cluster.scheduler_address
    one = sync_city(first, tmp_path / "o", scheduler=address, cache=cache)
    two = sync_city(both, tmp_path / "o", scheduler=address, cache=cache)
    assert (one.computed, two.cached, two.computed) == (4, 4, 4)


def test_cli_runs_a_manifest(city: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from roadsync.cli import app

    res = CliRunner().invoke(
        app, ["sync", str(city), "--out", str(tmp_path), "--workers", "1", "--no-report"]
    )
    assert res.exit_code == 4, res.output  # a camera and a site failed
    assert (tmp_path / "city.json").is_file() and "city-000-default" in res.output
