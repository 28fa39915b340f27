"""The distributed bake (core/cluster.py) on a LocalCluster of 2 worker processes: the same
images as the local bake, also when a worker dies mid-bake; an unreachable scheduler is an
error at once."""

import json
import os
import subprocess
import sys
import time

import pytest

pytest.importorskip("distributed")
pytest.importorskip("bpy")

HERE = os.path.dirname(os.path.abspath(__file__))


def run_check(mode):
    done = subprocess.run([sys.executable, os.path.join(HERE, "cluster_checks.py"), mode], capture_output=True,
                          text=True, timeout=600)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    assert lines, done.stdout[-2000:] + done.stderr[-3000:]
    return done.returncode, json.loads(lines[-1])


def test_cluster_bakes_the_local_images_bit_for_bit():
    code, findings = run_check("identical")
    assert code == 0, findings
    ic_workers = set()
    for case, found in findings.items():
        assert found["identical"], case
        if "-ic" not in case:
            assert found["workers_used"] == 2, (case, found)  # both workers took part
            continue
        # The records were traced and shaded on the workers, those on texels across an edge
        # or contact outline among them, and their results came back.  (An iteration of
        # these tiny bakes is often one task: both workers need not take part in each.)
        ic_tasks = found["task_kinds"].get("ic", {})
        assert sum(ic_tasks.values()) >= 4, (case, found)
        assert found["edge_records"] > 0 and found["returned_bytes"] > 0, (case, found)
        ic_workers |= set(ic_tasks)
    assert len(ic_workers) == 2, findings


def test_a_worker_killed_mid_bake_loses_nothing():
    code, findings = run_check("killed")
    assert code == 0, findings
    for case in ("brute", "ic"):
        found = findings[case]
        assert found["killed"] and found["identical"], (case, found)
        assert found["workers_lost"], (case, found)  # and the report says so
    # The cache's dead worker kept strata: the bounces made them again elsewhere.
    assert findings["ic"]["strata_rederived"] > 0, findings


def test_stop_request_cancels_the_distributed_bake():
    code, findings = run_check("cancel")
    assert code == 0, findings
    assert findings["cancelled"] and not findings["reached_bounce_2"]


def test_unreachable_scheduler_fails_at_once(capsys):
    from gibake.addon.cli import run

    sample = os.path.join(HERE, "..", "sample_blends", "room.blend")
    start = time.perf_counter()
    code = run(["bake", sample, "--cluster", "tcp://127.0.0.1:9", "--out", "/nonexistent/never-made", "--quiet"],
               with_scene=True)
    seconds = time.perf_counter() - start
    err = capsys.readouterr().err
    assert code == 2 and seconds < 5.0, (code, seconds)
    assert "cannot reach the cluster scheduler at tcp://127.0.0.1:9" in err and "Traceback" not in err
    assert run(["bake", sample, "--cluster", "local:0", "--quiet"], with_scene=True) == 2
    assert "local:N needs a number of worker processes" in capsys.readouterr().err


def test_scheduler_without_workers_is_a_clear_error(capsys):
    """A scheduler no worker has joined: one line naming it once WORKER_WAIT_SECONDS have
    passed, before the .blend is opened, and no traceback."""
    import distributed

    from gibake.addon.cli import run
    from gibake.core.cluster import WORKER_WAIT_SECONDS

    sample = os.path.join(HERE, "..", "sample_blends", "room.blend")
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None) as empty:
        start = time.perf_counter()
        code = run(["bake", sample, "--cluster", empty.scheduler_address, "--out", "/nonexistent/never-made",
                    "--quiet"], with_scene=True)
        seconds = time.perf_counter() - start
    err = capsys.readouterr().err
    assert code == 2 and seconds < WORKER_WAIT_SECONDS + 4.0, (code, seconds)
    assert f"the cluster scheduler at {empty.scheduler_address} has no workers" in err
    assert "Traceback" not in err
