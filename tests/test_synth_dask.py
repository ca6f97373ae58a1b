"""A synth batch on a separately started Dask scheduler and worker on loopback."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask_cli() -> list:
    exe = Path(sys.executable).with_name("dask")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "dask"]


@pytest.fixture
def dask_cluster(tmp_path):
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, STEREOFX_QUIET="1")
    logs = [open(tmp_path / "scheduler.log", "w"), open(tmp_path / "worker.log", "w")]
    sched = subprocess.Popen(_dask_cli() + ["scheduler", "--host", "127.0.0.1", "--port", str(port),
                                            "--no-dashboard"], stdout=logs[0], stderr=subprocess.STDOUT, env=env,
                             cwd=tmp_path)
    worker = subprocess.Popen(_dask_cli() + ["worker", addr, "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                                             "--host", "127.0.0.1", "--local-directory", str(tmp_path / "w")],
                              stdout=logs[1], stderr=subprocess.STDOUT, env=env, cwd=tmp_path)
    try:
        from distributed import Client

        deadline = time.monotonic() + 90
        client = None
        while client is None:
            try:
                client = Client(addr, timeout="5s")
            except OSError:
                if time.monotonic() > deadline or sched.poll() is not None:
                    raise
                time.sleep(0.5)
        client.wait_for_workers(1, timeout=90)
        worker_pids = set(client.run(os.getpid).values())
        client.close()
        yield addr, worker_pids
    finally:
        for p in (worker, sched):
            p.terminate()
        for p in (worker, sched):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for f in logs:
            f.close()


def test_batch_on_external_scheduler_and_worker_resumes(dask_cluster, tmp_path):
    from reference.io import read_scene
    from synth.dataset import generate, is_complete

    addr, worker_pids = dask_cluster
    out = tmp_path / "batch"
    res = generate(out, families=["planes", "portrait"], count=2, width=32, height=24, spp=2, scheduler=addr)
    assert [r["status"] for r in res] == ["rendered", "rendered"]
    assert {r["pid"] for r in res} <= worker_pids and os.getpid() not in worker_pids
    names = sorted(p.name for p in out.iterdir())
    assert names == ["planes-00000", "portrait-00001"]
    for n in names:
        assert is_complete(out / n)
        s = read_scene(out / n)
        assert s.left.shape == (24, 32, 3) and s.meta["family"] == n.split("-")[0]
    # resumable: complete folders are skipped, an unfinished one is rendered again
    again = generate(out, families=["planes", "portrait"], count=2, width=32, height=24, spp=2, scheduler=addr)
    assert [r["status"] for r in again] == ["skipped", "skipped"]
    (out / "portrait-00001" / "meta.json").unlink()
    third = generate(out, families=["planes", "portrait"], count=2, width=32, height=24, spp=2, scheduler=addr)
    assert sorted(r["status"] for r in third) == ["rendered", "skipped"]
    assert is_complete(out / "portrait-00001")


def test_unreachable_scheduler_is_a_user_error(tmp_path):
    from reference.errors import StereofxError
    from synth.dataset import generate

    with pytest.raises(StereofxError, match="cannot reach Dask scheduler"):
        generate(tmp_path, families=["planes"], count=1, width=16, height=12, spp=1,
                 scheduler=f"tcp://127.0.0.1:{_free_port()}", connect_timeout_s=2)
