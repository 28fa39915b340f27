"""The distributed bake against the local one: `python -m gibake.bench.cluster_bench`
(what `make bench-cluster` runs).

On one scene (the courtyard, full light by brute force), wall time of the same bake:
local with 1 and with all threads, and on a LocalCluster of 1 and of 2 worker processes
(one thread each).  The images are checked to be identical to the local bake's.  Measured
besides: Dask's overhead per task (round trips of empty tasks), the bytes and seconds of
shipping the scene and the lightmap levels (report.json's 'cluster'), and the work itself
(the workers' task seconds).  A model of the time on N worker processes,

    T(N) = serial + ship + passes × wait + (work + tasks × overhead) / N,

serial being everything but the passes (load, export, unwrap, texels, post, write), wait
the time each pass costs besides its tasks (building its layout here, the barrier before
the next pass, shipping a level) fitted from the 1-worker run, is checked against the
2-worker run.

Then the irradiance cache (full light, its records as record-chunk tasks: placement,
re-shading per bounce), once each locally with all threads and on 1 and 2 worker
processes: seconds, identical images, its tasks and the bytes shipped to and returned from
the workers (--no-ic leaves it out).  Writes cluster_bench.json and
cluster_bench.png (seconds against workers, measured and modelled, log–log) and prints a
table.
"""

import argparse
import json
import os
import time

import numpy as np

from . import common

SCENE = "courtyard"
SETTINGS = {"lighting": "full", "method": "brute", "resolution": 128, "samples": 64, "bounces": 2}
# Passes of that bake: the direct light and one gather per bounce.
PASSES = 1 + SETTINGS["bounces"]
REPEATS = 2
WORKERS = (1, 2)
EMPTY_TASKS = 400
IC_SETTINGS = {"lighting": "full", "method": "ic", "resolution": 128, "samples": 16, "record_rays": 256,
               "bounces": 2}

log = common.Logger("cluster_bench")


def bake_once(settings_values, cluster=None):
    """(wall seconds, {object: pixels}, report) of one bake through addon.job.BakeJob."""
    import bpy

    from gibake.addon.job import BakeJob
    from gibake.addon.settings import settings_from_values
    from gibake.core.report import build_report

    common.open_blend(os.path.join(common.SAMPLE_DIR, SCENE + ".blend"))
    settings = settings_from_values(settings_values, bpy.context.scene)
    start = time.perf_counter()
    job = BakeJob(bpy.context, settings)
    for _ in job.steps(cluster=cluster):
        pass
    seconds = time.perf_counter() - start
    return seconds, {lm.name: lm.pixels for lm in job.result.lightmaps}, build_report(job.result, settings, seconds)


def task_overhead(session, count=EMPTY_TASKS):
    """Seconds per task of Dask's round trip: `count` empty tasks, submitted and gathered."""
    start = time.perf_counter()
    futures = session.client.map(_empty, range(count), pure=False)
    session.client.gather(futures)
    return (time.perf_counter() - start) / count


def _empty(number):
    return number


def fastest(run, repeats=REPEATS):
    runs = [run() for _ in range(repeats)]
    return min(runs, key=lambda r: r[0])


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m gibake.bench.cluster_bench")
    parser.add_argument("--out", default="bench/results")
    parser.add_argument("--resolution", type=int, default=SETTINGS["resolution"])
    parser.add_argument("--samples", type=int, default=SETTINGS["samples"])
    parser.add_argument("--no-ic", action="store_true", help="leave out the irradiance cache's runs")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    values = {**SETTINGS, "resolution": args.resolution, "samples": args.samples}

    import bpy  # noqa: F401 - loaded before the worker processes start

    from gibake.core.cluster import connect

    threads = os.cpu_count() or 1
    bake_once({**values, "samples": 1})  # warm-up: imports, numba caches, the unwrap cache
    rows = []
    local = {}
    for count in sorted({1, threads}):
        seconds, pixels, report = fastest(lambda: bake_once({**values, "threads": count}))
        local[count] = pixels
        rows.append({"run": f"local, {count} thread{'s' if count > 1 else ''}", "workers": 0, "threads": count,
                     "seconds": seconds, "stages": report["stages"], "identical": True})
        log(f"local {count} threads: {seconds:.2f} s")
    reference = local[threads]
    ic_rows, ic_reference = [], None
    if not args.no_ic:
        bake_once({**IC_SETTINGS, "resolution": 32, "threads": threads})  # warm-up
        seconds, ic_reference, report = bake_once({**IC_SETTINGS, "threads": threads})
        ic_rows.append(ic_row(f"local, {threads} threads", 0, seconds, report, True))
    for workers in WORKERS:
        session = connect(f"local:{workers}")
        try:
            bake_once({**values, "samples": 1}, session)  # the workers load their modules
            overhead = task_overhead(session)
            seconds, pixels, report = fastest(lambda: bake_once(values, session))
            if not args.no_ic:
                bake_once({**IC_SETTINGS, "resolution": 32}, session)  # the workers load the cache's modules
                ic_seconds, ic_pixels, ic_report = bake_once(IC_SETTINGS, session)
                same = all(np.array_equal(ic_pixels[name], ic_reference[name]) for name in ic_reference)
                ic_rows.append(ic_row(f"cluster, {workers} worker{'s' if workers > 1 else ''}", workers, ic_seconds,
                                      ic_report, same))
        finally:
            session.close()
        cluster = report["cluster"]
        identical = all(np.array_equal(pixels[name], reference[name]) for name in reference)
        rows.append({"run": f"cluster, {workers} worker{'s' if workers > 1 else ''}", "workers": workers,
                     "threads": 1, "seconds": seconds, "stages": report["stages"], "identical": identical,
                     "tasks": sum(cluster["tasks"].values()), "work_seconds": sum(cluster["task_seconds"].values()),
                     "shipped_bytes": cluster["shipped_bytes"], "ship_seconds": cluster["ship_seconds"],
                     "task_overhead_seconds": overhead})
        log(f"cluster {workers} workers: {seconds:.2f} s, identical {identical}, "
            f"{rows[-1]['tasks']} tasks, overhead {overhead * 1e3:.1f} ms/task")
    model = fit_model(rows)
    results = {"scene": SCENE, "settings": values, "rows": rows, "model": model, "ic_settings": IC_SETTINGS,
               "ic_rows": ic_rows,
               "machine": common.machine_info(), "gibake_source": common.source_state()}
    with open(os.path.join(args.out, "cluster_bench.json"), "w", encoding="utf-8") as f:
        json.dump(results, f, indent=2)
    plot(results, os.path.join(args.out, "cluster_bench.png"))
    print(f"{'run':22} {'seconds':>8} {'identical':>9} {'tasks':>6} {'work s':>7} {'shipped':>9} {'ms/task':>8} "
          f"{'model s':>8}")
    for row in rows:
        modelled = model["predicted"].get(str(row["workers"]), "")
        print(f"{row['run']:22} {row['seconds']:8.2f} {str(row['identical']):>9} {row.get('tasks', ''):>6} "
              f"{row.get('work_seconds', 0):7.2f} {row.get('shipped_bytes', 0) / 1e6:8.2f}M "
              f"{row.get('task_overhead_seconds', 0) * 1e3:8.2f} {modelled if modelled == '' else f'{modelled:8.2f}'}")
    print(f"model: T(N) = {model['serial']:.2f} s serial + {model['ship']:.2f} s shipping + {model['passes']} passes × "
          f"{model['wait']:.2f} s + ({model['work']:.2f} s work + {model['tasks']} tasks × "
          f"{model['overhead'] * 1e3:.1f} ms) / N (off by "
          f"{', '.join(f'{e * 100:+.0f} % at {n}' for n, e in model['error'].items())} workers); "
          f"a cluster of N machines like this one beats one machine's {threads} threads from "
          f"N ≥ {model['break_even_machines']}")
    if ic_rows:
        print(f"irradiance cache ({IC_SETTINGS}):")
        print(f"{'run':22} {'seconds':>8} {'identical':>9} {'ic tasks':>8} {'work s':>7} {'shipped':>9} "
              f"{'returned':>9}  cache seconds")
        for row in ic_rows:
            print(f"{row['run']:22} {row['seconds']:8.2f} {str(row['identical']):>9} {row.get('ic_tasks', ''):>8} "
                  f"{row.get('work_seconds', 0):7.2f} {row.get('shipped_bytes', 0) / 1e6:8.2f}M "
                  f"{row.get('returned_bytes', 0) / 1e6:8.2f}M  {row['cache_seconds']}")
    return 0


def ic_row(run, workers, seconds, report, identical):
    """A row of the cache's table from a bake's report."""
    row = {"run": run, "workers": workers, "seconds": seconds, "identical": identical,
           "records": report["methods"]["ic"]["records"], "cache_seconds": report["methods"]["ic"]["seconds"]}
    cluster = report.get("cluster")
    if cluster:
        row.update({"ic_tasks": sum(cluster["task_kinds"].get("ic", {}).values()),
                    "ic_tasks_per_worker": cluster["task_kinds"].get("ic", {}),
                    "work_seconds": sum(cluster["task_seconds"].values()), "shipped_bytes": cluster["shipped_bytes"],
                    "returned_bytes": cluster["returned_bytes"]})
    return row


def fit_model(rows):
    """The model's terms from the 1-worker run, its predictions for every cluster run."""
    one = next(r for r in rows if r["workers"] == 1)
    local_all = min(r["seconds"] for r in rows if r["workers"] == 0)
    stages = one["stages"]
    serial = sum(v for k, v in stages.items() if k not in ("trace", "ship"))
    model = {"serial": serial, "ship": one["ship_seconds"], "work": one["work_seconds"], "tasks": one["tasks"],
             "overhead": one["task_overhead_seconds"], "passes": PASSES}
    rest = one["seconds"] - serial - one["ship_seconds"] - one["work_seconds"] - one["tasks"] * model["overhead"]
    model["wait"] = max(0.0, rest / PASSES)
    model["predicted"] = {str(r["workers"]): predict(model, r["workers"]) for r in rows if r["workers"]}
    model["error"] = {str(r["workers"]): predict(model, r["workers"]) / r["seconds"] - 1.0 for r in rows if r["workers"]}
    # Machines of this one's cores each (one worker process per core) needed to beat it,
    # with the work of the most loaded run (workers sharing a machine slow each other).
    cores = max(r["threads"] for r in rows if r["workers"] == 0)
    slowest = max((r for r in rows if r["workers"]), key=lambda r: r["work_seconds"])
    loaded = {**model, "work": slowest["work_seconds"]}
    model["break_even_machines"] = next((n for n in range(1, 1025) if predict(loaded, n * cores) < local_all), None)
    return model


def predict(model, workers):
    return (model["serial"] + model["ship"] + model["passes"] * model["wait"]
            + (model["work"] + model["tasks"] * model["overhead"]) / workers)


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in results["rows"] if r["workers"]]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog([r["workers"] for r in rows], [r["seconds"] for r in rows], "o-", label="cluster, measured")
    n = np.array([1, 2, 4, 8, 16, 32])
    ax.loglog(n, [predict(results["model"], k) for k in n], "--", label="model")
    for r in results["rows"]:
        if not r["workers"]:
            ax.axhline(r["seconds"], color="grey", lw=0.8, ls=":")
            ax.annotate(r["run"], (n[-1], r["seconds"]), fontsize=8, ha="right", va="bottom")
    ax.set_xlabel("worker processes (one thread each)")
    ax.set_ylabel("wall seconds")
    ax.set_title(f"{results['scene']}: {results['settings']['lighting']} light, "
                 f"{results['settings']['resolution']}², {results['settings']['samples']} spp")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
