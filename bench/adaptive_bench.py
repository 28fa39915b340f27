"""Adaptive sampling against uniform sampling, brute force, full light on the courtyard.

    python -m gibake.bench.adaptive_bench --out bench/results        (part of `make bench`)

Issue 14's target: adaptive sampling (`--adaptive-threshold`) makes brute force at least
TARGET× faster at equal error on a scene with large uniformly lit areas.  The scene is
gi_bench's `courtyard` (sample_blends/courtyard.blend under a sun and a blue sky, Diffuse
BSDF materials), RESOLUTION² per object, full light, BOUNCES bounces, exported once.

1. Reference: brute force itself at 2 × --reference-samples (two seeds, cached in
   <out>/adaptive_reference/), its noise taken out of every error as in pbgi_bench.
2. Uniform runs (UNIFORM samples) and adaptive runs (ADAPTIVE: samples, threshold),
   interleaved in --rounds rounds; each run's fastest round counts.
3. Per adaptive run: its rays per texel (min / mean / max, all passes), relative RMSE,
   and the speed-up at equal error: uniform sampling's time at the run's error (on
   uniform's log–log curve, flagged when extrapolated) over the run's time.

Outputs: a table on stdout, <out>/adaptive_bench.json and <out>/adaptive_bench.png (relative
RMSE against wall seconds, log–log).
"""

import argparse
import json
import os
import time

from gibake.bench import common
from gibake.bench.pbgi_bench import bake_once, export, measure, reference

SCENE = "courtyard"
RESOLUTION = 128
BOUNCES = 3
UNIFORM = (64, 128, 256)
ADAPTIVE = ((128, 0.005), (128, 0.02), (256, 0.005), (256, 0.02))
TARGET = 1.5

log = common.Logger("adaptive_bench")


def runs_of():
    """[(curve, settings)] of every run, uniform first."""
    return ([("uniform", {"samples": s}) for s in UNIFORM]
            + [("adaptive", {"samples": s, "adaptive_threshold": t}) for s, t in ADAPTIVE])


def run_all(scene, threads, rounds, ref, noise, mask):
    """{key: run} with seconds (fastest round), CPU seconds, rel RMSE, bias, rays."""
    mean = float(ref[..., :3][mask].mean())
    bake_once(scene, "full", "brute", 16, threads, bounces=BOUNCES, samples=4, adaptive_threshold=0.05)  # warm-up
    best = {}
    for round_number in range(rounds):
        for curve, values in runs_of():
            cpu = time.process_time()
            seconds, pixels, statistics = bake_once(scene, "full", "brute", RESOLUTION, threads, seed=1,
                                                    bounces=BOUNCES, **values)
            cpu = time.process_time() - cpu
            m = measure(pixels, ref, noise, mask, "full")
            rays = statistics["brute"].get("adaptive", {}).get("rays_per_texel")
            key = json.dumps(values, sort_keys=True)
            log(f"round {round_number + 1}: {curve} {values}: {seconds:.2f} s, rel RMSE {m['rmse'] / mean:.5f}")
            if key not in best or seconds < best[key]["seconds"]:
                best[key] = {"curve": curve, "settings": values, "seconds": seconds, "cpu_seconds": cpu,
                             "rel_rmse": m["rmse"] / mean, "bias": m["bias"], "rays_per_texel": rays}
    return list(best.values())


def speedups(runs):
    """Each adaptive run's speed-up at equal error over uniform sampling, in place."""
    uniform = [r for r in runs if r["curve"] == "uniform"]
    times, errors = [r["seconds"] for r in uniform], [r["rel_rmse"] for r in uniform]
    for r in runs:
        if r["curve"] == "adaptive":
            at, extrapolated = common.time_at_error(times, errors, r["rel_rmse"])
            r["uniform_seconds_at_error"] = at
            r["speedup"] = at / r["seconds"]
            r["extrapolated"] = extrapolated


def table(runs, noise_rel):
    lines = [f"{SCENE} {RESOLUTION}², full light, {BOUNCES} bounces; reference noise {noise_rel:.5f} of the mean "
             f"(taken out)",
             f"{'run':34s} {'seconds':>8s} {'CPU s':>7s} {'rays min/mean/max':>20s} {'rel RMSE':>9s} {'bias':>7s} "
             f"{'speed-up':>9s}"]
    for r in runs:
        label = (f"uniform {r['settings']['samples']}" if r["curve"] == "uniform" else
                 f"adaptive {r['settings']['samples']}, threshold {r['settings']['adaptive_threshold']}")
        rays = r["rays_per_texel"]
        rays = f"{rays['min']}/{rays['mean']:.0f}/{rays['max']}" if rays else ""
        speed = "" if "speedup" not in r else f"{r['speedup']:.2f}×" + ("*" if r["extrapolated"] else "")
        lines.append(f"{label:34s} {r['seconds']:8.2f} {r['cpu_seconds']:7.2f} {rays:>20s} {r['rel_rmse']:9.5f} "
                     f"{r['bias'] * 100:+6.2f}% {speed:>9s}")
    lines.append("(* uniform sampling's time extrapolated beyond its measured errors)")
    return lines


def target(runs):
    measured = [r for r in runs if r["curve"] == "adaptive" and not r["extrapolated"]]
    best = max(measured, key=lambda r: r["speedup"]) if measured else None
    if best is None:
        return {"target": TARGET, "best": None, "met": False}
    return {"target": TARGET, "best": best["settings"], "speedup": best["speedup"], "met": best["speedup"] >= TARGET}


def plot(runs, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    uniform = sorted((r for r in runs if r["curve"] == "uniform"), key=lambda r: r["seconds"])
    ax.plot([r["seconds"] for r in uniform], [r["rel_rmse"] for r in uniform], "o-", label="uniform")
    for threshold in sorted({r["settings"].get("adaptive_threshold") for r in runs if r["curve"] == "adaptive"}):
        curve = sorted((r for r in runs if r["settings"].get("adaptive_threshold") == threshold),
                       key=lambda r: r["seconds"])
        ax.plot([r["seconds"] for r in curve], [r["rel_rmse"] for r in curve], "s--",
                label=f"adaptive, threshold {threshold}")
    common.save_loglog_plot(fig, ax, "seconds (wall)", "relative RMSE against brute force's converged value",
                            f"{SCENE} {RESOLUTION}², full light, {BOUNCES} bounces: adaptive sampling", path)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m gibake.bench.adaptive_bench")
    parser.add_argument("--reference-samples", type=int, default=1024)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--threads", type=int, default=0, help="default: all cores")
    parser.add_argument("--out", default=os.path.join(common.ROOT, "bench", "results"))
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    scene = export(RESOLUTION, scene=SCENE, bounces=BOUNCES)
    ref, noise, mask = reference(scene, "full", RESOLUTION, args.reference_samples, args.threads,
                                 os.path.join(args.out, "adaptive_reference"), name=SCENE, bounces=BOUNCES)
    noise_rel = noise ** 0.5 / float(ref[..., :3][mask].mean())
    runs = run_all(scene, args.threads, args.rounds, ref, noise, mask)
    speedups(runs)
    lines = table(runs, noise_rel)
    entry = target(runs)
    if entry["best"] is None:
        lines.append("no adaptive run within uniform sampling's measured errors")
    else:
        lines.append(f"best adaptive run {entry['best']}: {entry['speedup']:.2f}× uniform sampling at equal error; "
                     f"target ≥ {TARGET}×: {'MET' if entry['met'] else 'NOT MET'}")
    print("\n".join(lines))
    with open(os.path.join(args.out, "adaptive_bench.json"), "w") as f:
        json.dump({"scene": SCENE, "resolution": RESOLUTION, "bounces": BOUNCES, "reference_noise_rel": noise_rel,
                   "runs": runs, "target": entry, "machine": common.machine_info(),
                   "source": common.source_state()}, f, indent=1, default=str)
    plot(runs, os.path.join(args.out, "adaptive_bench.png"))
    log(f"wrote {args.out}/adaptive_bench.json and .png")


if __name__ == "__main__":
    main()
