"""Point-based GI against brute force on the bench scenes: indirect light, time and error.

    python -m gibake.bench.pbgi_check                       # cornell, 256², the scene's 3 bounces
    python -m gibake.bench.pbgi_check --resolution 128 --sweep max_solid_angle=0.3,0.1,0.03

Both run through core.bake (`--lighting indirect`, `--method pbgi` / `brute`); PBGI's
internal settings (PbgiSettings fields beyond the schema's three: lattice, leaf size,
cluster mode …) can be swept too.  bench/pbgi_bench.py is the benchmark `make bench`
runs; this is the tool for tuning PBGI's own parameters.

The reference is brute force's converged value: two brute-force bakes at --ref-samples
with different seeds (cached in <out>/pbgi_reference/), whose mean is the reference and
whose difference measures its own noise (σ²_ref = MSE(a − b)/4), removed from every
error below.  Brute force at --samples is measured against it like PBGI.  Errors are the
RMSE over covered texels and RGB, and the mean relative bias.  Times are wall seconds of
the whole bake from the exported scene (texels, direct light, bounces), the best of
--repeats runs (the machine is shared; brute force and PBGI alternate).
"""

import argparse
import json
import math
import os
import resource

from gibake.bench import common, gi_bench, pbgi_bench

DEFAULT_DIRECT_SAMPLES = 32


def pbgi(scene, resolution, bounces, direct_samples, threads, settings):
    """(seconds, pixels, statistics) of indirect light by `--method pbgi` on an exported
    scene (bench.pbgi_bench.export), with every field of `settings` (a
    core.pbgi.PbgiSettings, internal ones included) in force: the schema's three from it,
    the rest by wrapping core.methods.pbgi's mapping."""
    import dataclasses

    from gibake.core.methods import pbgi as method

    mapping = method.pbgi_settings

    def with_all_fields(bake_settings):
        return dataclasses.replace(mapping(bake_settings), **dataclasses.asdict(settings))

    method.pbgi_settings = with_all_fields
    try:
        seconds, pixels, statistics = pbgi_bench.bake_once(
            scene, "indirect", "pbgi", resolution, threads, bounces=bounces, direct_samples=direct_samples,
            max_solid_angle=settings.max_solid_angle, raster_resolution=settings.raster_resolution,
            surfel_density=settings.surfel_density)
    finally:
        method.pbgi_settings = mapping
    return seconds, pixels, statistics["pbgi"]


def brute(scene, resolution, samples, bounces, seed, threads):
    """(seconds, pixels) of brute force's indirect light."""
    return pbgi_bench.bake_once(scene, "indirect", "brute", resolution, threads, seed=seed, bounces=bounces,
                                samples=samples)[:2]


def parse_sweep(text):
    name, values = text.split("=")
    return name, [type(getattr(__import__("gibake.core.pbgi", fromlist=["PbgiSettings"]).PbgiSettings(), name))(v)
                  for v in values.split(",")]


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m gibake.bench.pbgi_check")
    parser.add_argument("--scene", default="cornell", choices=sorted(gi_bench.SCENES))
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--bounces", type=int, default=None, help="default: the scene's (Cycles diffuse bounces)")
    parser.add_argument("--samples", type=int, default=256, help="brute force's rays per texel")
    parser.add_argument("--ref-samples", type=int, default=1024)
    parser.add_argument("--direct-samples", type=int, default=DEFAULT_DIRECT_SAMPLES)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--sweep", action="append", default=[], help="NAME=v1,v2,… of PbgiSettings, one curve each")
    parser.add_argument("--set", action="append", default=[], help="NAME=value of PbgiSettings for every run")
    parser.add_argument("--out", default=os.path.join(common.ROOT, "bench", "results"))
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args(argv)
    from gibake.core.pbgi import PbgiSettings

    res = args.resolution
    bounces = gi_bench.BOUNCES if args.bounces is None else args.bounces
    scene = pbgi_bench.export(res, args.scene, bounces)
    targets = scene[1]
    fixed = {}
    for text in args.set:
        name, (value,) = parse_sweep(text)
        fixed[name] = value
    log = common.Logger("pbgi_check")
    log(f"{args.scene} {res}², {bounces} bounces, {sum(1 for _ in targets)} targets")
    brute(scene, 16, 1, 1, 0, args.threads)  # warm-up: imports, Numba caches
    pbgi(scene, 16, 1, 1, args.threads, PbgiSettings(**fixed))
    ref, noise, mask = pbgi_bench.reference(scene, "indirect", res, args.ref_samples, args.threads,
                                            os.path.join(args.out, "pbgi_reference"), args.scene, bounces)
    log(f"reference noise RMSE {math.sqrt(noise):.5f}; brute force at {args.ref_samples} rays: "
        f"{math.sqrt(2 * noise):.5f}")
    runs = [("pbgi", dict(fixed))]
    for text in args.sweep:
        name, values = parse_sweep(text)
        runs += [("pbgi", {**fixed, name: v}) for v in values if {**fixed, name: v} != fixed]
    rows = []
    best = {}
    for repeat in range(max(1, args.repeats)):
        seconds, pixels = brute(scene, res, args.samples, bounces, 0, args.threads)
        best.setdefault(("brute", "{}"), (seconds, pixels, None))
        if seconds < best[("brute", "{}")][0]:
            best[("brute", "{}")] = (seconds, pixels, None)
        for method, values in runs:
            run_key = (method, json.dumps(values, sort_keys=True))
            seconds, pixels, stats = pbgi(scene, res, bounces, args.direct_samples, args.threads,
                                          PbgiSettings(**values))
            if run_key not in best or seconds < best[run_key][0]:
                best[run_key] = (seconds, pixels, stats)
    for (method, values), (seconds, pixels, stats) in best.items():
        row = {"method": method, "settings": json.loads(values), "seconds": round(seconds, 3),
               **pbgi_bench.measure(pixels, ref, noise, mask, "indirect")}
        if stats is not None:
            row.update(surfels=stats["surfels"], nodes=stats["nodes"], receivers=stats["receivers"],
                       interpolated=stats["interpolated_texels"], elements_per_receiver=stats["elements_per_receiver"],
                       cloud_mb=round(stats["cloud_bytes"] / 1e6, 1), tree_mb=round(stats["tree_bytes"] / 1e6, 1),
                       record_mb=round(stats["record_bytes"] / 1e6, 1),
                       parts={k: round(v, 3) for k, v in stats["seconds"].items()})
        rows.append(row)
        print(json.dumps(row), flush=True)
    brute_row = rows[0]
    for row in rows[1:]:
        # Time PBGI needs for brute force's error, if its error is below it (PBGI's error is
        # bias: it does not fall with time the way brute force's noise does).
        ratio = brute_row["seconds"] / row["seconds"]
        verdict = "reaches" if row["rmse"] <= brute_row["rmse"] else "does not reach"
        print(f"pbgi {row['settings']}: {row['seconds']:.2f} s, RMSE {row['rmse']:.5f} ({verdict} brute force's "
              f"{brute_row['rmse']:.5f} at {args.samples} rays, {brute_row['seconds']:.2f} s): {ratio:.2f}× its speed",
              flush=True)
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6:.2f} GB", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"scene": args.scene, "resolution": res, "bounces": bounces, "rows": rows,
                       "reference_noise": math.sqrt(noise), "machine": common.machine_info(),
                       "gibake_source": common.source_state()}, f, indent=1)


if __name__ == "__main__":
    main()
