"""Full light, fast at equal error: denoising, the irradiance cache and brute force beside Cycles.

    python -m gibake.bench.full_light_bench --out bench/results        (what `make bench` runs)

The scene is gi_bench's `suzanne_room` (the closed room with red and green walls and an
area light, a smooth Suzanne resting on the floor: 2 objects, ~73 k texels at 256², 8
diffuse bounces), every surface a Diffuse BSDF, both bakers on one shared unwrap.

1. Reference: two Cycles bakes of REFERENCE_SAMPLES each (Diffuse, Direct + Indirect, no
   Color), cached in <out>/gi_reference/.  It is far from converged (Cycles needs ~0.4 s
   per sample here), so every error is measured with the reference's own noise taken
   out: for independent errors E[(x − ref)²] = E[(x − truth)²] + var(ref), and var(ref)
   per texel is estimated from the two halves, (h₁ − h₂)²/4.  Over ~70 k texels that
   estimate is good to about 1 %.  The same holds after a blur (the blurred halves).
2. Cycles at CYCLES_SAMPLES; its 1024-sample error and time are extrapolated from them
   (error ∝ 1/√samples, checked on the measured points; time linear in samples).
3. gibake runs (GIBAKE_RUNS), interleaved in ROUNDS rounds so that ratios see the same
   machine load; each run's fastest round counts and the spread of the rounds is
   reported.  Every run is measured as baked and denoised: the bench denoises its
   pixels with the bake's own post-process (core.post_process.denoised_texel_values on
   the same texels, exact texels kept), timed, and the denoised run's time is the bake's
   plus that; one point is checked against a bake with `denoise` on (bit for bit).
4. Metrics over the covered texels of both objects, RGB: relative RMSE (RMSE / mean of
   the reference), 5×5-blurred relative RMSE within each object's charts (structured
   error), mean bias, and both RMSEs on the texels near contacts (those within
   CONTACT_DISTANCE of the other object).
5. Targets: with denoising, Cycles' 1024-sample relative RMSE reached ≥ 20× faster than
   Cycles' (extrapolated) 1024-sample time, by a run whose blurred relative RMSE is ≤ 3 %
   and mean within 1 %; without denoising, ic ≥ 2× faster than brute at brute's
   128-sample relative RMSE (time interpolated on ic's log–log front).  Adaptive
   sampling's target (the courtyard) is bench/adaptive_bench.py's.

Outputs: a table on stdout, <out>/full_light_bench.json and <out>/full_light_bench.png.
"""

import argparse
import dataclasses
import json
import math
import os
import shutil
import sys
import tempfile
import time

import numpy as np

from gibake.bench import common, gi_bench
from gibake.bench.common import ROOT, UV_MAP, Logger, open_blend, time_at_error

SCENE = "suzanne_room"
RESOLUTION = 256
BOUNCES = 8
REFERENCE_SAMPLES = 256
CYCLES_SAMPLES = (16, 64, 256)
CYCLES_TARGET_SAMPLES = 1024
ROUNDS = 3
THREADS = 0
# Texels whose surface point lies this close (m) to the other object count as near contact
# (Suzanne rests on the floor: the floor's contact shadow and Suzanne's darkened base).
CONTACT_DISTANCE = 0.15
# Texels where a converged gibake bake and the reference differ by more than this × the
# mean level count as mismatched (Reference.set_mismatched).
MISMATCH = 0.3
MISMATCH_RUN = ("brute", {"samples": 128})
# gibake runs: label, method, settings.
GIBAKE_RUNS = (
    ("brute", "brute", {"samples": 8}),
    ("brute", "brute", {"samples": 16}),
    ("brute", "brute", {"samples": 32}),
    ("brute", "brute", {"samples": 64}),
    ("brute", "brute", {"samples": 128}),
    ("ic", "ic", {"record_rays": 128, "samples": 16}),
    ("ic", "ic", {"record_rays": 256, "samples": 32}),
    ("ic", "ic", {"record_rays": 512, "samples": 64}),
    ("ic", "ic", {"record_rays": 512, "samples": 128}),
)
QUICK_RUNS = (GIBAKE_RUNS[1], GIBAKE_RUNS[5])
TARGET_DENOISED_VS_CYCLES = 20.0
TARGET_IC_VS_BRUTE = 2.0
IC_ANCHOR_SAMPLES = 128
BLURRED_LIMIT = 0.03
BIAS_LIMIT = 0.01

log = Logger("full_light_bench")


# --------------------------------------------------------------------------- metrics

def box_blur(values, mask, radius=2):
    """(h, w, c) mean over the (2r+1)² box of the covered texels (mask) around each texel."""
    h, w = mask.shape
    total = np.zeros(values.shape, np.float64)
    count = np.zeros((h, w), np.float64)
    masked = values * mask[..., None]
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            ys, yd = slice(max(0, dy), h + min(0, dy)), slice(max(0, -dy), h + min(0, -dy))
            xs, xd = slice(max(0, dx), w + min(0, dx)), slice(max(0, -dx), w + min(0, -dx))
            total[yd, xd] += masked[ys, xs]
            count[yd, xd] += mask[ys, xs]
    return total / np.maximum(count, 1.0)[..., None]


class Reference:
    """The reference halves per object and what the metrics need of them: the mean, its
    noise variance per texel (unblurred and blurred), masks and the contact band."""

    def __init__(self, halves, names, contact_bands):
        self.names = names
        self.mask = {n: (halves[0][n][..., 3] > 0) & (halves[1][n][..., 3] > 0) for n in names}
        self.mean = {n: 0.5 * (halves[0][n][..., :3] + halves[1][n][..., :3]).astype(np.float64) for n in names}
        self.noise = {n: 0.25 * (halves[0][n][..., :3] - halves[1][n][..., :3]).astype(np.float64) ** 2
                      for n in names}
        blurred = [{n: box_blur(h[n][..., :3].astype(np.float64), self.mask[n]) for n in names} for h in halves]
        self.blurred = {n: 0.5 * (blurred[0][n] + blurred[1][n]) for n in names}
        self.blurred_noise = {n: 0.25 * (blurred[0][n] - blurred[1][n]) ** 2 for n in names}
        self.contact = {n: contact_bands[n] & self.mask[n] for n in names}
        self.level = float(np.mean(np.concatenate([self.mean[n][self.mask[n]].reshape(-1) for n in names])))
        self.mismatched = {n: np.zeros_like(self.mask[n]) for n in names}

    def set_mismatched(self, pixels):
        """Mark the texels where a well-converged gibake bake (pixels) and the reference
        differ by more than MISMATCH × the mean level: where the two bakers would follow
        different rules (such as the back-facing texels in Suzanne's eye-socket folds,
        which gibake once shaded from the front: docs/algorithms.md, Back-facing texels).
        Every metric is also given without them ('matched_…').  Returns their count."""
        for n in self.names:
            difference = np.abs(pixels[n][..., :3].astype(np.float64) - self.mean[n]).mean(axis=2)
            self.mismatched[n] = self.mask[n] & (pixels[n][..., 3] > 0) & (difference > MISMATCH * self.level)
        return int(sum(m.sum() for m in self.mismatched.values()))

    def _rel(self, squares, noises, rows):
        d2 = np.concatenate([squares[n][rows[n]].reshape(-1) for n in self.names])
        v = np.concatenate([noises[n][rows[n]].reshape(-1) for n in self.names])
        return math.sqrt(max(float(d2.mean() - v.mean()), 0.0)) / self.level

    def measure(self, pixels):
        """{rel_rmse, blurred_rel_rmse, bias, contact_rel_rmse, contact_blurred_rel_rmse,
        reference_noise_rel, and matched_rel_rmse, matched_blurred_rel_rmse, matched_bias
        without the mismatched texels} of pixels {name: (h, w, 4)} (noise of the reference
        removed)."""
        metrics = self._measure(pixels, {n: np.zeros_like(self.mask[n]) for n in self.names})
        matched = self._measure(pixels, self.mismatched)
        metrics.update({f"matched_{k}": matched[k] for k in ("rel_rmse", "blurred_rel_rmse", "bias")})
        return metrics

    def _measure(self, pixels, left_out):
        # Over the texels both bakers cover (their coverage rules differ at a few texels).
        both = {n: self.mask[n] & (pixels[n][..., 3] > 0) & ~left_out[n] for n in self.names}
        near = {n: self.contact[n] & both[n] for n in self.names}
        x = {n: pixels[n][..., :3].astype(np.float64) for n in self.names}
        square = {n: (x[n] - self.mean[n]) ** 2 for n in self.names}
        blurred = {n: (box_blur(x[n], self.mask[n]) - self.blurred[n]) ** 2 for n in self.names}
        total = sum(float(x[n][both[n]].sum()) for n in self.names)
        ref_total = sum(float(self.mean[n][both[n]].sum()) for n in self.names)
        noise = np.concatenate([self.noise[n][both[n]].reshape(-1) for n in self.names])
        return {"rel_rmse": self._rel(square, self.noise, both),
                "blurred_rel_rmse": self._rel(blurred, self.blurred_noise, both),
                "bias": total / ref_total - 1.0,
                "contact_rel_rmse": self._rel(square, self.noise, near),
                "contact_blurred_rel_rmse": self._rel(blurred, self.blurred_noise, near),
                "reference_noise_rel": math.sqrt(float(noise.mean())) / self.level}


def rasterized(job, resolution):
    """The bake job's targets rasterized and prepared as core.bake prepares them:
    [core.targets.TargetWork]."""
    from gibake.core.targets import rasterized_targets, target_work
    from gibake.core.timing import Stopwatch

    timer = Stopwatch()
    steps = rasterized_targets(job.geometry, job.target_indices, {i: resolution for i in job.target_indices}, 0,
                               timer, lambda: None)
    try:
        while True:
            next(steps)
    except StopIteration as done:
        prepared = done.value
    return target_work(job.geometry, prepared, timer, lambda: None)


def contact_bands(work, geometry, resolution):
    """{object name: (res, res) bool}: texels whose surface point lies within
    CONTACT_DISTANCE of another target's surface (sampled at its vertices and triangle
    centres): where contact shadows are."""
    bands = {}
    for target in work:
        others = []
        for other in work:
            if other is target:
                continue
            start, stop = geometry.instance_triangle_ranges[other.lightmap.instance_index]
            corners = geometry.vertices[geometry.triangles[start:stop]].astype(np.float64)
            others.append(np.concatenate([corners.reshape(-1, 3), corners.mean(axis=1)]))
        near = np.zeros(target.texels.count, bool)
        if others:
            points = np.concatenate(others)
            positions = target.surface.positions.astype(np.float64)
            for lo in range(0, len(positions), 2048):
                chunk = positions[lo:lo + 2048]
                d2 = ((chunk[:, None, :] - points[None, :, :]) ** 2).sum(axis=2).min(axis=1)
                near[lo:lo + 2048] = d2 < CONTACT_DISTANCE ** 2
        band = np.zeros(resolution * resolution, bool)
        band[target.texels.texel_index] = near
        bands[target.lightmap.name] = band.reshape(resolution, resolution)
    return bands


class Denoiser:
    """The bake's post-process denoising applied to a run's pixels: same texels, exact
    texels kept, same code (core.post_process)."""

    def __init__(self, work, resolution, threads):
        from gibake.core.post_process import exact_texels

        self.targets = {t.lightmap.name: t for t in work}
        self.keep = {name: exact_texels(t) for name, t in self.targets.items()}
        self.threads = threads
        self.resolution = resolution

    def __call__(self, pixels, own=True):
        """(denoised pixels {name: (h, w, 4)}, seconds, CPU seconds).  own: gibake's
        pixels (its texels); else another baker's (Cycles'), denoised over the texels it
        covered (its alpha), which differ from gibake's at some chart borders."""
        from gibake.core.denoise import denoise_lightmap
        from gibake.core.post_process import denoised_texel_values, lightmap_pixels

        start, cpu = time.perf_counter(), os.times()
        out = {}
        if not own:
            for name in self.targets:
                covered = pixels[name][..., 3] > 0
                rgb, _ = denoise_lightmap(np.maximum(pixels[name][..., :3], 0.0), covered, None, self.threads)
                out[name] = np.concatenate([rgb, covered[..., None].astype(np.float32)], axis=2)
            return out, time.perf_counter() - start, _cpu_since(cpu)
        for name, target in self.targets.items():
            values = pixels[name][..., :3].reshape(-1, 3)[target.texels.texel_index]
            denoised, _ = denoised_texel_values(target.texels, values, self.resolution, self.keep[name],
                                                self.threads)
            out[name] = lightmap_pixels(target.texels, denoised, self.resolution, 0, name)
        return out, time.perf_counter() - start, _cpu_since(cpu)


def _cpu_since(start):
    now = os.times()
    return (now.user - start.user) + (now.system - start.system)


# --------------------------------------------------------------------------- runs

def gibake_run(method, values, targets, resolution, threads):
    settings = gi_bench.make_settings(method, values, resolution, threads, bounces=BOUNCES)
    seconds, pixels, info = gi_bench.gibake_once(settings, targets)
    return seconds, pixels, info


def run_label(method, values):
    if method == "ic":
        return f"ic {values['record_rays']} rays, {values['samples']} spp direct"
    extra = "".join(f", {k} {v}" for k, v in values.items() if k != "samples")
    return f"{method} {values['samples']} spp{extra}"


def front_time(runs, key, error):
    """Seconds at `error` on the log–log time–error front of runs (their Pareto points):
    (seconds, how) or (None, why not)."""
    front = []
    for r in sorted(runs, key=lambda r: r["seconds"]):
        if not front or r[key] < front[-1][key]:
            front.append(r)
    errs = [r[key] for r in front]
    if not front or error < min(errs):
        return None, f"not reached (lowest {min(errs, default=float('nan')):.4g})"
    if error >= max(errs):
        return front[0]["seconds"], "upper bound: the fastest run is already below it"
    seconds, _ = time_at_error([r["seconds"] for r in front], errs, error)
    return seconds, "interpolated"


def bench(args):
    import bpy  # noqa: F401  (the bpy module: scenes and Cycles)

    from gibake.addon.job import BakeJob
    from gibake.core.settings import BakeSettings

    work_dir = tempfile.mkdtemp(prefix="gibake_full_light_")
    os.environ["GIBAKE_CACHE_DIR"] = os.path.join(work_dir, "unwrap-cache")
    threads = args.threads or (os.cpu_count() or 1)
    results = {"settings": {"scene": SCENE, "resolution": args.resolution, "bounces": BOUNCES,
                            "reference_samples_per_half": args.reference_samples, "rounds": args.rounds,
                            "threads": threads, "cycles_samples": list(args.cycles_samples)},
               "gibake_source": common.source_state(), "machine": common.machine_info()}
    try:
        log(f"building {SCENE} at {args.resolution}² with the shared unwrap")
        path, targets = gi_bench.build_scene(SCENE, work_dir, args.resolution, bounces=BOUNCES)
        open_blend(path)
        key = gi_bench.scene_key(SCENE, targets, args.resolution, args.reference_samples, bounces=BOUNCES)
        images = common.setup_cycles(targets, threads, args.resolution)
        halves, ref_seconds, cached = gi_bench.reference_bake(SCENE, targets, images, args.reference_samples,
                                                              os.path.join(args.out, "gi_reference"), key)
        job = BakeJob(bpy.context, BakeSettings(resolution=args.resolution), targets, UV_MAP)
        work = rasterized(job, args.resolution)
        reference = Reference(halves, targets, contact_bands(work, job.geometry, args.resolution))
        denoiser = Denoiser(work, args.resolution, threads)
        results["reference"] = {"seconds": ref_seconds, "cached": cached,
                                "noise_rel": reference.measure(halves[0])["reference_noise_rel"]}

        cycles = []
        for samples in args.cycles_samples:
            seconds, pixels, info = gi_bench.cycles_full(targets, images, samples, 11 + samples)
            entry = {"samples": samples, "seconds": seconds, "cpu_seconds": info["cpu_seconds"],
                     "foreign_cpu": info["foreign_cpu"], **reference.measure(pixels)}
            denoised, dn_seconds, dn_cpu = denoiser(pixels, own=False)
            entry["denoised"] = {"seconds": seconds + dn_seconds, "cpu_seconds": info["cpu_seconds"] + dn_cpu,
                                 **reference.measure(denoised)}
            cycles.append(entry)
            log(f"Cycles {samples:5d} spp {seconds:7.1f} s  rel RMSE {entry['rel_rmse']:.4f}  "
                f"+OIDN {entry['denoised']['rel_rmse']:.4f}")
        results["cycles"] = cycles
        # Cycles is unbiased: its error falls as 1/√samples (the measured points say how
        # well), its time grows linearly (fitted on the two largest).
        last = cycles[-1]
        scale = math.sqrt(last["samples"] / CYCLES_TARGET_SAMPLES)
        def extrapolated(key):
            if len(cycles) < 2:
                return last[key] / last["samples"] * CYCLES_TARGET_SAMPLES
            a, b = cycles[-2], cycles[-1]
            per_sample = (b[key] - a[key]) / (b["samples"] - a["samples"])
            return last[key] + per_sample * (CYCLES_TARGET_SAMPLES - last["samples"])

        exponent = (math.log(cycles[-2]["rel_rmse"] / last["rel_rmse"]) / math.log(last["samples"] /
                                                                                   cycles[-2]["samples"])
                    if len(cycles) >= 2 else 0.5)
        cycles_target = {"samples": CYCLES_TARGET_SAMPLES, "rel_rmse": last["rel_rmse"] * scale,
                         "matched_rel_rmse": last["matched_rel_rmse"] * scale,
                         "seconds": extrapolated("seconds"), "cpu_seconds": extrapolated("cpu_seconds"),
                         "measured_error_exponent": exponent, "extrapolated": True}
        results["cycles_target"] = cycles_target

        runs = QUICK_RUNS if args.quick else GIBAKE_RUNS
        fields = {f.name for f in dataclasses.fields(BakeSettings)}
        runs = [r for r in runs if set(r[2]) <= fields]
        log("warming up (imports, compiled kernels)")
        gibake_run("brute", {"samples": 4}, targets, args.resolution, threads)
        _, best, _ = gibake_run(MISMATCH_RUN[0], MISMATCH_RUN[1], targets, args.resolution, threads)
        mismatched = reference.set_mismatched(best)
        results["mismatched_texels"] = mismatched
        log(f"{mismatched} texels where gibake's {run_label(*MISMATCH_RUN)} and Cycles differ by more than "
            f"{MISMATCH:g} × the mean: reported apart as 'matched'")
        for method in dict.fromkeys(r[1] for r in runs):
            first = next(r for r in runs if r[1] == method)
            gibake_run(method, {**first[2], "samples": 4}, targets, args.resolution, threads)
        # One check that the bench's denoising is the bake's.
        check_values = {**runs[0][2]}
        _, plain, _ = gibake_run(runs[0][1], check_values, targets, args.resolution, threads)
        _, baked, _ = gibake_run(runs[0][1], {**check_values, "denoise": True}, targets, args.resolution, threads)
        same = all(np.array_equal(denoiser(plain)[0][n][..., :3][reference.mask[n]],
                                  baked[n][..., :3][reference.mask[n]]) for n in targets)
        results["denoise_check_bit_identical"] = bool(same)
        log(f"bench denoising = the bake's --denoise: {same}")

        timings = {i: [] for i in range(len(runs))}
        measured = {}
        for round_number in range(args.rounds):
            for i, (curve, method, values) in enumerate(runs):
                seconds, pixels, info = gibake_run(method, values, targets, args.resolution, threads)
                denoised, dn_seconds, dn_cpu = denoiser(pixels)
                timings[i].append({"seconds": seconds, "denoise_seconds": dn_seconds, "cpu_seconds": info["cpu_seconds"],
                                   "denoise_cpu_seconds": dn_cpu, "foreign_cpu": info["foreign_cpu"]})
                if i not in measured:
                    stats = info.get("result", {}).get("statistics", {})
                    measured[i] = {"plain": reference.measure(pixels), "denoised": reference.measure(denoised),
                                   "statistics": stats.get(method, {}) if isinstance(stats, dict) else {}}
                log(f"round {round_number + 1}: {run_label(method, values):32s} {seconds:6.2f} s "
                    f"(+{dn_seconds:.2f} s denoising)  rel RMSE {measured[i]['plain']['rel_rmse']:.4f} → "
                    f"{measured[i]['denoised']['rel_rmse']:.4f}")
        entries = []
        for i, (curve, method, values) in enumerate(runs):
            t = timings[i]
            best = min(t, key=lambda r: r["seconds"])
            seconds = [r["seconds"] for r in t]
            entries.append({"curve": curve, "method": method, "settings": values, "label": run_label(method, values),
                            "seconds": best["seconds"], "denoise_seconds": min(r["denoise_seconds"] for r in t),
                            "cpu_seconds": min(r["cpu_seconds"] for r in t),
                            "denoise_cpu_seconds": min(r["denoise_cpu_seconds"] for r in t),
                            "round_cpu_seconds": [r["cpu_seconds"] for r in t], "round_seconds": seconds,
                            "spread": (max(seconds) - min(seconds)) / min(seconds),
                            "foreign_cpu": best["foreign_cpu"], **measured[i]})
        results["runs"] = entries
        results["targets"] = judge(entries, cycles_target, args.rounds)
        results["targets_matched"] = judge(entries, cycles_target, args.rounds, prefix="matched_")
        results["targets_cpu"] = judge(entries, cycles_target, args.rounds, time="cpu_seconds")
        results["targets_matched_cpu"] = judge(entries, cycles_target, args.rounds, prefix="matched_",
                                               time="cpu_seconds")
    finally:
        shutil.rmtree(work_dir, ignore_errors=True)
    return results


def judge(entries, cycles_target, rounds, prefix="", time="seconds"):
    """The targets, judged on the metrics named prefix + rel_rmse / blurred_rel_rmse / bias,
    and on wall seconds or (time='cpu_seconds') CPU seconds."""
    targets = {}
    denoise_time = "denoise_seconds" if time == "seconds" else "denoise_cpu_seconds"
    rounds_key = "round_seconds" if time == "seconds" else "round_cpu_seconds"
    key, blurred_key, bias_key = f"{prefix}rel_rmse", f"{prefix}blurred_rel_rmse", f"{prefix}bias"
    error = cycles_target[key]
    for curve in dict.fromkeys(e["curve"] for e in entries):
        mine = [e for e in entries if e["curve"] == curve]
        points = [{**e["denoised"], "seconds": e[time] + e[denoise_time], "label": e["label"]} for e in mine]
        seconds, how = front_time(points, key, error)
        # The structured error of the first run (fastest first) that reaches the error.
        reaching = next((p for p in sorted(points, key=lambda p: p["seconds"]) if p[key] <= error), None)
        entry = {"error": error, "seconds": seconds, "how": how, "cycles_seconds": cycles_target[time],
                 "target": TARGET_DENOISED_VS_CYCLES, "time": time}
        if seconds is not None:
            entry["speedup_vs_cycles"] = cycles_target[time] / seconds
        if reaching is not None:
            entry["run_reaching"] = {k: reaching[k] for k in ("label", "seconds", key, blurred_key, bias_key)}
            entry["structured_ok"] = (reaching[blurred_key] <= BLURRED_LIMIT and abs(reaching[bias_key]) <= BIAS_LIMIT)
        entry["met"] = bool(seconds is not None and entry["speedup_vs_cycles"] >= TARGET_DENOISED_VS_CYCLES
                            and entry.get("structured_ok", False))
        targets[f"denoised {curve} vs Cycles {cycles_target['samples']} spp"] = entry
    brute = [e for e in entries if e["method"] == "brute"]
    anchor = next((e for e in brute if e["settings"].get("samples") == IC_ANCHOR_SAMPLES), None)
    ic = [e for e in entries if e["method"] == "ic"]
    if anchor is not None and ic:
        points = [{**e["plain"], "seconds": e[time]} for e in ic]
        seconds, how = front_time(points, key, anchor["plain"][key])
        entry = {"error": anchor["plain"][key], "brute_seconds": anchor[time], "ic_seconds": seconds,
                 "how": how, "target": TARGET_IC_VS_BRUTE, "time": time}
        entry["speedup"] = None if seconds is None else anchor[time] / seconds
        # The spread of the ratio over rounds: each round's brute time over the ic runs'
        # times of the same round, at the fastest ic run that reaches the error.
        reach = [e for e in ic if e["plain"][key] <= anchor["plain"][key]]
        if reach:
            fastest = min(reach, key=lambda e: e[time])
            ratios = [b / r for b, r in zip(anchor[rounds_key], fastest[rounds_key])]
            entry["round_ratios_of_reaching_run"] = {"run": fastest["label"], "ratios": ratios}
        entry["met"] = bool(entry["speedup"] is not None and entry["speedup"] >= TARGET_IC_VS_BRUTE)
        targets[f"ic vs brute at brute {IC_ANCHOR_SAMPLES} spp, not denoised"] = entry
    return targets


# --------------------------------------------------------------------------- output

def print_table(results):
    print(f"{'run':<36} {'seconds':>8} {'spread':>7} {'rel RMSE':>9} {'blurred':>8} {'bias':>7} "
          f"{'contact':>8} {'c.blur':>7} | {'+denoise s':>10} {'rel RMSE':>9} {'blurred':>8} {'bias':>7} "
          f"{'contact':>8} {'c.blur':>7}")
    for c in results["cycles"]:
        d = c["denoised"]
        print(f"{'Cycles ' + str(c['samples']) + ' spp (CPU ' + format(c['cpu_seconds'], '.1f') + ' s)':<36} "
              f"{c['seconds']:8.2f} {'':>7} {c['rel_rmse']:9.4f} "
              f"{c['blurred_rel_rmse']:8.4f} {c['bias'] * 100:6.2f}% {c['contact_rel_rmse']:8.4f} "
              f"{c['contact_blurred_rel_rmse']:7.4f} | {d['seconds']:10.2f} {d['rel_rmse']:9.4f} "
              f"{d['blurred_rel_rmse']:8.4f} {d['bias'] * 100:6.2f}% {d['contact_rel_rmse']:8.4f} "
              f"{d['contact_blurred_rel_rmse']:7.4f}")
    t = results["cycles_target"]
    print(f"{'Cycles ' + str(t['samples']) + ' spp (extrapolated)':<36} {t['seconds']:8.1f} {'':>7} "
          f"{t['rel_rmse']:9.4f}   (error exponent measured {t['measured_error_exponent']:.2f}, 0.5 assumed)")
    for e in results["runs"]:
        p, d = e["plain"], e["denoised"]
        print(f"{e['label'] + ' (CPU ' + format(e['cpu_seconds'], '.1f') + ' s)':<36} {e['seconds']:8.2f} "
              f"{e['spread'] * 100:6.0f}% {p['rel_rmse']:9.4f} "
              f"{p['blurred_rel_rmse']:8.4f} {p['bias'] * 100:6.2f}% {p['contact_rel_rmse']:8.4f} "
              f"{p['contact_blurred_rel_rmse']:7.4f} | {e['seconds'] + e['denoise_seconds']:10.2f} "
              f"{d['rel_rmse']:9.4f} {d['blurred_rel_rmse']:8.4f} {d['bias'] * 100:6.2f}% "
              f"{d['contact_rel_rmse']:8.4f} {d['contact_blurred_rel_rmse']:7.4f}")
    print(f"(reference: Cycles 2 × {results['settings']['reference_samples_per_half']} spp, its own noise "
          f"{results['reference']['noise_rel']:.4f} relative, removed from every error; spread: (slowest − "
          f"fastest) / fastest over {results['settings']['rounds']} interleaved rounds)")
    print(f"without the {results.get('mismatched_texels', 0)} mismatched texels (matched rel RMSE, blurred, bias):")
    for c in results["cycles"]:
        print(f"  Cycles {c['samples']:5d} spp  {c['matched_rel_rmse']:.4f} {c['matched_blurred_rel_rmse']:.4f} "
              f"{c['matched_bias'] * 100:+.2f}%  | +OIDN {c['denoised']['matched_rel_rmse']:.4f}")
    for e in results["runs"]:
        p, d = e["plain"], e["denoised"]
        print(f"  {e['label']:<34} {p['matched_rel_rmse']:.4f} {p['matched_blurred_rel_rmse']:.4f} "
              f"{p['matched_bias'] * 100:+.2f}%  | denoised {d['matched_rel_rmse']:.4f} "
              f"{d['matched_blurred_rel_rmse']:.4f} {d['matched_bias'] * 100:+.2f}%")
    for name, t in results["targets"].items():
        print(f"target {name}: {json.dumps(t, default=str)}")
    for group, words in (("targets_matched", "matched texels"), ("targets_cpu", "CPU time"),
                         ("targets_matched_cpu", "matched texels, CPU time")):
        for name, t in results.get(group, {}).items():
            print(f"target ({words}) {name}: {json.dumps(t, default=str)}")


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(14, 6))
    t = results["cycles_target"]
    for ax, prefix, words in ((axes[0], "", "every texel"),
                              (axes[1], "matched_", f"without the {results.get('mismatched_texels', 0)} mismatched "
                                                    "texels")):
        key = f"{prefix}rel_rmse"
        c = results["cycles"]
        ax.plot([r["seconds"] for r in c], [r[key] for r in c], "k--o", label="Cycles")
        ax.plot([r["denoised"]["seconds"] for r in c], [r["denoised"][key] for r in c], "k:s",
                label="Cycles + the same OIDN post-process")
        ax.plot([t["seconds"]], [t[key]], "kx", markersize=10, label="Cycles 1024 spp (extrapolated)")
        for curve, colour in (("brute", "C0"), ("ic", "C1")):
            runs = [e for e in results["runs"] if e["curve"] == curve]
            if not runs:
                continue
            ax.plot([e["seconds"] for e in runs], [e["plain"][key] for e in runs], "-o", color=colour,
                    label=f"gibake {curve}")
            ax.plot([e["seconds"] + e["denoise_seconds"] for e in runs], [e["denoised"][key] for e in runs],
                    "-s", color=colour, alpha=0.6, label=f"gibake {curve}, denoised")
        ax.axhline(t[key], color="grey", linestyle="-.", linewidth=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"wall seconds ({results['settings']['threads']} threads)")
        ax.set_ylabel("relative RMSE vs Cycles (reference noise removed)")
        ax.grid(True, which="both", alpha=0.3)
        s = results["settings"]
        ax.set_title(f"{s['scene']}, full light, {s['bounces']} bounces, {s['resolution']}²: {words}")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m gibake.bench.full_light_bench", description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=os.path.join(ROOT, "bench", "results"))
    parser.add_argument("--resolution", type=int, default=RESOLUTION)
    parser.add_argument("--reference-samples", type=int, default=REFERENCE_SAMPLES)
    parser.add_argument("--cycles-samples", type=int, nargs="+", default=list(CYCLES_SAMPLES))
    parser.add_argument("--rounds", type=int, default=ROUNDS)
    parser.add_argument("--threads", type=int, default=THREADS)
    parser.add_argument("--quick", action="store_true", help="development only: two runs, one round")
    parser.add_argument("--replot", action="store_true", help="only redraw the table and plot from the JSON")
    args = parser.parse_args(argv)
    stem = "full_light_bench" if args.resolution == RESOLUTION else f"full_light_bench_{args.resolution}"
    if args.replot:
        with open(os.path.join(args.out, f"{stem}.json"), encoding="utf-8") as f:
            results = json.load(f)
        plot(results, os.path.join(args.out, f"{stem}.png"))
        print_table(results)
        return 0
    if args.quick:
        args.rounds, args.cycles_samples = 1, [4, 16]
        args.reference_samples = min(args.reference_samples, 32)
    os.makedirs(args.out, exist_ok=True)
    started = time.perf_counter()
    results = bench(args)
    results["bench_seconds"] = time.perf_counter() - started
    with open(os.path.join(args.out, f"{stem}.json"), "w", encoding="utf-8") as f:
        json.dump(results, f, indent=2, ensure_ascii=False, default=str)
    plot(results, os.path.join(args.out, f"{stem}.png"))
    print_table(results)
    print(f"\nfull-light bench took {results['bench_seconds']:.0f} s; wrote {args.out}/{stem}.json and .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
