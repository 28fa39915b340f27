"""GI benchmark: gibake's full-light estimators vs Cycles' Diffuse bake, time against error.

    python -m gibake.bench.gi_bench --out bench/results        (what `make bench-gi` runs)

Per scene (built here from a sample layout, every surface a Diffuse BSDF, since Cycles'
Principled BSDF has a specular layer gibake does not model):
1. The scene is built (materials, lights, world, Cycles' Light Paths: BOUNCES diffuse
   bounces, no clamping), saved to a temporary .blend and given gibake's xatlas unwrap as UV
   map 'GIBake' (common.prepare_scene), so both bakers bake onto the same texels.
2. gibake, driven through core as the CLI drives it: addon.job.BakeJob exports the scene
   (geometry, lights, world), core.bake.bake bakes it with
   BakeSettings(lighting='full', method=m, samples=s, bounces=BOUNCES, ...); wall time of
   export + bake (no image writing).  One curve per entry of SWEEPS whose method is
   registered (core.estimator) and whose settings are BakeSettings fields at run time.
3. Cycles' Diffuse bake with Direct + Indirect and no Color (irradiance / π, the value
   gibake writes) at CYCLES_SAMPLES, adaptive sampling off, margin 0.
4. The reference: two Cycles bakes of REFERENCE_SAMPLES each with seeds no run uses,
   averaged (8× the samples of the largest compared run); their difference estimates its
   own noise, reported as a noise floor.  Cached in <out>/gi_reference/ under a key of the
   scene (its built geometry, UVs, materials and lights, the builder's code), resolution,
   bounces, samples, seeds and Blender version, so reruns skip it.
5. Over the texels every bake covers, per run: RMSE and relMSE = mean((x − y)² / (y² +
   0.01)) over texels and RGB channels (docs/algorithms.md), and the mean signed relative bias
   (Σx − Σy) / Σy.  The speed-up vs Cycles at equal error interpolates Cycles' log–log
   error-vs-time curve at the run's error.
6. Targets (issues 4 and 5): brute at least as fast as Cycles at equal RMSE; ic at least
   10× faster than brute and than Cycles at the RMSE brute reaches with 1024 samples;
   pbgi at its defaults at least 3× faster than brute at no more than brute's 256-sample
   RMSE (its own target is measured on indirect light against brute force's converged
   value by bench/pbgi_check.py; here it stands beside the others against Cycles).
7. Where the time goes: one untimed run per method with a stack sampler over all threads
   (share of samples per innermost gibake.core function).

Outputs: a table on stdout, <out>/gi_bench.json and <out>/gi_bench.png (log–log error vs
seconds, one curve per method per scene).
"""

import argparse
import dataclasses
import hashlib
import inspect
import json
import math
import os
import shutil
import sys
import tempfile
import threading
import time
from collections import Counter, namedtuple

import numpy as np

from gibake.bench import common
from gibake.bench.common import (IDLE_FOREIGN, ROOT, SAMPLE_DIR, UV_MAP, CpuMeter, IdleWaiter, Logger,
                                 errors, open_blend, quiet_stdout, stacked, time_at_error)

# 64² per object, not 128² as in the AO bench: path-traced full light costs Cycles ~14 ms
# per sample at 64² on these scenes on 2 cores, so the 8192-sample reference of both scenes
# alone takes ~4 minutes at 64² and would take ~16 at 128².
RESOLUTION = 64
BOUNCES = 3
CYCLES_SAMPLES = (16, 64, 256, 1024)
# Each of the two reference halves; the reference is their mean (2 × this many samples).
REFERENCE_SAMPLES = 4096
REFERENCE_SEEDS = (7001, 7002)
RUN_SEED = 0
# A timed run is repeated (fastest counts: another job on the 2 cores only slows a run
# down) while its repeats fit in this many seconds, at most REPEATS times.
REPEATS = 3
REPEAT_BUDGET = 4.0
# ... and once more, after waiting for the CPU, when the fastest saw other jobs and took at most this long.
DISTURBED_RETRY = 6.0
IDLE_WAIT_BUDGET = 20.0
# Targets.
TARGET_BRUTE_VS_CYCLES = 1.0
TARGET_IC = 10.0
IC_TARGET_BRUTE_SAMPLES = 1024
TARGET_PBGI = 3.0
PBGI_TARGET_BRUTE_SAMPLES = 256
# Untimed profiling run per method: this sweep point (the value nearest to it).
PROFILE_SAMPLES = 256
PROFILE_INTERVAL = 0.005

# One curve per sweep: label, method, fixed settings, the swept BakeSettings field and its
# values.  A sweep runs when its method is registered (core.estimator) and every setting it
# names is a BakeSettings field.
Sweep = namedtuple("Sweep", "label method fixed swept values")
SWEEPS = (
    Sweep("brute", "brute", {}, "samples", (16, 64, 256, 1024)),
    Sweep("path", "path", {}, "samples", (16, 64, 256, 1024)),
    # κ: larger means smaller records and more of them (the default is 2; Ward's accuracy
    # a = 0.1–0.25 corresponds to κ = 4–10 with radius scale 1).
    Sweep("ic κ", "ic", {"record_rays": 1024, "gradients": True}, "kappa", (1.0, 2.0, 4.0, 8.0)),
    Sweep("ic κ, no gradients", "ic", {"record_rays": 1024, "gradients": False}, "kappa", (1.0, 2.0, 4.0, 8.0)),
    Sweep("ic rays", "ic", {"kappa": 4.0, "gradients": True}, "record_rays", (256, 512, 1024, 2048)),
    Sweep("ic rays, no gradients", "ic", {"kappa": 4.0, "gradients": False}, "record_rays", (256, 512, 1024, 2048)),
    # ic keeps direct light per texel, at 128 footprint rays unless told: its noise floor.
    Sweep("ic direct rays", "ic", {"record_rays": 1024, "kappa": 4.0, "gradients": True}, "direct_samples",
          (512, 2048)),
    # PBGI's error is bias: the cut (how large a cluster may look) and the raster set it.
    Sweep("pbgi Ω", "pbgi", {}, "max_solid_angle", (0.3, 0.1, 0.03, 0.01)),
    Sweep("pbgi raster", "pbgi", {}, "raster_resolution", (6, 8, 12, 16)),
)
# --quick: development settings (minutes → seconds), never for numbers.
QUICK = {"cycles": (4, 16), "reference": 64, "values": 2}

log = Logger("gi_bench")
wait_for_idle = IdleWaiter(IDLE_WAIT_BUDGET, log)

# --------------------------------------------------------------------------- scenes

WHITE = (0.75, 0.75, 0.75)
SCENES = {
    # A closed Cornell-style room (sample_blends/room.blend: a 4 m cube with inward faces, a
    # tall and a short box) lit by one area light under the ceiling: red and green side
    # walls, no world (nothing enters), most surfaces see only bounced light.
    "cornell": {
        "layout": "room.blend",
        "world": None,
        "materials": {
            "Room": {"colour": WHITE, "faces": {"+x": (0.63, 0.065, 0.05), "-x": (0.14, 0.45, 0.091)}},
            "TallBox": {"colour": WHITE},
            "ShortBox": {"colour": WHITE},
        },
        "lights": [{"name": "Lamp", "type": "AREA", "location": (0.0, 0.0, 3.9), "rotation": (0.0, 0.0, 0.0),
                    "size": 1.0, "energy": 200.0, "colour": (1.0, 0.92, 0.8)}],
    },
    # The issue-14 room: the same closed room and light, its boxes replaced by a smooth
    # Suzanne resting on the floor (contact shadows, curved surfaces, many small charts).
    "suzanne_room": {
        "layout": "room.blend",
        "world": None,
        "remove": ["TallBox", "ShortBox"],
        "add": [{"name": "Suzanne", "primitive": "monkey", "location": (0.3, -0.2, 0.0), "size": 2.2,
                 "rotation": (0.0, 0.0, 0.5), "smooth": True}],
        "materials": {
            "Room": {"colour": WHITE, "faces": {"+x": (0.63, 0.065, 0.05), "-x": (0.14, 0.45, 0.091)}},
            "Suzanne": {"colour": (0.75, 0.7, 0.6)},
        },
        "lights": [{"name": "Lamp", "type": "AREA", "location": (0.0, 0.0, 3.9), "rotation": (0.0, 0.0, 0.0),
                    "size": 1.0, "energy": 200.0, "colour": (1.0, 0.92, 0.8)}],
    },
    # The open courtyard (sample_blends/courtyard.blend: ground, crate, block, ball, pillar,
    # arch) under a sun and a uniform blue sky.
    "courtyard": {
        "layout": "courtyard.blend",
        "world": (0.3, 0.4, 0.6),
        "materials": {
            "Ground": {"colour": (0.5, 0.48, 0.45)},
            "Crate": {"colour": (0.7, 0.45, 0.25)},
            "Block": {"colour": (0.3, 0.45, 0.7)},
            "Ball": {"colour": (0.8, 0.8, 0.8)},
            "Pillar": {"colour": (0.75, 0.7, 0.6)},
            "Arch": {"colour": (0.65, 0.3, 0.3)},
        },
        "lights": [{"name": "Sun", "type": "SUN", "location": (0.0, 0.0, 10.0), "rotation": (0.7, 0.2, 0.6),
                    "energy": 3.0, "angle": 0.05, "colour": (1.0, 0.95, 0.85)}],
    },
}
_AXES = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0), "+z": (2, 1.0), "-z": (2, -1.0)}


def _diffuse_material(name, colour):
    import bpy

    from ..addon.compat import use_nodes

    material = bpy.data.materials.new(name)
    use_nodes(material)
    tree = material.node_tree
    for node in list(tree.nodes):
        if node.type != "OUTPUT_MATERIAL":
            tree.nodes.remove(node)
    diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (*colour, 1.0)
    tree.links.new(diffuse.outputs["BSDF"], tree.nodes["Material Output"].inputs["Surface"])
    return material


def _add_object(scene, spec):
    """A primitive of the scene spec's 'add' list, resting on z = 0 (its lowest vertex)."""
    import bmesh
    import bpy

    mesh = bpy.data.meshes.new(spec["name"])
    bm = bmesh.new()
    if spec["primitive"] == "monkey":
        bmesh.ops.create_monkey(bm)
    else:
        raise ValueError(f"unknown primitive {spec['primitive']}")
    # Triangles only: the shared unwrap is stored as loop UVs, which cannot hold a quad
    # that xatlas split between charts, and Cycles would then bake other texels there.
    bmesh.ops.triangulate(bm, faces=bm.faces[:])
    bm.to_mesh(mesh)
    bm.free()
    if spec.get("smooth"):
        mesh.polygons.foreach_set("use_smooth", [True] * len(mesh.polygons))
    obj = bpy.data.objects.new(spec["name"], mesh)
    scene.collection.objects.link(obj)
    rx, ry, rz = spec["rotation"]
    # Suzanne faces −y; stood up (x by 90°) and turned about z.
    obj.rotation_euler = (rx + math.pi / 2 if spec["primitive"] == "monkey" else rx, ry, rz)
    obj.scale = (spec["size"] / 2.0,) * 3
    bpy.context.view_layer.update()
    lowest = min((obj.matrix_world @ v.co).z for v in mesh.vertices)
    x, y, z = spec["location"]
    obj.location = (x, y, z - lowest)
    return obj


def build_scene(name, work_dir, resolution, bounces=None):
    """The bench scene `name`: its layout .blend with Diffuse BSDF materials (per face where
    the spec says so, by face normal), objects removed and added as it says, its lights
    and world, Cycles' light paths set to `bounces` (default BOUNCES) diffuse bounces and
    no clamping; saved in work_dir with the shared unwrap.  Returns (path, target names)."""
    import bpy

    from ..addon.compat import use_nodes

    bounces = BOUNCES if bounces is None else bounces
    spec = SCENES[name]
    open_blend(os.path.join(SAMPLE_DIR, spec["layout"]))
    scene = bpy.context.scene
    for obj in [o for o in scene.objects if o.type == "LIGHT" or o.name in spec.get("remove", ())]:
        bpy.data.objects.remove(obj)
    for added in spec.get("add", ()):
        _add_object(scene, added)
    for obj_name, m in spec["materials"].items():
        mesh = bpy.data.objects[obj_name].data
        mesh.materials.clear()
        mesh.materials.append(_diffuse_material(f"{obj_name}_base", m["colour"]))
        indices = np.zeros(len(mesh.polygons), dtype=np.int32)
        if m.get("faces"):
            normals = np.empty(len(mesh.polygons) * 3, dtype=np.float32)
            mesh.polygons.foreach_get("normal", normals)
            normals = normals.reshape(-1, 3)
            for axis_name, colour in m["faces"].items():
                axis, sign = _AXES[axis_name]
                mesh.materials.append(_diffuse_material(f"{obj_name}_{axis_name}", colour))
                indices[normals[:, axis] * sign > 0.9] = len(mesh.materials) - 1
        mesh.polygons.foreach_set("material_index", indices)
    for light in spec["lights"]:
        data = bpy.data.lights.new(light["name"], light["type"])
        data.energy = light["energy"]
        data.color = light["colour"]
        if light["type"] == "AREA":
            data.shape = "SQUARE"
            data.size = light["size"]
        if light["type"] == "SUN":
            data.angle = light["angle"]
        obj = bpy.data.objects.new(light["name"], data)
        scene.collection.objects.link(obj)
        obj.location = light["location"]
        obj.rotation_euler = light["rotation"]
    if spec["world"] is None:
        scene.world = None
    else:
        world = bpy.data.worlds.new("BenchSky")
        use_nodes(world)
        background = world.node_tree.nodes["Background"]
        background.inputs["Color"].default_value = (*spec["world"], 1.0)
        background.inputs["Strength"].default_value = 1.0
        scene.world = world
    cycles = scene.cycles
    cycles.diffuse_bounces = bounces
    cycles.max_bounces = max(cycles.max_bounces, bounces)
    cycles.sample_clamp_direct = 0.0
    cycles.sample_clamp_indirect = 0.0
    path = os.path.join(work_dir, f"{name}.blend")
    with quiet_stdout():
        bpy.ops.wm.save_as_mainfile(filepath=path)
    return common.prepare_scene(path, work_dir, resolution)


def scene_key(name, targets, resolution, reference_samples, bounces=None):
    """Cache key of a scene's reference: what the Cycles bake of it depends on."""
    import bpy

    h = hashlib.sha256()
    h.update(json.dumps({"scene": SCENES[name], "resolution": resolution,
                         "bounces": BOUNCES if bounces is None else bounces,
                         **({"lighting": LIGHTING["name"]} if LIGHTING["name"] != "full" else {}),
                         "samples": reference_samples, "seeds": REFERENCE_SEEDS,
                         "blender": bpy.app.version_string}, sort_keys=True).encode())
    for func in (build_scene, _diffuse_material, common.setup_cycles, common.cycles_bake) + \
            ((_add_object,) if SCENES[name].get("add") else ()):
        h.update(inspect.getsource(func).encode())
    for target in sorted(targets):
        obj = bpy.data.objects[target]
        mesh = obj.data
        co = np.empty(len(mesh.vertices) * 3, np.float32)
        mesh.vertices.foreach_get("co", co)
        uv = np.empty(len(mesh.loops) * 2, np.float32)
        mesh.uv_layers[UV_MAP].data.foreach_get("uv", uv)
        material = np.empty(len(mesh.polygons), np.int32)
        mesh.polygons.foreach_get("material_index", material)
        h.update(target.encode())
        for array in (co, uv, material, np.array(obj.matrix_world, np.float64)):
            h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()[:16]


# --------------------------------------------------------------------------- gibake

def settings_fields():
    from gibake.core.settings import BakeSettings

    return {f.name for f in dataclasses.fields(BakeSettings)}


def active_sweeps(sweeps):
    """The sweeps core can run now, and why the others were left out."""
    from gibake.core.estimator import estimators

    methods = tuple(estimators())
    fields = settings_fields()
    active, skipped = [], []
    for sweep in sweeps:
        missing = sorted((set(sweep.fixed) | {sweep.swept}) - fields)
        if sweep.method not in methods:
            skipped.append((sweep.label, f"method '{sweep.method}' is not registered {methods}"))
        elif missing:
            skipped.append((sweep.label, f"BakeSettings has no {', '.join(missing)}"))
        else:
            active.append(sweep)
    return active, skipped


# What is baked: 'full' (direct + indirect, the default) or 'indirect' (--lighting): the
# irradiance cache's target is about indirect light, which it interpolates, while its
# direct light stays per texel like brute force's.
LIGHTING = {"name": "full", "passes": ("DIRECT", "INDIRECT")}
LIGHTING_PASSES = {"full": ("DIRECT", "INDIRECT"), "indirect": ("INDIRECT",)}


def make_settings(method, values, resolution, threads, bounces=None):
    from gibake.core.settings import BakeSettings

    base = {"lighting": LIGHTING["name"], "method": method, "bounces": BOUNCES if bounces is None else bounces,
            "resolution": resolution,
            "margin": 0, "seed": RUN_SEED, "threads": threads}
    return BakeSettings(**{**base, **values})


def gibake_once(settings, targets):
    """Export (addon.job.BakeJob, as the CLI does) + core.bake.bake: wall seconds of both.

    Returns (seconds, pixels by object name, info)."""
    import bpy

    from gibake.addon.compat import bake_footprint_width
    from gibake.addon.job import BakeJob
    from gibake.core.bake import bake

    with CpuMeter() as meter:
        job = BakeJob(bpy.context, settings, targets, UV_MAP)
        result = bake(job.geometry, job.target_indices, settings, resolutions=job.resolutions,
                      scene_lights=job.scene_lights, footprint_width=bake_footprint_width())
    stages = {k: v for k, v in result.timer.seconds.items() if v > 0.0}
    stages["export"] = job.result.timer.seconds.get("export", 0.0)
    pixels = {lm.name: lm.pixels for lm in result.lightmaps}
    info = {"rays": int(result.rays), "stages": stages, "foreign_cpu": meter.foreign, "cpu_seconds": meter.own,
            "warnings": list(job.result.log.warnings) + list(result.log.warnings)}
    # Whatever else core reports about a bake (irradiance-cache records, hit rate ...).
    extra = {k: v for k, v in vars(result).items()
             if k not in ("lightmaps", "rays", "timer", "log") and isinstance(v, (int, float, dict)) and v}
    if extra:
        info["result"] = extra
    return meter.seconds, pixels, info


def repeated(run_once):
    """Run `run_once()` → (seconds, pixels, info) once, then again while the repeats fit in
    REPEAT_BUDGET (at most REPEATS), and once more if the fastest shared the CPU with other
    jobs and took at most DISTURBED_RETRY; the fastest counts.  Returns (best, [seconds...])."""
    wait_for_idle()
    runs = [run_once()]
    while len(runs) < REPEATS and runs[0][0] * (len(runs) + 1) <= REPEAT_BUDGET:
        runs.append(run_once())
    best = min(runs, key=lambda r: r[0])
    if best[2]["foreign_cpu"] > IDLE_FOREIGN and best[0] <= DISTURBED_RETRY:
        wait_for_idle()
        runs.append(run_once())
        best = min(runs, key=lambda r: r[0])
    return best, [r[0] for r in runs]


class StackSampler:
    """Samples every other thread's Python stack each `interval` s: the innermost frame in
    gibake.core names the bucket ('module.function'); time inside C calls (Embree, numba)
    lands on the Python function that made the call.  Threads waiting (innermost frame in
    threading, queue or concurrent.futures: idle workers, a caller waiting on a pool) and
    threads outside gibake.core are not counted."""

    def __init__(self, interval=PROFILE_INTERVAL):
        self.interval = interval
        self.counts = Counter()
        self._stop = threading.Event()
        self._core = os.path.join(ROOT, "core") + os.sep

    _WAITING = (os.sep + "threading.py", os.sep + "queue.py", os.sep + "concurrent" + os.sep)

    def _bucket(self, frame):
        if frame is not None and frame.f_code.co_filename.endswith(self._WAITING[:2]) or \
                (frame is not None and self._WAITING[2] in frame.f_code.co_filename):
            return None  # a thread waiting for others (the caller of a pool's map)
        while frame is not None:
            path = frame.f_code.co_filename
            if path.startswith(self._core):
                module = os.path.splitext(path[len(self._core):])[0].replace(os.sep, ".")
                return f"{module}.{frame.f_code.co_name}"
            frame = frame.f_back
        return None

    def _loop(self):
        me = threading.get_ident()
        while not self._stop.wait(self.interval):
            for ident, frame in sys._current_frames().items():
                if ident != me:
                    bucket = self._bucket(frame)
                    if bucket is not None:
                        self.counts[bucket] += 1

    def __enter__(self):
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        return False

    def shares(self, top=8):
        total = sum(self.counts.values())
        if not total:
            return {}
        items = self.counts.most_common()
        out = {k: v / total for k, v in items[:top]}
        rest = sum(v for _, v in items[top:])
        if rest:
            out["(rest)"] = rest / total
        return out


def profile_method(sweep, settings_values, targets, resolution, threads):
    settings = make_settings(sweep.method, settings_values, resolution, threads)
    with StackSampler() as sampler:
        seconds, _, info = gibake_once(settings, targets)
    return {"curve": sweep.label, "settings": settings_values, "seconds": seconds,
            "samples_taken": sum(sampler.counts.values()), "share": sampler.shares(), "stages": info["stages"]}


# --------------------------------------------------------------------------- Cycles

def cycles_full(targets, images, samples, seed, repeats=1):
    return common.cycles_bake(targets, images, samples, seed, repeats, bake_type="DIFFUSE",
                              pass_filter=set(LIGHTING["passes"]))


def reference_bake(name, targets, images, reference_samples, cache_dir, key):
    """The two reference halves {name: (res, res, 4)} each, from the cache or baked now.
    Returns (halves, seconds per half, cached: bool)."""
    path = os.path.join(cache_dir, f"{name}-{key}.npz")
    if os.path.exists(path):
        try:
            with np.load(path) as data:
                halves = [{t: data[f"h{i}:{t}"] for t in targets} for i in range(len(REFERENCE_SEEDS))]
                seconds = [float(s) for s in data["seconds"]]
            log(f"{name}: reference from cache {os.path.relpath(path, ROOT)}")
            return halves, seconds, True
        except (KeyError, OSError, ValueError) as exc:
            log(f"{name}: cached reference unreadable ({exc}); baking it again")
    halves, seconds = [], []
    for seed in REFERENCE_SEEDS:
        s, pixels, _ = cycles_full(targets, images, reference_samples, seed)
        halves.append(pixels)
        seconds.append(s)
        log(f"{name}: reference half seed {seed}: {reference_samples} spp  {s:7.1f} s")
    os.makedirs(cache_dir, exist_ok=True)
    arrays = {f"h{i}:{t}": half[t] for i, half in enumerate(halves) for t in targets}
    tmp = path + ".tmp.npz"
    np.savez_compressed(tmp, seconds=np.array(seconds), **arrays)
    os.replace(tmp, path)
    return halves, seconds, False


# --------------------------------------------------------------------------- one scene

def sweep_values(sweep, quick):
    return sweep.values[: QUICK["values"]] if quick else sweep.values


def ray_setting(sweep):
    """The setting that counts a run's rays: rays per record for the cache, else per texel."""
    return "record_rays" if sweep.method == "ic" else "samples"


def point_settings(sweep, value):
    return {**sweep.fixed, sweep.swept: value}


def point_label(sweep, value):
    names = {"samples": "spp", "record_rays": "rays", "kappa": "κ", "direct_samples": "direct"}
    return f"{names.get(sweep.swept, sweep.swept)}={value:g}" if isinstance(value, float) else \
        f"{names.get(sweep.swept, sweep.swept)}={value}"


def measure(values, ref, mask):
    rmse, relmse = errors(values, ref, mask)
    x, y = values[mask].astype(np.float64), ref[mask].astype(np.float64)
    return {"rmse": rmse, "relmse": relmse, "bias": float((x.sum() - y.sum()) / y.sum())}


def bench_scene(name, work_dir, sweeps, resolution, cycles_samples, reference_samples, threads, cache_dir,
                quick, profile):
    log(f"{name}: building the scene and the shared '{UV_MAP}' unwrap")
    path, targets = build_scene(name, work_dir, resolution)
    open_blend(path)
    key = scene_key(name, targets, resolution, reference_samples)

    # gibake: a warm-up per method (imports, numba caches) at its first point, then every point.
    warnings = set()
    for method in dict.fromkeys(s.method for s in sweeps):
        sweep = next(s for s in sweeps if s.method == method)
        try:
            gibake_once(make_settings(method, point_settings(sweep, sweep.values[0]), resolution, threads), targets)
        except Exception:
            pass  # reported by the timed run below
    runs, pixels, failures, done = [], {}, [], {}
    for sweep in sweeps:
        for value in sweep_values(sweep, quick):
            values = point_settings(sweep, value)
            same = done.get((sweep.method, json.dumps(values, sort_keys=True)))
            if same is not None:  # a point two curves share (ic κ=1 at 1024 rays) runs once
                pixels[len(runs)] = pixels[same]
                runs.append({**runs[same], "curve": sweep.label, "label": point_label(sweep, value),
                             "shared_with": runs[same]["curve"]})
                continue
            try:
                settings = make_settings(sweep.method, values, resolution, threads)
                (seconds, pix, info), reps = repeated(lambda: gibake_once(settings, targets))
            except Exception as exc:  # core is evolving; one broken estimator must not sink the bench
                failures.append({"curve": sweep.label, "settings": values, "error": f"{type(exc).__name__}: {exc}"})
                log(f"{name}: {sweep.label} {point_label(sweep, value)} failed: {failures[-1]['error']}; "
                    "skipping the rest of this curve")
                break
            warnings.update(info["warnings"])
            run = {"curve": sweep.label, "method": sweep.method, "label": point_label(sweep, value),
                   "settings": values, "samples": int(getattr(settings, ray_setting(sweep))), "seconds": seconds,
                   "repeat_seconds": reps, "foreign_cpu": info["foreign_cpu"], "rays": info["rays"],
                   "stages": info["stages"], **({"result": info["result"]} if "result" in info else {})}
            done[(sweep.method, json.dumps(values, sort_keys=True))] = len(runs)
            pixels[len(runs)] = pix
            runs.append(run)
            log(f"{name}: {sweep.label:<22} {run['label']:<10} {seconds:8.2f} s  {info['rays'] / 1e6:7.1f} Mrays")
    for w in sorted(warnings):
        log(f"{name}: gibake warning: {w}")

    profiles = []
    if profile:
        for method in dict.fromkeys(s.method for s in sweeps):
            sweep = next(s for s in sweeps if s.method == method)
            value = min(sweep.values, key=lambda v: abs(math.log(v / PROFILE_SAMPLES)))
            value = value if sweep.swept == ray_setting(sweep) else sweep.values[len(sweep.values) // 2]
            try:
                p = profile_method(sweep, point_settings(sweep, value), targets, resolution, threads)
            except Exception as exc:  # core is evolving; a broken profile must not sink the bench
                p = {"curve": sweep.label, "error": f"{type(exc).__name__}: {exc}"}
            profiles.append(p)
            log(f"{name}: profile {sweep.label}: " + (p.get("error") or ", ".join(
                f"{k} {v * 100:.0f}%" for k, v in p["share"].items())))

    # Cycles: warm-up, runs, then the reference (cached).
    images = common.setup_cycles(targets, threads, resolution, prefix="gibench")
    cycles_full(targets, images, 1, RUN_SEED)
    cycles_runs, cycles_pixels = [], []
    for s in cycles_samples:
        (seconds, pix, info), reps = repeated(lambda: cycles_full(targets, images, s, RUN_SEED))
        cycles_runs.append({"curve": "cycles", "method": "cycles", "label": f"spp={s}", "samples": s,
                            "seconds": seconds, "repeat_seconds": reps, "foreign_cpu": info["foreign_cpu"]})
        cycles_pixels.append(pix)
        log(f"{name}: {'cycles':<22} {'spp=' + str(s):<10} {seconds:8.2f} s")
    halves, ref_seconds, cached = reference_bake(name, targets, images, reference_samples, cache_dir, key)

    # Errors over the texels every bake covers, RGB.
    half_a, alpha_a = stacked(halves[0], targets, 3)
    half_b, alpha_b = stacked(halves[1], targets, 3)
    ref = 0.5 * (half_a + half_b)
    mask = (alpha_a == 1.0) & (alpha_b == 1.0)
    for pix in list(pixels.values()) + cycles_pixels:
        mask &= stacked(pix, targets, 3)[1] == 1.0
    half_var = (half_a[mask].astype(np.float64) - half_b[mask]) ** 2 / 4.0
    y = ref[mask].astype(np.float64)
    noise = {"rmse": float(math.sqrt(half_var.mean())), "relmse": float(np.mean(half_var / (y * y + 0.01)))}
    for i, run in enumerate(runs):
        run.update(measure(stacked(pixels[i], targets, 3)[0], ref, mask))
    for run, pix in zip(cycles_runs, cycles_pixels):
        run.update(measure(stacked(pix, targets, 3)[0], ref, mask))

    # Speed-up vs Cycles at equal error, on Cycles' log–log error-vs-time curve.
    c_times = [r["seconds"] for r in cycles_runs]
    for run in runs:
        for metric in ("rmse", "relmse"):
            t, extrapolated = time_at_error(c_times, [r[metric] for r in cycles_runs], run[metric])
            run[f"cycles_seconds_at_equal_{metric}"] = t
            run[f"speedup_{metric}"] = t / run["seconds"]
            run[f"extrapolated_{metric}"] = extrapolated

    # Per object at each curve's last point: where the bias lives.
    owner = np.repeat(np.arange(len(targets)), resolution * resolution)
    per_object = {}
    last_of_curve = {run["curve"]: i for i, run in enumerate(runs)}
    for curve, i in last_of_curve.items():
        value = stacked(pixels[i], targets, 3)[0]
        per_object[curve] = {"label": runs[i]["label"], "objects": {
            t: measure(value, ref, mask & (owner == k)) for k, t in enumerate(targets) if (mask & (owner == k)).any()}}
    c_value = stacked(cycles_pixels[-1], targets, 3)[0]
    per_object["cycles"] = {"label": cycles_runs[-1]["label"], "objects": {
        t: measure(c_value, ref, mask & (owner == k)) for k, t in enumerate(targets) if (mask & (owner == k)).any()}}

    return {
        "targets": targets,
        "texels_compared": int(np.count_nonzero(mask)),
        "reference": {"samples_per_half": reference_samples, "seeds": list(REFERENCE_SEEDS),
                      "effective_samples": reference_samples * len(REFERENCE_SEEDS), "seconds": ref_seconds,
                      "cached": cached, "key": key, "noise_rmse": noise["rmse"], "noise_relmse": noise["relmse"],
                      "mean": [float(v) for v in y.reshape(-1, 3).mean(axis=0)]},
        "runs": runs,
        "cycles": cycles_runs,
        "per_object": per_object,
        "profiles": profiles,
        "failures": failures,
        "targets_met": scene_targets(runs, cycles_runs),
    }


# --------------------------------------------------------------------------- targets

def pareto(runs, metric):
    """The runs no other run beats in both time and error, by time."""
    front, best = [], math.inf
    for run in sorted(runs, key=lambda r: (r["seconds"], r[metric])):
        if run[metric] < best:
            front.append(run)
            best = run[metric]
    return front


def scene_targets(runs, cycles_runs, metric="rmse"):
    out = {}
    brute = [r for r in runs if r["method"] == "brute"]
    if brute:
        speedups = [r[f"speedup_{metric}"] for r in brute]
        out["brute_vs_cycles"] = {"metric": metric, "speedups": speedups, "min": min(speedups),
                                  "geomean": common.geomean(speedups), "target": TARGET_BRUTE_VS_CYCLES,
                                  "met": min(speedups) >= TARGET_BRUTE_VS_CYCLES}
    ic = [r for r in runs if r["method"] == "ic"]
    if brute and ic:
        at = [r for r in brute if r["samples"] == IC_TARGET_BRUTE_SAMPLES] or [max(brute, key=lambda r: r["samples"])]
        anchor = at[0]
        error = anchor[metric]
        front = pareto(ic, metric)
        errs = [r[metric] for r in front]
        if error < min(errs):
            ic_seconds, how = None, f"not reached: ic's lowest {metric} is {min(errs):.4g}"
        elif error >= max(errs):
            ic_seconds, how = front[0]["seconds"], "upper bound: ic's fastest run is already more accurate"
        else:
            ic_seconds, _ = time_at_error([r["seconds"] for r in front], errs, error)
            how = "interpolated on ic's time–error front"
        c_seconds, c_extrapolated = time_at_error([r["seconds"] for r in cycles_runs],
                                                  [r[metric] for r in cycles_runs], error)
        entry = {"metric": metric, "brute_samples": anchor["samples"], "error": error,
                 "brute_seconds": anchor["seconds"], "cycles_seconds": c_seconds,
                 "cycles_extrapolated": c_extrapolated, "ic_seconds": ic_seconds, "ic_how": how,
                 "target": TARGET_IC}
        if ic_seconds is None:
            entry.update(speedup_vs_brute=None, speedup_vs_cycles=None, met=False)
        else:
            entry.update(speedup_vs_brute=anchor["seconds"] / ic_seconds, speedup_vs_cycles=c_seconds / ic_seconds)
            entry["met"] = min(entry["speedup_vs_brute"], entry["speedup_vs_cycles"]) >= TARGET_IC
        out["ic"] = entry
    pbgi = [r for r in runs if r["method"] == "pbgi" and r["curve"] == "pbgi Ω"]
    if brute and pbgi:
        # PBGI at its defaults against brute force at the error of its 256 samples.
        at = [r for r in brute if r["samples"] == PBGI_TARGET_BRUTE_SAMPLES] or [brute[-1]]
        from gibake.core.settings import setting_named

        omega = setting_named("max_solid_angle").default
        default = [r for r in pbgi if r["settings"].get("max_solid_angle") == omega] or pbgi
        run = default[0]
        out["pbgi"] = {"metric": metric, "brute_samples": at[0]["samples"], "brute_error": at[0][metric],
                       "brute_seconds": at[0]["seconds"], "pbgi_error": run[metric], "pbgi_seconds": run["seconds"],
                       "speedup_vs_brute": at[0]["seconds"] / run["seconds"], "target": TARGET_PBGI,
                       "met": run[metric] <= at[0][metric] and at[0]["seconds"] / run["seconds"] >= TARGET_PBGI}
    return out


# --------------------------------------------------------------------------- reporting

def _ok(good):
    return "MET" if good else "NOT MET"


def _records(run):
    """Irradiance-cache records of an ic run, when core reports them."""
    cache = run.get("result", {}).get("statistics", {}).get("ic")
    return str(cache["records"]) if isinstance(cache, dict) and "records" in cache else ""


def print_table(results):
    header = (f"{'scene':<10} {'method':<22} {'setting':<10} {'seconds':>8} {'RMSE':>9} {'relMSE':>10} "
              f"{'bias':>7} {'×Cycles@RMSE':>12} {'@relMSE':>8} {'other CPU':>9} {'records':>8}")
    print(header)
    print("-" * len(header))
    for scene, data in results["scenes"].items():
        for run in data["cycles"] + data["runs"]:
            if run["method"] == "cycles":
                sp = f"{'':>12} {'':>8}"
            else:
                sp = (f"{run['speedup_rmse']:>11.2f}{'*' if run['extrapolated_rmse'] else '×'} "
                      f"{run['speedup_relmse']:>7.2f}{'*' if run['extrapolated_relmse'] else '×'}")
            shared = "=" if run.get("shared_with") else " "
            print(f"{scene:<10} {run['curve']:<22} {run['label']:<10}{shared}{run['seconds']:>8.2f} {run['rmse']:>9.5f} "
                  f"{run['relmse']:>10.3e} {run['bias'] * 100:>6.2f}% {sp} {run['foreign_cpu'] * 100:>8.0f}% {_records(run):>8}")
        ref = data["reference"]
        print(f"{scene:<10} {'reference (Cycles)':<22} {'spp=' + str(ref['effective_samples']):<10} "
              f"{sum(ref['seconds']):>9.1f} {ref['noise_rmse']:>9.5f} {ref['noise_relmse']:>10.3e}   "
              f"(its own noise{', cached' if ref['cached'] else ''})")
    print("(bias: (Σ gibake − Σ reference) / Σ reference over the compared texels; ×Cycles: speed-up over Cycles at "
          "equal error, * = extrapolated beyond Cycles' measured range; = the same run as on another curve; other "
          "CPU: share of the machine other processes used during the fastest repeat; records: ic's cache records)")
    print()
    for scene, data in results["scenes"].items():
        # Per object for Cycles and each method's first curve (all curves in the JSON).
        first = {"cycles"} | {next(r["curve"] for r in data["runs"] if r["method"] == m)
                              for m in dict.fromkeys(r["method"] for r in data["runs"])}
        for curve, entry in data["per_object"].items():
            if curve not in first:
                continue
            print(f"{scene}: {curve} {entry['label']} per object RMSE (bias): " + ", ".join(
                f"{k} {v['rmse']:.4f} ({v['bias'] * 100:+.1f}%)" for k, v in entry["objects"].items()))
        for p in data["profiles"]:
            if "error" in p:
                print(f"{scene}: profile {p['curve']} failed: {p['error']}")
            else:
                print(f"{scene}: where {p['curve']} {p['settings']} spends its time ({p['samples_taken']} stack "
                      "samples over the worker threads): "
                      + ", ".join(f"{k} {v * 100:.0f}%" for k, v in p["share"].items()))
    print()
    for line in target_lines(results):
        print(line)
    for scene, data in results["scenes"].items():
        for f in data["failures"]:
            print(f"{scene}: {f['curve']} {f['settings']} FAILED: {f['error']}")
    for label, why in results["skipped_sweeps"]:
        print(f"not run: {label} ({why})")
    if results["summary"]["max_foreign_cpu"] > 0.1:
        print(f"warning: other processes used up to {results['summary']['max_foreign_cpu'] * 100:.0f}% of the CPU "
              "during a timed run; timings are pessimistic (rerun on an idle machine)")


def target_lines(results):
    lines = []
    for scene, data in results["scenes"].items():
        t = data["targets_met"]
        if "brute_vs_cycles" in t:
            b = t["brute_vs_cycles"]
            lines.append(f"{scene}: brute vs Cycles at equal RMSE: {b['min']:.2f}× min, {b['geomean']:.2f}× geomean; "
                         f"target ≥ {b['target']:g}×: {_ok(b['met'])}")
        if "ic" in t:
            i = t["ic"]
            if i["ic_seconds"] is None:
                lines.append(f"{scene}: ic at brute's {i['brute_samples']}-spp RMSE {i['error']:.4g}: {i['ic_how']}; "
                             f"target ≥ {i['target']:g}×: NOT MET")
            else:
                lines.append(f"{scene}: ic at brute's {i['brute_samples']}-spp RMSE {i['error']:.4g}: "
                             f"{i['ic_seconds']:.2f} s ({i['ic_how']}) vs brute {i['brute_seconds']:.2f} s = "
                             f"{i['speedup_vs_brute']:.1f}×, vs Cycles {i['cycles_seconds']:.2f} s"
                             f"{' (extrapolated)' if i['cycles_extrapolated'] else ''} = {i['speedup_vs_cycles']:.1f}×; "
                             f"target ≥ {i['target']:g}× both: {_ok(i['met'])}")
        else:
            lines.append(f"{scene}: ic target (≥ {TARGET_IC:g}× brute and Cycles at brute's "
                         f"{IC_TARGET_BRUTE_SAMPLES}-spp error): not measured, no ic runs")
        if "pbgi" in t:
            p = t["pbgi"]
            lines.append(f"{scene}: pbgi at its defaults: {p['pbgi_seconds']:.2f} s, RMSE {p['pbgi_error']:.4g} "
                         f"(bias, no noise) vs brute at {p['brute_samples']} spp {p['brute_seconds']:.2f} s, RMSE "
                         f"{p['brute_error']:.4g}: {p['speedup_vs_brute']:.2f}× its speed; target ≥ "
                         f"{p['target']:g}× at no more error: {_ok(p['met'])}")
    return lines


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(results["scenes"])
    fig, axes = plt.subplots(2, len(scenes), figsize=(6.5 * len(scenes), 10), squeeze=False)
    curves = ["cycles"] + list(dict.fromkeys(r["curve"] for d in results["scenes"].values() for r in d["runs"]))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    style = {c: (colours[i % len(colours)], "--" if c == "cycles" else ("-" if "no gradients" not in c else ":"),
                 "osD^v<>ph"[i % 9]) for i, c in enumerate(curves)}
    for col, scene in enumerate(scenes):
        data = results["scenes"][scene]
        for row, (metric, label) in enumerate((("rmse", "RMSE"), ("relmse", "relMSE"))):
            ax = axes[row][col]
            for curve in curves:
                runs = [r for r in data["cycles"] + data["runs"] if r["curve"] == curve]
                if not runs:
                    continue
                colour, line, marker = style[curve]
                ax.plot([r["seconds"] for r in runs], [r[metric] for r in runs], line, marker=marker,
                        color=colour, label=curve if curve != "cycles" else "Cycles Diffuse bake")
                for r in runs:
                    ax.annotate(r["label"].split("=")[1], (r["seconds"], r[metric]), textcoords="offset points",
                                xytext=(4, 4), fontsize=7, color=colour)
            ax.axhline(data["reference"][f"noise_{metric}"], color="grey", linestyle=":", linewidth=1,
                       label=f"reference noise ({data['reference']['effective_samples']} spp)")
            ic = data["targets_met"].get("ic")
            if ic and metric == "rmse":
                ax.axhline(ic["error"], color="black", linestyle="-.", linewidth=0.8,
                           label=f"brute {ic['brute_samples']} spp error (ic target)")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel(f"wall seconds ({results['settings']['threads']} threads)")
            ax.set_ylabel(f"{label} vs converged Cycles reference")
            ax.grid(True, which="both", alpha=0.3)
            ax.set_title(f"{scene}: full light {label} vs time")
            ax.legend(fontsize=7)
    s = results["settings"]
    fig.suptitle(f"gibake vs Cycles Diffuse bake (direct + indirect, {s['bounces']} bounces), {s['resolution']}² per "
                 "object, same UV map; point labels: samples per texel (ic: rays per record or κ)", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path, dpi=100)
    plt.close(fig)


def summarize(results):
    foreign = [r.get("foreign_cpu", 0.0) for d in results["scenes"].values() for r in d["runs"] + d["cycles"]]
    refs = [d["reference"] for d in results["scenes"].values()]
    summary = {"max_foreign_cpu": float(max(foreign, default=0.0)), "targets": {},
               "reference_seconds": float(sum(sum(r["seconds"]) for r in refs)),
               "references_cached": [d for d, r in zip(results["scenes"], refs) if r["cached"]]}
    for scene, data in results["scenes"].items():
        summary["targets"][scene] = {k: v["met"] for k, v in data["targets_met"].items()}
    return summary


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m gibake.bench.gi_bench", description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=os.path.join(ROOT, "bench", "results"), help="output folder")
    parser.add_argument("--scenes", nargs="+", default=["cornell", "courtyard"], choices=list(SCENES),
                        help="bench scenes (default: %(default)s)")
    parser.add_argument("--resolution", type=int, default=RESOLUTION, help="texels per side (default: %(default)s)")
    parser.add_argument("--lighting", default="full", choices=sorted(LIGHTING_PASSES),
                        help="what is baked (default: full); results go to gi_bench[_<lighting>].json/.png")
    parser.add_argument("--reference-samples", type=int, default=REFERENCE_SAMPLES,
                        help="Cycles samples of each of the two reference halves (default: %(default)s)")
    parser.add_argument("--threads", type=int, default=0, help="threads for both bakers (default: all cores)")
    parser.add_argument("--idle-wait", type=float, default=IDLE_WAIT_BUDGET,
                        help="seconds in all to wait for other processes to leave the CPU before timed runs "
                             "(default: %(default)s; 0: never wait)")
    parser.add_argument("--no-profile", action="store_true", help="skip the untimed profiling runs")
    parser.add_argument("--quick", action="store_true",
                        help=f"development only: Cycles at {QUICK['cycles']}, reference {QUICK['reference']} spp, "
                             f"the first {QUICK['values']} points of each sweep")
    parser.add_argument("--keep-temp", action="store_true", help="keep the temporary .blend files")
    parser.add_argument("--replot", action="store_true",
                        help="only redraw the table and plot from <out>/gi_bench.json (no baking)")
    args = parser.parse_args(argv)
    LIGHTING.update(name=args.lighting, passes=LIGHTING_PASSES[args.lighting])
    stem = "gi_bench" if args.lighting == "full" else f"gi_bench_{args.lighting}"
    if args.replot:
        with open(os.path.join(args.out, f"{stem}.json"), encoding="utf-8") as f:
            results = json.load(f)
        plot(results, os.path.join(args.out, f"{stem}.png"))
        print_table(results)
        return 0

    threads = args.threads or (os.cpu_count() or 1)
    wait_for_idle.budget = args.idle_wait
    cycles_samples = QUICK["cycles"] if args.quick else CYCLES_SAMPLES
    reference_samples = QUICK["reference"] if args.quick and args.reference_samples == REFERENCE_SAMPLES \
        else args.reference_samples
    os.makedirs(args.out, exist_ok=True)
    started = time.perf_counter()
    work_root = tempfile.mkdtemp(prefix="gibake_gi_bench_")
    # A private unwrap cache: results never depend on what an earlier run left in ~/.cache.
    os.environ["GIBAKE_CACHE_DIR"] = os.path.join(work_root, "unwrap-cache")
    from gibake.core.estimator import estimators

    methods = list(estimators())
    sweeps, skipped = active_sweeps(SWEEPS)
    if not sweeps:
        parser.error(f"no sweep runs with the registered methods {methods}")
    for label, why in skipped:
        log(f"not running '{label}': {why}")
    results = {
        "settings": {"resolution": args.resolution, "bounces": BOUNCES, "lighting": args.lighting,
                     "cycles_samples": list(cycles_samples), "reference_samples_per_half": reference_samples,
                     "reference_seeds": list(REFERENCE_SEEDS), "run_seed": RUN_SEED, "threads": threads,
                     "uv_map": UV_MAP, "methods": methods, "quick": bool(args.quick),
                     "sweeps": [s._asdict() for s in sweeps]},
        "skipped_sweeps": skipped,
        "gibake_source": common.source_state(),
        "machine": common.machine_info(),
        "scenes": {},
    }
    try:
        for name in args.scenes:
            scene_dir = os.path.join(work_root, name)
            os.makedirs(scene_dir, exist_ok=True)
            results["scenes"][name] = bench_scene(
                name, scene_dir, sweeps, args.resolution, cycles_samples, reference_samples, threads,
                os.path.join(args.out, "gi_reference"), args.quick, not args.no_profile)
    finally:
        if args.keep_temp:
            log(f"temporary files kept in {work_root}")
        else:
            shutil.rmtree(work_root, ignore_errors=True)
    results["summary"] = summarize(results)
    results["bench_seconds"] = time.perf_counter() - started
    json_path = os.path.join(args.out, f"{stem}.json")
    with open(json_path, "w", encoding="utf-8") as f:
        json.dump(results, f, indent=2, ensure_ascii=False, default=str)
    png_path = os.path.join(args.out, f"{stem}.png")
    plot(results, png_path)
    print_table(results)
    s = results["summary"]
    cached = (f"; references of {', '.join(s['references_cached'])} from the cache (baking all of them took "
              f"{s['reference_seconds']:.0f} s)" if s["references_cached"] else "")
    print(f"\nGI bench took {results['bench_seconds']:.0f} s{cached}; wrote {json_path} and {png_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
