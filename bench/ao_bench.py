"""AO benchmark: gibake vs Cycles, time against error, on the sample scenes.

    python -m gibake.bench.ao_bench --out bench/results        (what `make bench` runs)

Per scene in sample_blends/:
1. A temporary copy of the .blend gets gibake's own xatlas unwrap stored as UV map 'GIBake'
   (one gibake run with --save), so both bakers bake onto the same texels.
2. gibake runs (the CLI, in process, on the loaded file: export + bake + write) at each
   sample count with `--uv-map GIBake --margin 0`; wall time of the whole call.
3. Raw embreex rate: as many bounded occlusion rays as gibake traced, from the same texel
   positions along cosine directions, on the same 2-thread pool layout, timing only the
   `EmbreeScene.run` calls.  gibake's rays/s as a fraction of it measures its overhead.
4. Profile of core.ao.ao_brute_force (thread CPU time per phase: direction generation,
   rotation to world, tracing, the rest), by wrapping the functions it calls.
5. Cycles AO bakes (`bpy.ops.object.bake(type='AO')`, adaptive sampling off, margin 0) at
   the same sample counts; wall time of the operator.
6. The converged reference: two Cycles bakes of REFERENCE_SAMPLES each with different seeds
   (none equal to the runs' seed, so no run shares sample sequences with it), averaged.
   Their difference estimates the reference's own noise, reported as a noise floor.
7. Error over texels covered by both bakers (alpha == 1 in gibake's and Cycles' images):
   RMSE and relMSE = mean((x − y)² / (y² + 0.01)) (REFERENCE.md §4).

Outputs: a table on stdout, <out>/ao_bench.json and <out>/ao_bench.png (log–log error vs
seconds, one line per method per scene).
"""

import argparse
import contextlib
import ctypes
import json
import math
import os
import platform
import shutil
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE_DIR = os.path.join(ROOT, "sample_blends")
SCENES = ("courtyard", "room")
SAMPLES = (16, 64, 256, 1024)
RESOLUTION = 128
# Each of the two reference halves; the reference is their mean (2 × this many samples).
REFERENCE_SAMPLES = 2048
REFERENCE_SEEDS = (7001, 7002)
RUN_SEED = 0
UV_MAP = "GIBake"
# Padding (texels) between charts of the shared unwrap, so no texel is claimed by two charts.
UNWRAP_PADDING = 2
# Raw embreex test: rays pre-generated once (untimed) and cycled through until the count
# gibake traced is reached; batches of the same size gibake's tracer uses.
RAW_POOL_RAYS = 1 << 22
RAW_BATCH_RAYS = 65536
RAW_BLOCK_TEXELS = 256
PROFILE_SAMPLES = 1024
TARGET_RAW_FRACTION = 0.85
TARGET_SPEEDUP = 3.0


# --------------------------------------------------------------------------- utilities

@contextlib.contextmanager
def quiet_stdout(enabled=True):
    """Silence C-level stdout (Blender's 'Info: ...' and 'Read blend' lines) for a block."""
    if not enabled:
        yield
        return
    sys.stdout.flush()
    libc = ctypes.CDLL(None)
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        yield
    finally:
        libc.fflush(None)
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def log(message):
    print(f"[ao_bench {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def open_blend(path):
    import bpy

    with quiet_stdout():
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path), load_ui=False)


def errors(values, reference, mask):
    """(RMSE, relMSE) of values vs reference over mask."""
    x = values[mask].astype(np.float64)
    y = reference[mask].astype(np.float64)
    d2 = (x - y) ** 2
    return float(math.sqrt(d2.mean())), float(np.mean(d2 / (y * y + 0.01)))


def stacked(pixels_by_name, names):
    """Concatenate per-object (h, w, 4) images into (value (n,), alpha (n,)) arrays."""
    value = np.concatenate([pixels_by_name[n][..., 0].reshape(-1) for n in names])
    alpha = np.concatenate([pixels_by_name[n][..., 3].reshape(-1) for n in names])
    return value.astype(np.float32), alpha.astype(np.float32)


def time_at_error(times, errs, error):
    """Time a method needs for `error`, on its piecewise-linear log–log (time, error) curve.

    Returns (seconds, extrapolated: bool).  Outside the measured range the nearest end
    segment is extended.
    """
    le = np.log(np.asarray(errs, dtype=np.float64))
    lt = np.log(np.asarray(times, dtype=np.float64))
    order = np.argsort(le)
    le, lt = le[order], lt[order]
    x = math.log(error)
    if le[0] <= x <= le[-1]:
        return float(math.exp(np.interp(x, le, lt))), False
    i0, i1 = (0, 1) if x < le[0] else (len(le) - 2, len(le) - 1)
    slope = (lt[i1] - lt[i0]) / (le[i1] - le[i0]) if le[i1] != le[i0] else 0.0
    return float(math.exp(lt[i0] + slope * (x - le[i0]))), True


# --------------------------------------------------------------------------- scene prep

def prepare_scene(source, work_dir):
    """Copy the .blend and store gibake's xatlas unwrap in it as UV map 'GIBake'."""
    import bpy

    from gibake.addon import cli
    from gibake.addon.export import resolve_targets

    path = os.path.join(work_dir, os.path.basename(source))
    shutil.copyfile(source, path)
    open_blend(path)
    with quiet_stdout():
        rc = cli.run(["bake", "--resolution", str(RESOLUTION), "--samples", "1",
                      "--margin", str(UNWRAP_PADDING), "--save", "--quiet",
                      "--out", os.path.join(work_dir, "unwrap_out")], with_scene=False)
    if rc != 0:
        raise RuntimeError(f"gibake unwrap run failed on {source} (exit {rc})")
    open_blend(path)
    targets = resolve_targets(bpy.context)
    missing = [o.name for o in targets if o.data.uv_layers.get(UV_MAP) is None]
    if missing:
        raise RuntimeError(f"UV map '{UV_MAP}' not stored on {missing} (modifiers changing topology?)")
    return path, [o.name for o in targets]


# --------------------------------------------------------------------------- gibake

def gibake_run(samples, out_dir, threads):
    """One CLI bake in process on the loaded file.  Returns (run dict, pixels by name)."""
    from gibake.addon import cli
    from gibake.core.images import read_image

    shutil.rmtree(out_dir, ignore_errors=True)
    argv = ["bake", "--uv-map", UV_MAP, "--margin", "0", "--resolution", str(RESOLUTION),
            "--samples", str(samples), "--seed", str(RUN_SEED), "--threads", str(threads),
            "--out", out_dir, "--quiet"]
    start = time.perf_counter()
    rc = cli.run(argv, with_scene=False)
    wall = time.perf_counter() - start
    if rc != 0:
        raise RuntimeError(f"gibake exited {rc}: {' '.join(argv)}")
    with open(os.path.join(out_dir, "report.json"), encoding="utf-8") as f:
        report = json.load(f)
    pixels = {o["name"]: read_image(os.path.join(out_dir, o["file"])) for o in report["objects"]}
    run = {
        "method": "gibake",
        "samples": samples,
        "seconds": wall,
        "report_seconds": report["seconds"],
        "stages": report["stages"],
        "rays": int(report["rays"]),
        "rays_per_second": report["rays"] / wall,
        "trace_rays_per_second": report["rays"] / max(report["stages"]["trace"], 1e-9),
        "ao_distance": report["settings"]["ao_distance"],
    }
    return run, pixels


def texel_surfaces():
    """Export the loaded scene like gibake does; (geometry, [TexelSurface per target])."""
    import bpy

    from gibake.addon.export import export_scene, resolve_targets
    from gibake.core.geometry import build_scene_geometry
    from gibake.core.texels import rasterize_texels, texel_surface

    targets = resolve_targets(bpy.context)
    instances, exported = export_scene(bpy.context, targets, UV_MAP)
    geometry = build_scene_geometry(instances)
    surfaces = []
    for target in exported:
        index = target.instance_index
        inst = geometry.instances[index]
        kept = geometry.kept_local_triangles[index]
        texels = rasterize_texels(np.asarray(inst.corner_uvs)[kept], RESOLUTION, RESOLUTION)
        start, _ = geometry.instance_triangle_ranges[index]
        surfaces.append(texel_surface(texels, geometry, start))
    return geometry, surfaces


def _frames(normals):
    """Orthonormal tangent frames (Duff et al. 2017) for (n, 3) unit normals."""
    nx, ny, nz = normals[:, 0], normals[:, 1], normals[:, 2]
    sign = np.where(nz >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    t = np.stack([1.0 + sign * nx * nx * a, sign * b, -sign * nx], axis=-1)
    s = np.stack([b, sign + ny * ny * a, -ny], axis=-1)
    return t, s


def raw_ray_pool(surfaces, samples, rng):
    """Up to RAW_POOL_RAYS occlusion rays: `samples` cosine directions per texel, texel-major
    (the order gibake traces them), from blocks of texels spread over every target.

    Rays below the geometric surface are dropped, as gibake does.  Returns (origins,
    directions) float32 contiguous.
    """
    from gibake.core.ray_offset import offset_ray_origin

    pos = np.concatenate([s.positions for s in surfaces])
    shading = np.concatenate([s.shading_normals for s in surfaces]).astype(np.float64)
    geometric = np.concatenate([s.geometric_normals for s in surfaces])
    origins_all = offset_ray_origin(pos, geometric)
    count = len(pos)
    want = max(1, min(count, RAW_POOL_RAYS // samples))
    if want >= count:
        chosen = np.arange(count)
    else:
        blocks = max(1, want // RAW_BLOCK_TEXELS)
        per = want // blocks
        starts = np.linspace(0, count - per, blocks).astype(np.int64)
        chosen = np.unique((starts[:, None] + np.arange(per)[None, :]).reshape(-1))
    n = shading[chosen]
    t, s = _frames(n)
    u1 = rng.random((len(chosen), samples))
    u2 = rng.random((len(chosen), samples))
    r = np.sqrt(u1)
    phi = 2.0 * math.pi * u2
    x, y, z = r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0.0, 1.0 - u1))
    d = x[..., None] * t[:, None, :] + y[..., None] * s[:, None, :] + z[..., None] * n[:, None, :]
    above = np.einsum("nsk,nk->ns", d, geometric[chosen].astype(np.float64)) > 0.0
    o = np.broadcast_to(origins_all[chosen][:, None, :], d.shape)[above]
    return np.ascontiguousarray(o, dtype=np.float32), np.ascontiguousarray(d[above], dtype=np.float32)


class RawEmbree:
    """embreex directly: one EmbreeScene, a thread pool, pre-cut contiguous batches."""

    def __init__(self, geometry, threads):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self.scene = rtcore_scene.EmbreeScene()
        self.mesh = TriangleMesh(self.scene, np.ascontiguousarray(geometry.vertices, np.float32),
                                 np.ascontiguousarray(geometry.triangles, np.int32))
        probe = np.zeros((1, 3), np.float32)
        self.scene.run(probe, probe + np.float32(1.0), dists=np.float32(0.0), query="OCCLUDED")
        self.threads = threads
        self.pool = ThreadPoolExecutor(threads)

    def close(self):
        self.pool.shutdown(wait=True)

    def rate(self, origins, directions, distance, ray_count):
        """Trace ray_count rays (cycling through the given pool); returns (seconds, hits)."""
        pool_size = len(origins)
        tfar = np.full(pool_size, np.float32(distance), dtype=np.float32)
        batches = [(origins[s:s + RAW_BATCH_RAYS], directions[s:s + RAW_BATCH_RAYS],
                    tfar[s:s + RAW_BATCH_RAYS]) for s in range(0, pool_size, RAW_BATCH_RAYS)]
        work, left, i = [], int(ray_count), 0
        while left > 0:
            o, d, f = batches[i % len(batches)]
            if len(o) > left:
                o, d, f = o[:left], d[:left], f[:left]
            work.append((o, d, f))
            left -= len(o)
            i += 1

        def trace(batch):
            o, d, f = batch
            return int(np.count_nonzero(self.scene.run(o, d, dists=f, query="OCCLUDED") != -1))

        list(self.pool.map(trace, work[: self.threads]))  # warm the threads, untimed
        start = time.perf_counter()
        hits = sum(self.pool.map(trace, work))
        return time.perf_counter() - start, hits


class _ProfilingTracer:
    """Wraps a core.tracer.Tracer to time, per thread (CPU time), the work items of
    ao_brute_force and the occlusion queries inside them."""

    def __init__(self, tracer, totals, lock):
        self._tracer = tracer
        self._totals = totals
        self._lock = lock
        self.threads = tracer.threads

    def _add(self, key, seconds):
        with self._lock:
            self._totals[key] = self._totals.get(key, 0.0) + seconds

    def map_in_order(self, func, items):
        def timed(item):
            start = time.thread_time()
            try:
                return func(item)
            finally:
                self._add("work_items", time.thread_time() - start)

        return self._tracer.map_in_order(timed, items)

    def occluded(self, *args, **kwargs):
        start = time.thread_time()
        try:
            return self._tracer.occluded(*args, **kwargs)
        finally:
            self._add("trace", time.thread_time() - start)


def profile_ao(geometry, surfaces, samples, distance, threads):
    """Thread CPU seconds per phase of core.ao.ao_brute_force over every target.

    Phases: one per core.sampling function that core.ao calls (direction generation),
    'trace' (Tracer.occluded), 'other' (the rest of each work item: the above-surface test,
    origin repeat/broadcast and gathers, the mean).  Contact rays are left out.
    """
    from gibake.core import ao as ao_module
    from gibake.core.tracer import Tracer

    totals, lock = {}, threading.Lock()
    patched = {}

    def wrap(name, key):
        original = getattr(ao_module, name)
        patched[name] = original

        def timed(*args, **kwargs):
            start = time.thread_time()
            try:
                return original(*args, **kwargs)
            finally:
                with lock:
                    totals[key] = totals.get(key, 0.0) + time.thread_time() - start

        setattr(ao_module, name, timed)

    # Every sampling function the module imported (names change as core evolves).
    sampling_names = sorted(
        name for name, obj in vars(ao_module).items()
        if callable(obj) and getattr(obj, "__module__", "").endswith("core.sampling")
    )
    for name in sampling_names:
        wrap(name, name)
    tracer = Tracer(geometry.vertices, geometry.triangles, threads)
    try:
        proxy = _ProfilingTracer(tracer, totals, lock)
        start = time.perf_counter()
        for order, surface in enumerate(surfaces):
            ao_module.ao_brute_force(proxy, surface, samples, distance, RUN_SEED, stream=order)
        wall = time.perf_counter() - start
    finally:
        for name, original in patched.items():
            setattr(ao_module, name, original)
        rays = tracer.rays_traced
        tracer.close()
    items = totals.get("work_items", 0.0)
    phases = {k: totals.get(k, 0.0) for k in sampling_names + ["trace"]}
    phases["other"] = max(0.0, items - sum(phases.values()))
    return {
        "samples": samples,
        "wall_seconds": wall,
        "threads": threads,
        "rays": int(rays),
        "rays_per_second": rays / wall,
        "cpu_seconds": phases,
        "cpu_seconds_total": items,
        "cpu_share": {k: v / items for k, v in phases.items()} if items else {},
        # CPU busy in work items / (wall × threads): < 1 means threads idle or waiting on the GIL.
        "parallel_efficiency": items / (wall * threads) if wall > 0 else 0.0,
    }


# --------------------------------------------------------------------------- Cycles

def setup_cycles(target_names, threads):
    """Float RGBA bake images (alpha 0) as the active node of every material of each target,
    read through a UV Map node on 'GIBake'.  Materials are copied per object (a shared
    material would make two objects bake into one image); objects without one get one."""
    import bpy

    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    cycles = scene.cycles
    cycles.device = "CPU"
    cycles.use_adaptive_sampling = False
    cycles.use_denoising = False
    scene.render.threads_mode = "FIXED"
    scene.render.threads = threads
    scene.render.bake.target = "IMAGE_TEXTURES"
    scene.render.bake.margin = 0
    images = {}
    for name in target_names:
        obj = bpy.data.objects[name]
        image = bpy.data.images.new(f"aobench_{name}", RESOLUTION, RESOLUTION, alpha=True, float_buffer=True)
        image.generated_color = (0.0, 0.0, 0.0, 0.0)
        images[name] = image
        if len(obj.material_slots) == 0:
            obj.data.materials.append(None)
        for slot in obj.material_slots:
            material = slot.material.copy() if slot.material is not None else bpy.data.materials.new(f"aobench_{name}")
            material.use_nodes = True
            nodes = material.node_tree.nodes
            tex = nodes.new("ShaderNodeTexImage")
            tex.image = image
            uv = nodes.new("ShaderNodeUVMap")
            uv.uv_map = UV_MAP
            material.node_tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
            for node in nodes:
                node.select = False
            tex.select = True
            nodes.active = tex
            slot.link = "OBJECT"
            slot.material = material
    return images


def cycles_bake(target_names, images, samples, seed):
    """One Cycles AO bake of every target.  Returns (seconds, pixels by name)."""
    import bpy

    scene = bpy.context.scene
    scene.cycles.samples = samples
    scene.cycles.seed = seed
    scene.cycles.use_animated_seed = False
    view_layer = bpy.context.view_layer
    for obj in view_layer.objects:
        obj.select_set(obj.name in images)
    view_layer.objects.active = bpy.data.objects[target_names[0]]
    start = time.perf_counter()
    with quiet_stdout():
        result = bpy.ops.object.bake(type="AO", margin=0, use_clear=True, uv_layer=UV_MAP,
                                     target="IMAGE_TEXTURES")
    seconds = time.perf_counter() - start
    if "FINISHED" not in result:
        raise RuntimeError(f"Cycles bake returned {result}")
    pixels = {}
    for name, image in images.items():
        buffer = np.empty(RESOLUTION * RESOLUTION * 4, dtype=np.float32)
        image.pixels.foreach_get(buffer)
        pixels[name] = buffer.reshape(RESOLUTION, RESOLUTION, 4)  # row 0 = v = 0, as gibake
    return seconds, pixels


# --------------------------------------------------------------------------- one scene

def bench_scene(name, work_dir, samples_list, reference_samples, threads):
    import bpy

    from gibake.addon.cli import scene_ao_distance

    source = os.path.join(SAMPLE_DIR, name + ".blend")
    log(f"{name}: storing the shared '{UV_MAP}' unwrap")
    path, targets = prepare_scene(source, work_dir)
    open_blend(path)
    distance = scene_ao_distance(bpy.context.scene)
    out = os.path.join(work_dir, "gibake_out")

    # gibake: a warm-up (first imports, first EXR write), then the timed runs.
    gibake_run(1, out, threads)
    gibake_runs, gibake_pixels = [], {}
    for s in samples_list:
        run, pixels = gibake_run(s, out, threads)
        gibake_runs.append(run)
        gibake_pixels[s] = pixels
        log(f"{name}: gibake {s:5d} spp  {run['seconds']:7.3f} s  {run['rays'] / 1e6:7.2f} Mrays")

    # Raw embreex on the same geometry and texels, as many rays as each gibake run.
    geometry, surfaces = texel_surfaces()
    raw = RawEmbree(geometry, threads)
    rng = np.random.default_rng(12345)
    try:
        for run in gibake_runs:
            o, d = raw_ray_pool(surfaces, run["samples"], rng)
            seconds, hits = raw.rate(o, d, run["ao_distance"], run["rays"])
            run["raw_embree_seconds"] = seconds
            run["raw_embree_rays_per_second"] = run["rays"] / seconds
            run["raw_fraction"] = run["rays_per_second"] / run["raw_embree_rays_per_second"]
            run["raw_fraction_trace_stage"] = run["trace_rays_per_second"] / run["raw_embree_rays_per_second"]
            run["raw_pool_rays"] = int(len(o))
            log(f"{name}: raw embreex {run['rays'] / 1e6:7.2f} Mrays in {seconds:6.3f} s "
                f"-> gibake at {run['raw_fraction'] * 100:5.1f}% of raw")
    finally:
        raw.close()
    profile = profile_ao(geometry, surfaces, PROFILE_SAMPLES, distance, threads)
    log(f"{name}: ao_brute_force profile at {PROFILE_SAMPLES} spp: "
        + ", ".join(f"{k} {v * 100:.0f}%" for k, v in profile["cpu_share"].items())
        + f", parallel efficiency {profile['parallel_efficiency'] * 100:.0f}%")

    # Cycles: warm-up, runs, then the reference halves.
    images = setup_cycles(targets, threads)
    cycles_bake(targets, images, 1, RUN_SEED)
    cycles_runs, cycles_pixels = [], {}
    for s in samples_list:
        seconds, pixels = cycles_bake(targets, images, s, RUN_SEED)
        cycles_runs.append({"method": "cycles", "samples": s, "seconds": seconds})
        cycles_pixels[s] = pixels
        log(f"{name}: cycles {s:5d} spp  {seconds:7.3f} s")
    halves, ref_seconds = [], []
    for seed in REFERENCE_SEEDS:
        seconds, pixels = cycles_bake(targets, images, reference_samples, seed)
        halves.append(pixels)
        ref_seconds.append(seconds)
        log(f"{name}: reference half seed {seed}: {reference_samples} spp  {seconds:7.3f} s")

    # Errors over texels both bakers cover.
    half_a, alpha_a = stacked(halves[0], targets)
    half_b, alpha_b = stacked(halves[1], targets)
    ref = 0.5 * (half_a + half_b)
    g_alpha = stacked(gibake_pixels[samples_list[0]], targets)[1]
    c_alpha = stacked(cycles_pixels[samples_list[0]], targets)[1]
    mask = (g_alpha == 1.0) & (alpha_a == 1.0) & (alpha_b == 1.0) & (c_alpha == 1.0)
    cycles_covered = int(np.count_nonzero(alpha_a == 1.0))
    gibake_covered = int(np.count_nonzero(g_alpha == 1.0))
    # Reference noise: var(mean of halves) ≈ (a − b)² / 4 per texel.
    half_var = (half_a[mask].astype(np.float64) - half_b[mask]) ** 2 / 4.0
    y = ref[mask].astype(np.float64)
    noise_rmse = float(math.sqrt(half_var.mean()))
    noise_relmse = float(np.mean(half_var / (y * y + 0.01)))

    for run in gibake_runs:
        value, alpha = stacked(gibake_pixels[run["samples"]], targets)
        run["rmse"], run["relmse"] = errors(value, ref, mask)
    for run in cycles_runs:
        value, alpha = stacked(cycles_pixels[run["samples"]], targets)
        run["rmse"], run["relmse"] = errors(value, ref, mask)
        # Cycles' AO pass traces one occlusion ray per sample per texel.
        run["rays"] = run["samples"] * cycles_covered
        run["rays_estimated"] = True
        run["rays_per_second"] = run["rays"] / run["seconds"]

    # Speed-up at equal error: Cycles' time at gibake's error on Cycles' log–log curve.
    c_times = [r["seconds"] for r in cycles_runs]
    speedups = []
    for run in gibake_runs:
        entry = {"samples": run["samples"], "gibake_seconds": run["seconds"]}
        for metric in ("rmse", "relmse"):
            t, extrapolated = time_at_error(c_times, [r[metric] for r in cycles_runs], run[metric])
            entry[f"cycles_seconds_at_equal_{metric}"] = t
            entry[f"speedup_{metric}"] = t / run["seconds"]
            entry[f"extrapolated_{metric}"] = extrapolated
        speedups.append(entry)

    return {
        "targets": targets,
        "ao_distance": distance,
        "triangles": int(geometry.triangle_count),
        "texels": {"gibake": gibake_covered, "cycles": cycles_covered, "compared": int(np.count_nonzero(mask))},
        "reference": {
            "samples_per_half": reference_samples,
            "seeds": list(REFERENCE_SEEDS),
            "effective_samples": reference_samples * len(REFERENCE_SEEDS),
            "seconds": ref_seconds,
            "noise_rmse": noise_rmse,
            "noise_relmse": noise_relmse,
        },
        "runs": gibake_runs + cycles_runs,
        "speedup": speedups,
        "profile": profile,
    }


# --------------------------------------------------------------------------- reporting

def print_table(results):
    header = f"{'scene':<10} {'method':<7} {'samples':>7} {'seconds':>9} {'Mrays/s':>9} {'RMSE':>9} {'relMSE':>10}"
    print(header)
    print("-" * len(header))
    for scene, data in results["scenes"].items():
        for run in data["runs"]:
            rate = run["rays_per_second"] / 1e6
            mark = "~" if run.get("rays_estimated") else " "
            print(f"{scene:<10} {run['method']:<7} {run['samples']:>7d} {run['seconds']:>9.3f} "
                  f"{mark}{rate:>8.2f} {run['rmse']:>9.5f} {run['relmse']:>10.3e}")
        ref = data["reference"]
        print(f"{scene:<10} {'ref':<7} {ref['effective_samples']:>7d} {sum(ref['seconds']):>9.3f} "
              f"{'':>9} {ref['noise_rmse']:>9.5f} {ref['noise_relmse']:>10.3e}  (reference noise floor)")
    print("(~ Cycles rays/s estimated as samples × covered texels / seconds)")
    print()
    print(f"{'scene':<10} {'samples':>7} {'gibake Mray/s':>13} {'raw embreex':>11} {'fraction':>9} "
          f"{'trace-stage':>11} {'speed-up@RMSE':>13} {'speed-up@relMSE':>15}")
    for scene, data in results["scenes"].items():
        runs = [r for r in data["runs"] if r["method"] == "gibake"]
        for run, sp in zip(runs, data["speedup"]):
            ex_r = "*" if sp["extrapolated_rmse"] else " "
            ex_m = "*" if sp["extrapolated_relmse"] else " "
            print(f"{scene:<10} {run['samples']:>7d} {run['rays_per_second'] / 1e6:>13.2f} "
                  f"{run['raw_embree_rays_per_second'] / 1e6:>11.2f} {run['raw_fraction'] * 100:>8.1f}% "
                  f"{run['raw_fraction_trace_stage'] * 100:>10.1f}% {sp['speedup_rmse']:>12.2f}×{ex_r}"
                  f"{sp['speedup_relmse']:>14.2f}×{ex_m}")
    print("(* extrapolated beyond Cycles' measured error range; trace-stage: rays / gibake's 'trace' stage seconds)")
    print()
    s = results["summary"]
    print(f"gibake rays/s vs raw embreex (runs ≥ 256 spp, end to end): {s['raw_fraction_min'] * 100:.1f}% min, "
          f"{s['raw_fraction_mean'] * 100:.1f}% mean  (target ≥ {TARGET_RAW_FRACTION * 100:.0f}%)")
    print(f"speed-up vs Cycles at equal RMSE: {s['speedup_rmse_geomean']:.2f}× geometric mean, "
          f"{s['speedup_rmse_min']:.2f}× min  (target ≥ {TARGET_SPEEDUP:.0f}×)")
    for scene, data in results["scenes"].items():
        p = data["profile"]
        print(f"{scene}: ao_brute_force at {p['samples']} spp: {p['rays_per_second'] / 1e6:.2f} Mrays/s; CPU share "
              + ", ".join(f"{k} {v * 100:.1f}%" for k, v in p["cpu_share"].items())
              + f"; parallel efficiency {p['parallel_efficiency'] * 100:.0f}%")


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.4))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    styles = {"gibake": ("-", "o"), "cycles": ("--", "s")}
    for ax, metric, label in ((axes[0], "rmse", "RMSE"), (axes[1], "relmse", "relMSE")):
        for i, (scene, data) in enumerate(results["scenes"].items()):
            colour = colours[i % len(colours)]
            for method in ("gibake", "cycles"):
                runs = [r for r in data["runs"] if r["method"] == method]
                line, marker = styles[method]
                xs = [r["seconds"] for r in runs]
                ys = [r[metric] for r in runs]
                ax.plot(xs, ys, line, marker=marker, color=colour, label=f"{scene} – {method}")
                for x, y, r in zip(xs, ys, runs):
                    ax.annotate(str(r["samples"]), (x, y), textcoords="offset points", xytext=(4, 4),
                                fontsize=7, color=colour)
            floor = data["reference"][f"noise_{metric}"]
            ax.axhline(floor, color=colour, linestyle=":", linewidth=1,
                       label=f"{scene} – reference noise ({data['reference']['effective_samples']} spp)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall seconds (2 threads)")
        ax.set_ylabel(f"{label} vs converged Cycles reference")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(f"AO {label} vs time (labels: samples/texel)")
    axes[0].legend(fontsize=8, loc="lower left")
    s = results["summary"]
    fig.suptitle(f"gibake vs Cycles AO bake, {RESOLUTION}² per object — speed-up at equal RMSE "
                 f"{s['speedup_rmse_geomean']:.1f}× (geomean); gibake at {s['raw_fraction_mean'] * 100:.0f}% "
                 f"of raw embreex rays/s", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summarize(results):
    fractions, speed_rmse, speed_rel = [], [], []
    for data in results["scenes"].values():
        for run in data["runs"]:
            if run["method"] == "gibake" and run["samples"] >= 256:
                fractions.append(run["raw_fraction"])
        for sp in data["speedup"]:
            speed_rmse.append(sp["speedup_rmse"])
            speed_rel.append(sp["speedup_relmse"])
    if not fractions:
        fractions = [r["raw_fraction"] for d in results["scenes"].values() for r in d["runs"] if r["method"] == "gibake"]
    geo = lambda v: float(math.exp(np.mean(np.log(v))))  # noqa: E731
    return {
        "raw_fraction_min": float(min(fractions)),
        "raw_fraction_mean": float(np.mean(fractions)),
        "raw_fraction_target": TARGET_RAW_FRACTION,
        "speedup_rmse_geomean": geo(speed_rmse),
        "speedup_rmse_min": float(min(speed_rmse)),
        "speedup_relmse_geomean": geo(speed_rel),
        "speedup_relmse_min": float(min(speed_rel)),
        "speedup_target": TARGET_SPEEDUP,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m gibake.bench.ao_bench", description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=os.path.join(ROOT, "bench", "results"), help="output folder")
    parser.add_argument("--scenes", nargs="+", default=list(SCENES), help="sample scene names")
    parser.add_argument("--samples", nargs="+", type=int, default=list(SAMPLES), help="samples per texel")
    parser.add_argument("--reference-samples", type=int, default=REFERENCE_SAMPLES,
                        help="Cycles samples of each of the two reference halves (default: %(default)s)")
    parser.add_argument("--threads", type=int, default=0, help="threads for both bakers (default: all cores)")
    parser.add_argument("--keep-temp", action="store_true", help="keep the temporary .blend copies and images")
    args = parser.parse_args(argv)

    threads = args.threads or (os.cpu_count() or 1)
    samples_list = sorted(set(args.samples))
    if len(samples_list) < 2:
        parser.error("need at least two sample counts to draw a curve")
    os.makedirs(args.out, exist_ok=True)
    started = time.perf_counter()
    work_root = tempfile.mkdtemp(prefix="gibake_ao_bench_")
    # A private unwrap cache: results never depend on what an earlier run left in ~/.cache.
    os.environ["GIBAKE_CACHE_DIR"] = os.path.join(work_root, "unwrap-cache")
    import bpy

    results = {
        "settings": {
            "resolution": RESOLUTION,
            "samples": samples_list,
            "reference_samples_per_half": args.reference_samples,
            "reference_seeds": list(REFERENCE_SEEDS),
            "run_seed": RUN_SEED,
            "threads": threads,
            "uv_map": UV_MAP,
            "unwrap_padding": UNWRAP_PADDING,
            "profile_samples": PROFILE_SAMPLES,
        },
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "blender": bpy.app.version_string,
            "numpy": np.__version__,
        },
        "scenes": {},
    }
    try:
        for name in args.scenes:
            scene_dir = os.path.join(work_root, name)
            os.makedirs(scene_dir, exist_ok=True)
            results["scenes"][name] = bench_scene(name, scene_dir, samples_list, args.reference_samples, threads)
    finally:
        if args.keep_temp:
            log(f"temporary files kept in {work_root}")
        else:
            shutil.rmtree(work_root, ignore_errors=True)
    results["summary"] = summarize(results)
    results["bench_seconds"] = time.perf_counter() - started
    json_path = os.path.join(args.out, "ao_bench.json")
    with open(json_path, "w", encoding="utf-8") as f:
        json.dump(results, f, indent=2)
    png_path = os.path.join(args.out, "ao_bench.png")
    plot(results, png_path)
    print_table(results)
    print(f"\nbench took {results['bench_seconds']:.0f} s; wrote {json_path} and {png_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
