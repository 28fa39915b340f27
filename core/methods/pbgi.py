"""Point-based GI: indirect light and AO from a cloud of lit surfels, no rays for bounces.

The cloud, its clusters, the receivers' micro-buffers and the bounces are core.pbgi (and
core.pbgi_points, pbgi_tree, pbgi_raster, pbgi_receivers; docs/pbgi.md).  This module
drives them for a bake: direct light stays per texel (brute force's pass), the surfels
of objects without a lightmap get theirs at their centres, and every bounce re-reads what
each receiver's raster saw with the previous bounce's light.  Full light is the direct
light plus PBGI's indirect light, as for the irradiance cache.
"""

from ..adaptive_bounces import BounceControl
from ..errors import BakeInputError
from ..estimator import Estimator
from ..schema import Setting

GROUP = "pbgi"
# Light samples per occluder surfel: far surfels are only seen merged into clusters, which
# average many of them, so they need fewer than a texel.
OCCLUDER_DIRECT_SAMPLES = 16
# Progress weights, in passes over every texel: the first render against one direct pass,
# and each later bounce (a re-read of the recorded weights).
RENDER_PASSES = 2.0
REREAD_PASSES = 0.1
AO_LATTICE_TOLERANCE = 0.05
# Share of --samples the direct pass of an `indirect` bake gets when --direct-samples is 0:
# there it only lights the surfel cloud, and a receiver sees each texel's noise only in its
# few near surfels (clusters average the rest), so it needs half of what the other
# methods' lookups take (docs/pbgi.md, Direct light).
INDIRECT_DIRECT_FRACTION = 0.125


def _setting(name, kind, default, help, **kwargs):
    return Setting(name, kind, default, help, group=GROUP, methods=(GROUP,), panel=GROUP,
                   lightings=("ao", "indirect", "full"), **kwargs)


SETTINGS = (
    _setting("max_solid_angle", "float", 0.3, "largest solid angle a cluster of surfels may subtend and still be "
             "drawn whole into a receiver's raster: smaller is more exact and slower", minimum=0.0,
             exclusive_minimum=True, maximum=6.2832, soft_min=0.005, soft_max=0.5, unit="sr", metavar="SR"),
    _setting("raster_resolution", "int", 8, "pixels per side of each receiver's hemicube raster (even)",
             minimum=2, maximum=64, soft_min=4, soft_max=32, unit="pixels", metavar="N", label="Raster Resolution"),
    _setting("surfel_density", "float", 1.0, "surfels per texel edge on objects without a lightmap (their spacing "
             "is the targets' texel size over this)", minimum=0.0, exclusive_minimum=True, maximum=16.0,
             soft_min=0.25, soft_max=4.0, metavar="D"),
)


def direct_pass_samples(settings) -> int:
    """Footprint samples per texel of PBGI's direct pass."""
    from ..settings import INTERMEDIATE_PASS_MIN_SAMPLES

    if settings.lighting == "indirect" and not int(settings.direct_samples):
        return max(INTERMEDIATE_PASS_MIN_SAMPLES, int(round(settings.samples * INDIRECT_DIRECT_FRACTION)))
    return settings.texel_samples


def pbgi_settings(settings):
    """core.pbgi.PbgiSettings of a bake's settings."""
    from ..pbgi import PbgiSettings

    extra = {}
    if settings.lighting == "ao":
        # AO changes within a texel or two of every contact, where the receiver lattice's
        # interpolation (its default tolerance suits smooth indirect light) would dominate
        # the error (docs/pbgi.md, Receivers).
        extra["lattice_tolerance"] = AO_LATTICE_TOLERANCE
    return PbgiSettings(max_solid_angle=float(settings.max_solid_angle),
                        raster_resolution=int(settings.raster_resolution),
                        surfel_density=float(settings.surfel_density), **extra)


class PointBasedGI(Estimator):
    name = GROUP
    label = "Point-Based GI"
    description = ("A cloud of lit surfels rendered into a small raster at every receiver: no noise, no rays for the "
                   "bounces (indirect light and AO; direct light stays per texel)")
    summary = "point-based GI (indirect light and AO from a surfel cloud; direct light stays per texel)"
    settings = SETTINGS
    menu_order = 30

    def check(self, settings):
        if int(settings.raster_resolution) % 2:
            raise BakeInputError(f"raster resolution must be even (got {settings.raster_resolution})")

    def estimate(self, job):
        s = job.settings
        if s.lighting == "direct":
            return (yield from job.run_direct_light())
        if s.lighting == "ao":
            job.plan(RENDER_PASSES)
            scene = yield from pbgi_scene(job)
            ao = yield from job.follow(scene.ambient_occlusion_steps(s.ao_distance, job.should_stop),
                                       f"rendering {job.targets_label}", job.texel_count * RENDER_PASSES)
            job.statistics[self.name] = pbgi_statistics(scene)
            return [a.clip(0.0, 1.0) for a in scene.split_rows(ao)]
        return (yield from self._gathered(job))

    def merge_statistics(self, total, part):
        if not total or not part:
            return total or part
        merged = {name: total[name] + part[name] for name in total
                  if isinstance(total[name], int) and name in part}
        merged["elements_per_receiver"] = total["elements_per_receiver"]
        if "direct_samples" in total:
            merged["direct_samples"] = total["direct_samples"]
        merged["seconds"] = {name: round(total["seconds"].get(name, 0.0) + part["seconds"].get(name, 0.0), 6)
                             for name in {**total["seconds"], **part["seconds"]}}
        if "bounces" in total:
            merged["bounces"] = total["bounces"]
        return merged

    def _gathered(self, job):
        """Direct light per texel, then per bounce the surfels' light gathered at every row:
        [(k, 3) float32] per target."""
        import numpy as np

        s = job.settings
        bounces = int(s.bounces)
        job.plan(1 + RENDER_PASSES + REREAD_PASSES * max(0, bounces - 1))
        samples = direct_pass_samples(s)
        direct = yield from job.run_everywhere("direct", "direct light on", samples=samples)
        scene = yield from pbgi_scene(job)
        occluders = yield from occluder_light(job, scene)
        first = scene.light_vector(direct, occluders)
        rows = first
        light, indirect = list(direct), [np.zeros_like(d) for d in direct]
        control = BounceControl(bounces)
        for bounce in range(1, bounces + 1):
            if bounce > control.last:
                break
            work = job.texel_count * (RENDER_PASSES if bounce == 1 else REREAD_PASSES)
            gathered = yield from job.follow(scene.gather_steps(rows, should_stop=job.should_stop),
                                             f"bounce {bounce} on {job.targets_label}", work)
            rows = first + gathered
            indirect = scene.split_rows(gathered)
            before, light = light, [d + i for d, i in zip(direct, indirect)]
            control.add(bounce, before, light, light if s.lighting == "full" else indirect)
        job.statistics[self.name] = {**pbgi_statistics(scene), "direct_samples": int(samples),
                                     "bounces": control.report()}
        return light if s.lighting == "full" else indirect


def pbgi_scene(job):
    """The bake's core.pbgi.PbgiScene (steps)."""
    from ..pbgi import PbgiScene, targets_of
    from ..texel_rays import contact_states

    yield job.done(0, "building the surfel cloud")
    with job.timer.part("trace"):
        targets = targets_of([t.lightmap.instance_index for t in job.targets],
                             [t.lightmap.corner_uvs for t in job.targets],
                             [t.lightmap.resolution for t in job.targets], [t.texels for t in job.targets])
        states = [contact_states(t.contact_probe, t.surface) for t in job.targets]
        scene = PbgiScene.build(job.geometry, targets, [t.surface for t in job.targets], pbgi_settings(job.settings),
                                states, [t.contact_probe for t in job.targets], pool=job.pool)
    if job.cluster is not None:
        scene.remote = job.cluster.pbgi_renderer()
    job.check_stop()
    return scene


def occluder_light(job, scene):
    """(m, 3) float32 direct E/π at the surfels of objects without a lightmap (their
    centres, light samples and MIS as a texel's), or None when there are none (steps)."""
    import numpy as np

    from ..direct import direct_light_pass
    from ..random_streams import pbgi_occluder_stream
    from ..scheduler import run_work
    from ..texel_rays import pass_work_items
    from ..texels import TexelSurface

    positions, normals = scene.occluder_points()
    if not len(positions):
        return None
    s, lights = job.settings, job.scene_lights
    rows = scene.cloud.occluder_rows
    surface = TexelSurface(np.ascontiguousarray(positions, np.float32), np.ascontiguousarray(normals, np.float32),
                           np.ascontiguousarray(normals, np.float32),
                           scene.cloud.scene_triangle[rows].astype(np.int32))
    texel_pass = direct_light_pass(job.tracer, surface, lights.lights, lights.world, OCCLUDER_DIRECT_SAMPLES,
                                   s.seed, stream=pbgi_occluder_stream())
    steps = run_work(job.pool, pass_work_items([texel_pass]), job.should_stop)
    yield from job.follow(steps, "direct light on objects without a lightmap", 0)
    return np.asarray(texel_pass.values, np.float32)


def pbgi_statistics(scene) -> dict:
    """The report's entry of a core.pbgi.PbgiScene: counts, bytes and seconds per part."""
    stats = scene.stats
    return {"surfels": int(stats.surfels), "nodes": int(stats.nodes), "receivers": int(stats.receivers),
            "interpolated_texels": int(stats.interpolated_texels),
            "elements_per_receiver": round(stats.elements_seen / max(stats.receivers, 1), 1),
            "renders": int(stats.renders), "cloud_bytes": int(stats.cloud_bytes), "tree_bytes": int(stats.tree_bytes),
            "record_bytes": int(stats.record_bytes),
            "seconds": {name: round(value, 6) for name, value in stats.seconds.items()}}


ESTIMATOR = PointBasedGI()
