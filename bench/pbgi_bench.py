"""Point-based GI against brute force and the cache: time against error, indirect light and AO.

    python -m gibake.bench.pbgi_bench --out bench/results          (what `make bench` runs)
    python -m gibake.bench.pbgi_bench --resolution 1024 --reference-samples 256 --quick

The scene is gi_bench's Cornell room (Diffuse BSDF materials, one area light, no world)
with 8 diffuse bounces (AO within 1 m), exported once (addon.job.BakeJob) and baked through core.bake as
the command line bakes it (`--method pbgi|brute|ic`), wall time of the bake from the
exported scene (texels, direct light, bounces; no image writing), the best of --repeats
rounds (the machine is shared; the methods alternate within a round).

The reference is brute force's converged value, not Cycles' (whose references are too
noisy at these resolutions): two brute-force bakes of --reference-samples rays with seeds
no run uses (cached in <out>/pbgi_reference/), their mean the reference and their
difference its own noise, σ²_ref = MSE(a − b) / 4, taken out of every error (RMSE over
covered texels and channels, docs/algorithms.md, Error metrics).  Brute force's and the
cache's errors are mostly noise, PBGI's is bias: it does not fall as time is added the
way noise does, so the table gives each run's mean signed relative bias beside its RMSE.

Target (issue 13, indirect light at 256²): PBGI at its defaults reaches brute force's
256-sample error at least 3× faster than brute force (aim 10×).  For AO the ratio at equal
error is stated.  Outputs: a table on stdout, <out>/pbgi_bench_<lighting>_<res>.json and
a log–log plot of error against seconds beside it (.png).
"""

import argparse
import hashlib
import json
import math
import os
import resource
import tempfile
import time

import numpy as np

from gibake.bench import common, gi_bench

SCENE = "cornell"
BOUNCES = 8
# AO within 1 m: the room is closed, so with Cycles' default of 10 m every texel would be 0.
AO_DISTANCE = 1.0
REFERENCE_SEEDS = (7101, 7102)
# One curve per entry: label, method, fixed settings, the swept setting and its values.
CURVES = {
    "indirect": (
        # 512: brute force's time at PBGI's (lower) error is read off a measured curve.
        ("brute", "brute", {}, "samples", (16, 64, 256, 512)),
        ("ic", "ic", {}, "record_rays", (256, 512, 1024)),
        ("pbgi Ω", "pbgi", {}, "max_solid_angle", (0.3, 0.1, 0.03)),
        ("pbgi raster", "pbgi", {}, "raster_resolution", (6, 12)),
    ),
    "ao": (
        # 1024: PBGI's AO error lies below brute force's at 256 rays.
        ("brute", "brute", {}, "samples", (16, 64, 256, 1024)),
        ("ic", "ic", {}, "record_rays", (256, 1024)),
        ("pbgi Ω", "pbgi", {}, "max_solid_angle", (0.3, 0.1, 0.03)),
        ("pbgi raster", "pbgi", {}, "raster_resolution", (6, 12)),
    ),
}
# --quick (for 1024², where the full curves take an hour here): the target's two runs and
# their neighbours.
QUICK = {
    "indirect": (("brute", "brute", {}, "samples", (64, 256)),
                 ("ic", "ic", {}, "record_rays", (512,)),
                 ("pbgi Ω", "pbgi", {}, "max_solid_angle", (0.3,))),
    "ao": (("brute", "brute", {}, "samples", (256, 1024)),
           ("pbgi Ω", "pbgi", {}, "max_solid_angle", (0.3,))),
}
TARGET_SPEEDUP = 3.0
TARGET_BRUTE_SAMPLES = 256

log = common.Logger("pbgi_bench")


def export(resolution, scene=SCENE, bounces=BOUNCES):
    """(geometry, target indices, SceneLights, names) of gi_bench's scene `scene`."""
    import bpy

    from gibake.addon.job import BakeJob
    from gibake.core.settings import BakeSettings

    work = tempfile.mkdtemp()
    path, names = gi_bench.build_scene(scene, work, resolution, bounces=bounces)
    common.open_blend(path)
    job = BakeJob(bpy.context, BakeSettings(lighting="indirect", resolution=resolution, margin=0), names,
                  common.UV_MAP)
    return job.geometry, job.target_indices, job.scene_lights, names


def bake_once(scene, lighting, method, resolution, threads, seed=0, bounces=BOUNCES, **values):
    """(seconds, (objects, res, res, 4) float32 pixels, statistics) of one bake of an
    exported scene (export) through core.bake."""
    from gibake.core.bake import bake
    from gibake.core.settings import BakeSettings

    geometry, targets, lights, _ = scene
    settings = BakeSettings(lighting=lighting, method=method, resolution=resolution, margin=0, bounces=bounces,
                            ao_distance=AO_DISTANCE, seed=seed, threads=threads, **values)
    start = time.perf_counter()
    result = bake(geometry, targets, settings, scene_lights=lights)
    seconds = time.perf_counter() - start
    pixels = np.stack([lm.pixels for lm in result.lightmaps])
    return seconds, pixels, result.statistics


def reference(scene, lighting, resolution, samples, threads, cache_dir, name=SCENE, bounces=BOUNCES):
    """(mean, noise variance of the mean, mask) of two brute-force bakes of the exported
    scene `name`, cached under a key of its geometry, UVs and the settings."""
    geometry = scene[0]
    h = hashlib.sha256(json.dumps([name, lighting, resolution, bounces, AO_DISTANCE, samples,
                                   REFERENCE_SEEDS]).encode())
    for array in (geometry.vertices, geometry.triangles, geometry.triangle_albedo):
        h.update(np.ascontiguousarray(array).tobytes())
    for inst in geometry.instances:
        if inst.corner_uvs is not None:
            h.update(np.ascontiguousarray(inst.corner_uvs).tobytes())
    path = os.path.join(cache_dir, f"{name}_{lighting}_{resolution}_{h.hexdigest()[:16]}.npz")
    if os.path.exists(path):
        data = np.load(path)
        a, b = data["a"], data["b"]
    else:
        log(f"reference: brute force at 2 × {samples} rays ({name}, {lighting}, {resolution}², {bounces} bounces)")
        a, b = (bake_once(scene, lighting, "brute", resolution, threads, seed=s, bounces=bounces, samples=samples)[1]
                for s in REFERENCE_SEEDS)
        os.makedirs(cache_dir, exist_ok=True)
        np.savez_compressed(path, a=a, b=b)
    mask = (a[..., 3] == 1) & (b[..., 3] == 1)
    channels = 1 if lighting == "ao" else 3
    noise = float(np.mean((a[..., :channels][mask] - b[..., :channels][mask]) ** 2) / 4)
    return 0.5 * (a + b), noise, mask


def measure(pixels, ref, noise, mask, lighting):
    channels = 1 if lighting == "ao" else 3
    d = pixels[..., :channels][mask].astype(np.float64) - ref[..., :channels][mask]
    mse = float(np.mean(d ** 2))
    return {"rmse": math.sqrt(max(mse - noise, 0.0)), "raw_rmse": math.sqrt(mse),
            "bias": float(d.sum() / ref[..., :channels][mask].sum())}


def run_curves(scene, lighting, resolution, threads, repeats, ref, noise, mask, curves=CURVES):
    points = []
    for label, method, fixed, swept, values in curves[lighting]:
        for value in values:
            points.append((label, method, {**fixed, swept: value}))
    # Warm-up: imports and numba caches, at a small resolution.
    for method in dict.fromkeys(m for _, m, _ in points):
        bake_once(scene, lighting, method, 16, threads, samples=4, record_rays=64)
    best = {}
    for round_ in range(max(1, repeats)):
        for label, method, values in points:
            key = (label, json.dumps(values, sort_keys=True))
            seconds, pixels, stats = bake_once(scene, lighting, method, resolution, threads, **values)
            if key not in best or seconds < best[key]["seconds"]:
                best[key] = {"curve": label, "method": method, "settings": values, "seconds": round(seconds, 3),
                             **measure(pixels, ref, noise, mask, lighting), "statistics": stats.get(method, {})}
            log(f"round {round_ + 1}: {label} {values}: {seconds:.2f} s, RMSE {best[key]['rmse']:.5f}")
    return list(best.values())


def target(runs, lighting):
    """PBGI at its defaults against brute force at TARGET_BRUTE_SAMPLES."""
    brute = [r for r in runs if r["method"] == "brute" and r["settings"]["samples"] == TARGET_BRUTE_SAMPLES]
    from gibake.core.settings import setting_named

    omega = setting_named("max_solid_angle").default
    default = [r for r in runs if r["curve"] == "pbgi Ω" and r["settings"]["max_solid_angle"] == omega]
    if not brute or not default:
        return None
    b, p = brute[0], default[0]
    speedup = b["seconds"] / p["seconds"]
    entry = {"brute_seconds": b["seconds"], "brute_rmse": b["rmse"], "pbgi_seconds": p["seconds"],
             "pbgi_rmse": p["rmse"], "pbgi_bias": p["bias"], "speedup": speedup,
             "reaches_error": p["rmse"] <= b["rmse"]}
    if lighting == "indirect":
        entry["target"] = TARGET_SPEEDUP
        entry["met"] = entry["reaches_error"] and speedup >= TARGET_SPEEDUP
    # The time brute force needs for PBGI's error, on its measured time–error curve.
    curve = [r for r in runs if r["method"] == "brute"]
    seconds, extrapolated = common.time_at_error([r["seconds"] for r in curve], [max(r["rmse"], 1e-9) for r in curve],
                                                 max(p["rmse"], 1e-9))
    entry.update(brute_seconds_at_pbgi_error=seconds, brute_extrapolated=extrapolated,
                 speedup_at_equal_error=seconds / p["seconds"])
    return entry


def table(runs, lighting, resolution, noise):
    lines = [f"{SCENE} {resolution}², {lighting}, {BOUNCES} bounces; reference noise RMSE {math.sqrt(noise):.5f} "
             "(taken out)", f"{'curve':<12} {'setting':<24} {'seconds':>8} {'RMSE':>9} {'bias':>8}"]
    for r in runs:
        setting = ", ".join(f"{k}={v}" for k, v in r["settings"].items())
        lines.append(f"{r['curve']:<12} {setting:<24} {r['seconds']:>8.2f} {r['rmse']:>9.5f} {r['bias'] * 100:>+7.2f}%")
    return lines


def plot(runs, lighting, resolution, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    for label in dict.fromkeys(r["curve"] for r in runs):
        curve = sorted((r for r in runs if r["curve"] == label), key=lambda r: r["seconds"])
        ax.plot([r["seconds"] for r in curve], [max(r["rmse"], 1e-6) for r in curve], "o-", label=label)
    common.save_loglog_plot(fig, ax, "seconds (wall, 2 cores)", "RMSE against brute force's converged value",
                            f"{SCENE} {resolution}², {lighting}, {BOUNCES} bounces", path)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m gibake.bench.pbgi_bench")
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--lighting", nargs="+", default=["indirect", "ao"], choices=sorted(CURVES))
    parser.add_argument("--reference-samples", type=int, default=1024)
    parser.add_argument("--threads", type=int, default=0, help="default: all cores")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", default=os.path.join(common.ROOT, "bench", "results"))
    parser.add_argument("--quick", action="store_true", help="only the target's runs and their neighbours")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    scene = export(args.resolution)
    for lighting in args.lighting:
        ref, noise, mask = reference(scene, lighting, args.resolution, args.reference_samples, args.threads,
                                     os.path.join(args.out, "pbgi_reference"))
        runs = run_curves(scene, lighting, args.resolution, args.threads, args.repeats, ref, noise, mask,
                          QUICK if args.quick else CURVES)
        lines = table(runs, lighting, args.resolution, noise)
        entry = target(runs, lighting)
        if entry is not None:
            verdict = "reaches" if entry["reaches_error"] else "does not reach"
            line = (f"pbgi at its defaults: {entry['pbgi_seconds']:.2f} s, RMSE {entry['pbgi_rmse']:.5f} "
                    f"(bias {entry['pbgi_bias'] * 100:+.2f} %), {verdict} brute force's {TARGET_BRUTE_SAMPLES}-sample "
                    f"RMSE {entry['brute_rmse']:.5f} ({entry['brute_seconds']:.2f} s): {entry['speedup']:.2f}×; "
                    f"at equal error {entry['speedup_at_equal_error']:.2f}×"
                    f"{' (brute extrapolated)' if entry['brute_extrapolated'] else ''}")
            if "target" in entry:
                line += f"; target ≥ {entry['target']:g}×: {'MET' if entry['met'] else 'NOT MET'}"
            lines.append(line)
        print("\n".join(lines), flush=True)
        stem = os.path.join(args.out, f"pbgi_bench_{lighting}_{args.resolution}")
        with open(stem + ".json", "w") as f:
            json.dump({"scene": SCENE, "resolution": args.resolution, "lighting": lighting, "bounces": BOUNCES,
                       "reference_samples": args.reference_samples, "reference_noise": math.sqrt(noise),
                       "runs": runs, "target": entry, "machine": common.machine_info(),
                       "gibake_source": common.source_state()}, f, indent=1)
        plot(runs, lighting, args.resolution, stem + ".png")
        log(f"wrote {stem}.json and .png")
    log(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6:.2f} GB")


if __name__ == "__main__":
    main()
