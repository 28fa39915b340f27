"""The irradiance cache against brute force at a higher resolution: cornell, indirect light.

`python -m gibake.bench.ic_scaling_check 256` (about 15 min: the Cycles reference, 2 × 2048
samples, takes 10 of them).  A lighter check than gi_bench (no sweeps, no plot, no cache
of the reference): the errors have the reference's own noise removed (its two halves give
σ²_ref = MSE(a − b)/4), since at 256² that noise is as large as the errors compared.
"""
import sys, time, tempfile, json, math, numpy as np
from gibake.bench import gi_bench, common
res = int(sys.argv[1]) if len(sys.argv) > 1 else 256
gi_bench.LIGHTING.update(name="indirect", passes=("INDIRECT",))
work = tempfile.mkdtemp()
path, targets = gi_bench.build_scene("cornell", work, res)
common.open_blend(path)
images = common.setup_cycles(targets, 2, res, prefix="s256")
halves = []
for seed in (7001, 7002):
    t = time.perf_counter()
    halves.append(gi_bench.cycles_full(targets, images, 2048, seed)[1])
    print("reference half", seed, round(time.perf_counter() - t, 1), "s", flush=True)
a, alpha = common.stacked(halves[0], targets, 3); b, _ = common.stacked(halves[1], targets, 3)
mask = alpha == 1
ref = 0.5 * (a + b)
noise = float(np.mean((a[mask] - b[mask]) ** 2) / 4)
print("reference noise rmse", math.sqrt(noise), flush=True)
def err(px):
    v, _ = common.stacked(px, targets, 3)
    mse = float(np.mean((v[mask] - ref[mask]) ** 2))
    return math.sqrt(max(mse - noise, 1e-12)), math.sqrt(mse)
rows = []
for method, values in (("brute", {"samples": 256}), ("brute", {"samples": 1024}), ("ic", {"samples": 512}), ("ic", {"samples": 1024}), ("ic", {"samples": 2048})):
    s = gi_bench.make_settings(method, values, res, 2)
    sec, px, info = gi_bench.gibake_once(s, targets)
    e, raw = err(px)
    rec = info.get("result", {}).get("cache", {}).get("records")
    print(method, values, "%.1f s" % sec, "rmse (noise removed) %.5f raw %.5f" % (e, raw), "records", rec, flush=True)
