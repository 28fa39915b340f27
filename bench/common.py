"""What the benchmarks share: timing on a shared machine, error metrics, the log–log
time-at-error interpolation, the shared unwrap, and Cycles bakes onto that unwrap.

Used by bench.ao_bench and bench.gi_bench; nothing here is specific to one lighting mode.
"""

import contextlib
import ctypes
import math
import os
import platform
import shutil
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE_DIR = os.path.join(ROOT, "sample_blends")
UV_MAP = "GIBake"
# Padding (texels) between charts of the shared unwrap, so no texel is claimed by two charts.
UNWRAP_PADDING = 2
# Waiting for an idle machine before timed runs.
IDLE_FOREIGN = 0.10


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


class CpuMeter:
    """Wall time of a block, and the share of the machine's CPU that *other* processes used
    meanwhile (from /proc/stat minus this process' own CPU time).  Another job on the same
    cores (a test run, a build) slows both bakers; the share flags such timings."""

    _hz = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100

    @staticmethod
    def _busy():
        try:
            with open("/proc/stat", encoding="ascii") as f:
                fields = [int(v) for v in f.readline().split()[1:]]
        except (OSError, ValueError):
            return None
        # user nice system idle iowait irq softirq steal ...
        return (sum(fields[:3]) + sum(fields[5:8])) / CpuMeter._hz

    @staticmethod
    def _own():
        t = os.times()
        return t.user + t.system

    def __enter__(self):
        self._busy0, self._own0 = self._busy(), self._own()
        self._start = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self._start
        busy1, own1 = self._busy(), self._own()
        # This process's CPU seconds over all its threads: the work done, which other jobs
        # on the machine slow down far less than the wall time.
        self.own = own1 - self._own0
        if self._busy0 is None or busy1 is None or self.seconds <= 0:
            self.foreign = 0.0
        else:
            other = (busy1 - self._busy0) - (own1 - self._own0)
            self.foreign = max(0.0, other / (self.seconds * (os.cpu_count() or 1)))
        return False


class Logger:
    """Timestamped progress lines on stderr, tagged with the bench's name."""

    def __init__(self, tag):
        self.tag = tag

    def __call__(self, message):
        print(f"[{self.tag} {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


class IdleWaiter:
    """Before a timed run: wait until other processes use < IDLE_FOREIGN of the CPU (over
    0.3 s windows), at most max_wait seconds per call and `budget` seconds in all."""

    def __init__(self, budget, log):
        self.budget = float(budget)
        self.log = log

    def __call__(self, max_wait=15.0):
        waited = 0.0
        while self.budget > 0.0 and waited < max_wait:
            with CpuMeter() as meter:
                time.sleep(0.3)
            if meter.foreign < IDLE_FOREIGN:
                break
            waited += meter.seconds
            self.budget -= meter.seconds
        if waited > 0.0:
            self.log(f"waited {waited:.1f} s for other processes to leave the CPU"
                     + ("" if self.budget > 0.0 else " (wait budget used up)"))


def open_blend(path):
    import bpy

    with quiet_stdout():
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path), load_ui=False)


# --------------------------------------------------------------------------- metrics

def errors(values, reference, mask):
    """(RMSE, relMSE) of values vs reference over mask (docs/algorithms.md, Error metrics);
    values may carry a trailing channel axis, averaged over like texels."""
    x = values[mask].astype(np.float64)
    y = reference[mask].astype(np.float64)
    d2 = (x - y) ** 2
    return float(math.sqrt(d2.mean())), float(np.mean(d2 / (y * y + 0.01)))


def stacked(pixels_by_name, names, channels=1):
    """Concatenate per-object (h, w, 4) images into (value, alpha (n,)) arrays: value (n,)
    for channels=1 (the first), else (n, channels)."""
    if channels == 1:
        value = np.concatenate([pixels_by_name[n][..., 0].reshape(-1) for n in names])
    else:
        value = np.concatenate([pixels_by_name[n][..., :channels].reshape(-1, channels) for n in names])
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
    if len(le) < 2:
        return float(math.exp(lt[0])), True
    i0, i1 = (0, 1) if x < le[0] else (len(le) - 2, len(le) - 1)
    slope = (lt[i1] - lt[i0]) / (le[i1] - le[i0]) if le[i1] != le[i0] else 0.0
    return float(math.exp(lt[i0] + slope * (x - le[i0]))), True


def save_loglog_plot(fig, ax, xlabel, ylabel, title, path):
    """Finish a bench's error-against-time plot (log–log axes, labels, grid, legend) and
    write it to path."""
    import matplotlib.pyplot as plt

    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def geomean(values):
    return float(math.exp(np.mean(np.log(np.asarray(values, dtype=np.float64)))))


# --------------------------------------------------------------------------- shared unwrap

def prepare_scene(source, work_dir, resolution, uv_map=UV_MAP, padding=UNWRAP_PADDING):
    """Copy the .blend and store gibake's xatlas unwrap in it as UV map `uv_map` ('GIBake':
    one gibake run with --save), so gibake and Cycles bake onto the same texels.

    Returns (path of the copy, target object names)."""
    import bpy

    from gibake.addon import cli
    from gibake.addon.export import resolve_targets

    path = os.path.join(work_dir, os.path.basename(source))
    if os.path.abspath(source) != os.path.abspath(path):
        shutil.copyfile(source, path)
    open_blend(path)
    with quiet_stdout():
        rc = cli.run(["bake", "--resolution", str(resolution), "--samples", "1",
                      "--margin", str(padding), "--save", "--quiet",
                      "--out", os.path.join(work_dir, "unwrap_out")], with_scene=False)
    if rc != 0:
        raise RuntimeError(f"gibake unwrap run failed on {source} (exit {rc})")
    open_blend(path)
    targets = resolve_targets(bpy.context)
    missing = [o.name for o in targets if o.data.uv_layers.get(uv_map) is None]
    if missing:
        raise RuntimeError(f"UV map '{uv_map}' not stored on {missing} (modifiers changing topology?)")
    return path, [o.name for o in targets]


# --------------------------------------------------------------------------- Cycles

def setup_cycles(target_names, threads, resolution, uv_map=UV_MAP, prefix="bench"):
    """Float RGBA bake images (alpha 0) as the active node of every material of each target,
    read through a UV Map node on `uv_map`.  Materials are copied per object (a shared
    material would make two objects bake into one image); objects without one get one.
    The shaders are left as they are (the image node feeds nothing)."""
    import bpy

    from ..addon.compat import use_nodes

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
        image = bpy.data.images.new(f"{prefix}_{name}", resolution, resolution, alpha=True, float_buffer=True)
        image.generated_color = (0.0, 0.0, 0.0, 0.0)
        images[name] = image
        if len(obj.material_slots) == 0:
            obj.data.materials.append(None)
        for slot in obj.material_slots:
            material = slot.material.copy() if slot.material is not None else bpy.data.materials.new(f"{prefix}_{name}")
            use_nodes(material)
            nodes = material.node_tree.nodes
            tex = nodes.new("ShaderNodeTexImage")
            tex.image = image
            uv = nodes.new("ShaderNodeUVMap")
            uv.uv_map = uv_map
            material.node_tree.links.new(uv.outputs["UV"], tex.inputs["Vector"])
            for node in nodes:
                node.select = False
            tex.select = True
            nodes.active = tex
            slot.link = "OBJECT"
            slot.material = material
    return images


def cycles_bake(target_names, images, samples, seed, repeats=1, bake_type="AO", pass_filter=None,
                uv_map=UV_MAP):
    """Cycles bakes of every target, `repeats` times (deterministic for a seed; the fastest
    counts).  bake_type 'AO', or 'DIFFUSE' with pass_filter such as {'DIRECT', 'INDIRECT'}
    (no 'COLOR': the lighting alone, irradiance / π).

    Returns (seconds, pixels by name (res, res, 4), {"repeat_seconds", "foreign_cpu"})."""
    import bpy

    scene = bpy.context.scene
    scene.cycles.samples = samples
    scene.cycles.seed = seed
    scene.cycles.use_animated_seed = False
    view_layer = bpy.context.view_layer
    for obj in view_layer.objects:
        obj.select_set(obj.name in images)
    view_layer.objects.active = bpy.data.objects[target_names[0]]
    options = {"pass_filter": set(pass_filter)} if pass_filter else {}
    runs = []
    for _ in range(max(1, repeats)):
        with CpuMeter() as meter, quiet_stdout():
            result = bpy.ops.object.bake(type=bake_type, margin=0, use_clear=True, uv_layer=uv_map,
                                         target="IMAGE_TEXTURES", **options)
        if "FINISHED" not in result:
            raise RuntimeError(f"Cycles bake returned {result}")
        runs.append((meter.seconds, meter.foreign, meter.own))
    seconds, foreign, cpu = min(runs)
    pixels = {}
    for name, image in images.items():
        width, height = image.size
        buffer = np.empty(width * height * 4, dtype=np.float32)
        image.pixels.foreach_get(buffer)
        pixels[name] = buffer.reshape(height, width, 4)  # row 0 = v = 0, as gibake
    return seconds, pixels, {"repeat_seconds": [r[0] for r in runs], "foreign_cpu": foreign, "cpu_seconds": cpu}


# --------------------------------------------------------------------------- provenance

def source_state():
    """The commit and whether core/ or addon/ had uncommitted changes (read-only git)."""
    import subprocess

    def git(*args):
        try:
            return subprocess.run(["git", "-C", ROOT, *args], capture_output=True, text=True,
                                  timeout=20).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    return {"commit": git("rev-parse", "HEAD"),
            "uncommitted": git("status", "--porcelain", "--", "core", "addon").splitlines()}


def machine_info():
    import bpy

    return {
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "blender": bpy.app.version_string,
        "numpy": np.__version__,
    }
