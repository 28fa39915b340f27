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
4. The bound: what the best share of the same rays among the texels would give if every
   texel's variance were known (allocation_bound), from BOUND_SEEDS uniform bakes of
   BOUND_SAMPLES rays with different seeds; for any per-texel allocation, and for the
   two ray counts adaptive sampling gives (S₁ or S).

Outputs: a table on stdout, <out>/adaptive_bench.json and <out>/adaptive_bench.png (relative
RMSE against wall seconds, log–log).
"""

import argparse
import json
import os
import time

import numpy as np

from gibake.bench import common
from gibake.bench.pbgi_bench import bake_once, export, measure, reference
from gibake.core.adaptive import FIRST_FRACTION

SCENE = "courtyard"
RESOLUTION = 128
BOUNCES = 3
UNIFORM = (64, 128, 256)
ADAPTIVE = ((128, 0.005), (128, 0.02), (256, 0.005), (256, 0.02))
TARGET = 1.5
BOUND_SEEDS = 10
BOUND_SAMPLES = 128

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


def allocation_bound(bakes, mask, exponent, first_fraction=FIRST_FRACTION):
    """{"any", "two_counts"}: the speed-up in rays at equal error over uniform sampling
    that the best per-texel share of the same mean rays would give, were each texel's
    variance known: for any counts, and for each texel either a first_fraction of the
    rays or all of them (adaptive sampling's two counts, the best fraction refined).

    bakes: (s, objects, res, res, 4) float32 uniform bakes with s seeds; mask: their
    texels; exponent q: a texel's variance falls as n^−q (uniform sampling's curve).
    With variances v_i the summed variance Σ v_i (n̄/n_i)^q at mean n̄ is least for
    n_i ∝ v_i^(1/(1+q)), a factor (mean v / mean(v^(1/(1+q)))^(1+q)) below uniform's, which
    is (that)^(1/q) in rays.  Variances estimated from s seeds spread wider than the true
    ones and overstate the bound, by about c / (s − 1): the bound is also measured with
    half the seeds and extrapolated to infinitely many."""
    luminance = bakes[..., :3].mean(axis=-1)

    def bounds(group):
        v = np.maximum(group.var(axis=0, ddof=1)[mask].astype(np.float64), 1e-30)
        any_share = (v.mean() / np.mean(v ** (1.0 / (1.0 + exponent))) ** (1.0 + exponent)) ** (1.0 / exponent)
        order = np.sort(v)[::-1]
        cheap = first_fraction ** -exponent  # a texel's variance at the first rays, over its variance at all
        best = 1.0
        for f in np.linspace(0.02, 1.0, 50):
            k = int(round(f * len(v)))
            total = order[:k].sum() + cheap * order[k:].sum()
            rays = first_fraction + (1.0 - first_fraction) * k / len(v)
            best = max(best, (v.sum() / total) ** (1.0 / exponent) / rays)
        return np.array([any_share, best])

    s = len(bakes)
    whole = bounds(luminance)
    half = 0.5 * (bounds(luminance[: s // 2]) + bounds(luminance[s // 2:]))
    dof, half_dof = s - 1, s // 2 - 1
    limit = (whole * dof - half * half_dof) / (dof - half_dof)
    return {"any": float(limit[0]), "two_counts": float(limit[1]), "any_from_seeds": float(whole[0]),
            "two_counts_from_seeds": float(whole[1]), "seeds": s, "exponent": exponent}


def bound_of(scene, threads, runs, mask):
    """allocation_bound of BOUND_SEEDS uniform bakes, the exponent from uniform's curve."""
    uniform = sorted((r for r in runs if r["curve"] == "uniform"), key=lambda r: r["settings"]["samples"])
    samples, errors = [r["settings"]["samples"] for r in uniform], [r["rel_rmse"] for r in uniform]
    slope = np.polyfit(np.log(samples), np.log(errors), 1)[0]
    bakes = np.stack([bake_once(scene, "full", "brute", RESOLUTION, threads, seed=100 + k, bounces=BOUNCES,
                                samples=BOUND_SAMPLES)[1] for k in range(BOUND_SEEDS)])
    return allocation_bound(bakes, mask, -2.0 * float(slope))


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
    log(f"bound: {BOUND_SEEDS} uniform bakes of {BOUND_SAMPLES} rays")
    bound = bound_of(scene, args.threads, runs, mask)
    lines = table(runs, noise_rel)
    lines.append(f"bound with every texel's variance known, in rays at equal error "
                 f"(variance ∝ n^−{bound['exponent']:.2f}): any per-texel share of the rays {bound['any']:.2f}×, "
                 f"two counts ({FIRST_FRACTION:g} S or S) {bound['two_counts']:.2f}× ({bound['seeds']} seeds: "
                 f"{bound['any_from_seeds']:.2f}×, {bound['two_counts_from_seeds']:.2f}×)")
    entry = target(runs)
    entry["bound"] = bound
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
