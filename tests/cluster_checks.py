"""Distributed bakes checked against local ones, run as a script by tests/test_cluster.py
(its own process: a LocalCluster's worker processes and the bpy module are kept out of the
test runner, and the whole check has a timeout).

    python tests/cluster_checks.py identical   # AO, full light by brute force, the cache and PBGI
    python tests/cluster_checks.py killed      # a worker killed mid-bake (brute force, the cache)
    python tests/cluster_checks.py cancel      # a stop request mid-bake

Prints one JSON line of findings; exits 1 on a mismatch.
"""

import json
import os
import signal
import sys
import threading
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(ROOT, "sample_blends", "courtyard.blend")


def bake(settings_values, cluster=None, on_step=None, should_stop=None):
    """{object: pixels}, report of a bake of the courtyard, locally or on `cluster`."""
    import bpy

    from gibake.addon.job import BakeJob
    from gibake.addon.settings import settings_from_values
    from gibake.core.report import build_report

    bpy.ops.wm.open_mainfile(filepath=SAMPLE, load_ui=False)
    settings = settings_from_values(settings_values, bpy.context.scene)
    job = BakeJob(bpy.context, settings)
    for _, message in job.steps(should_stop, cluster=cluster):
        if on_step is not None:
            on_step(message)
    report = build_report(job.result, settings, job.elapsed())
    return {lm.name: lm.pixels for lm in job.result.lightmaps}, report


def same(a, b):
    return a.keys() == b.keys() and all(np.array_equal(a[name], b[name]) for name in a)


CASES = {
    "ao": {"lighting": "ao", "resolution": 32, "samples": 32},
    "full-brute": {"lighting": "full", "resolution": 32, "samples": 16, "bounces": 2},
    # The cache's records are traced, shaded and re-shaded per bounce as record-chunk tasks.
    "ao-ic": {"lighting": "ao", "method": "ic", "resolution": 32, "record_rays": 64},
    "indirect-ic": {"lighting": "indirect", "method": "ic", "resolution": 32, "samples": 16, "record_rays": 64,
                    "bounces": 2},
    "full-ic": {"lighting": "full", "method": "ic", "resolution": 32, "samples": 16, "record_rays": 64,
                "bounces": 3},
    # Placement on the workers, the records' light from PBGI renders.
    "full-ic-pbgi": {"lighting": "full", "method": "ic", "record_gather": "pbgi", "resolution": 32, "samples": 16,
                     "record_rays": 64, "bounces": 2},
    # PBGI's renders run as receiver-chunk tasks; AO is renders only.
    "ao-pbgi": {"lighting": "ao", "method": "pbgi", "resolution": 96},
    "full-pbgi": {"lighting": "full", "method": "pbgi", "resolution": 32, "samples": 16, "bounces": 2},
}


def identical(session):
    findings = {}
    for name, values in CASES.items():
        local, _ = bake(values)
        remote, report = bake(values, session)
        cluster = report["cluster"]
        findings[name] = {"identical": same(local, remote), "tasks": sum(cluster["tasks"].values()),
                          "workers_used": len(cluster["tasks"]), "task_kinds": cluster["task_kinds"],
                          "returned_bytes": cluster["returned_bytes"]}
        if "ic" in report["methods"]:
            objects = report["methods"]["ic"]["objects"].values()
            findings[name]["edge_records"] = sum(o["edge_records"] for o in objects)
    return findings, all(f["identical"] for f in findings.values())


def _strata_kept():
    """On a worker: how many cache chunks it keeps (core.cluster's contexts)."""
    from gibake.core import cluster

    return sum(len(context.strata) for context in cluster._contexts.values())


def killed(session):
    """Two bakes, each losing a worker: brute force in its first gather pass; the cache
    while it places records, the worker that keeps the most of its strata, so that the
    bounces must make them again.  The workers a bake loses are replaced (a
    LocalCluster's nanny restarts them)."""
    findings, ok = {}, True
    cases = {"brute": ({"lighting": "full", "resolution": 48, "samples": 64, "bounces": 2}, "bounce 1", 1),
             "ic": ({"lighting": "full", "method": "ic", "resolution": 48, "samples": 16, "record_rays": 128,
                     "bounces": 2}, "placing records", 3)}
    for name, (values, when, after) in cases.items():
        local, _ = bake(values)
        session.client.wait_for_workers(2, timeout=60)
        pids = session.client.run(os.getpid)
        done = threading.Event()
        seen = []

        def on_step(message, when=when, after=after, pids=pids, done=done, seen=seen):
            # Kill one worker while most of its tasks (and, for the cache, the bounces
            # that read the strata it keeps) are still to run.
            if message.startswith(when) and not done.is_set():
                seen.append(message)
                if len(seen) >= after:
                    kept = session.client.run(_strata_kept)
                    victim = max(sorted(kept), key=lambda address: kept[address])
                    os.kill(pids[victim], signal.SIGKILL)
                    done.set()

        remote, report = bake(values, session, on_step)
        cluster = report["cluster"]
        found = {"identical": same(local, remote), "killed": done.is_set(), "workers_lost": cluster["workers_lost"],
                 "tasks_rerun": cluster["tasks_rerun"], "strata_rederived": cluster["strata_rederived"],
                 "tasks": cluster["tasks"], "task_kinds": cluster["task_kinds"]}
        findings[name] = found
        ok = ok and found["identical"] and found["killed"] and bool(cluster["workers_lost"])
        ok = ok and (name != "ic" or found["strata_rederived"] > 0)
    return findings, ok


def cancel(session):
    from gibake.core.errors import BakeCancelled

    stop = threading.Event()
    messages = []

    def on_step(message):
        messages.append(message)
        if message.startswith("bounce 1"):
            stop.set()

    start = time.perf_counter()
    try:
        bake({"lighting": "full", "resolution": 48, "samples": 64, "bounces": 3}, session, on_step, stop.is_set)
        cancelled = False
    except BakeCancelled:
        cancelled = True
    seconds = time.perf_counter() - start
    left = len(session.client.processing().get(next(iter(session.workers())), ())) if session.workers() else 0
    findings = {"cancelled": cancelled, "last_message": messages[-1] if messages else "", "seconds": seconds,
                "still_processing": left, "reached_bounce_2": any(m.startswith("bounce 2") for m in messages)}
    return findings, cancelled and not findings["reached_bounce_2"]


def main(mode):
    import bpy  # noqa: F401 - before the cluster, so that the workers fork from a plain process

    from gibake.core.cluster import connect

    session = connect("local:2")
    try:
        findings, ok = {"identical": identical, "killed": killed, "cancel": cancel}[mode](session)
    finally:
        session.close()
    print(json.dumps(findings))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
