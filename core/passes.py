"""Passes over a target's texels, as data: a `PassSpec` names a kind and its parameters.

`make_pass(context, spec)` builds the core.texel_rays.TexelPass of a spec from a bake's
context (its settings, geometry, targets, lights, tracer and lightmap levels: a
core.estimate_job.EstimateJob).  A spec is plain data, so the same pass can be built
wherever its work items run, and it is built the same way everywhere: its rays, random
streams (core.random_streams) and values depend only on the spec and the context's data.

Pass kinds register a factory under their name; the brute-force ones are here, a method
with passes of its own registers them from its module (core.methods).
"""

from dataclasses import dataclass, field

from . import ao, direct, gather, indirect
from .culling import ao_tracer
from .random_streams import gather_stream, path_tracer_stream, texel_pass_stream
from .texel_rays import RayWindow, refine_rows_of_item

_FACTORIES = {}


@dataclass(frozen=True)
class PassSpec:
    """kind: a registered pass kind; target: the target's number in the bake (its order);
    params: the factory's keyword arguments (plain data)."""

    kind: str
    target: int
    params: dict = field(default_factory=dict)


def register_pass_kind(kind: str, factory, step_rays: int):
    """factory(context, target_order, **params) → core.texel_rays.TexelPass; step_rays:
    rays between progress steps (about 0.05–0.2 s of its work on two cores, so a UI
    driving the steps stays responsive and a cancel lands quickly)."""
    _FACTORIES[kind] = (factory, int(step_rays))


def make_pass(context, spec: PassSpec):
    return _FACTORIES[spec.kind][0](context, spec.target, **spec.params)


def step_rays(specs) -> int:
    """Rays between progress steps for passes of these specs (their kinds' smallest)."""
    return min((_FACTORIES[spec.kind][1] for spec in specs), default=1_000_000)


def _ao(context, order):
    s, target = context.settings, context.targets[order]
    return ao.ao_brute_force_pass(ao_tracer(context, order), target.surface, s.samples, s.ao_distance, s.seed,
                               stream=texel_pass_stream(order), contact_probe=target.contact_probe)


def _window(window, refine_rows):
    """core.texel_rays.RayWindow of plain-data parameters: window (first, stop) rays,
    refine_rows (m,) sorted texel rows or None (all)."""
    if window is None:
        return None
    return RayWindow(window[0], window[1], None if refine_rows is None else refine_rows_of_item(refine_rows))


def _direct(context, order, samples, split=False, hemisphere_samples=None, with_variance=False, window=None,
            refine_rows=None):
    s, target, lights = context.settings, context.targets[order], context.scene_lights
    window = _window(window, refine_rows)
    reaching = lights.lights if target.lights is None else target.lights
    return direct.direct_light_pass(context.tracer, target.surface, reaching, lights.world, samples, s.seed,
                             stream=texel_pass_stream(order), contact_probe=target.contact_probe, split=split,
                             hemisphere_samples=hemisphere_samples, with_variance=with_variance, window=window)


def _gather(context, order, level, samples, with_sky=False, with_variance=False, window=None, refine_rows=None):
    s, target = context.settings, context.targets[order]
    window = _window(window, refine_rows)
    hit_light = context.levels.hit_light
    return gather.final_gather_pass(hit_light, target.surface, level, samples, s.seed,
                             stream=gather_stream(level + 1, order, len(context.targets)),
                             contact_probe=target.contact_probe, hemisphere=hit_light.hemisphere if with_sky else None,
                             with_variance=with_variance, window=window)


def _path(context, order):
    s, target, lights = context.settings, context.targets[order], context.scene_lights
    return indirect.path_traced_pass(context.tracer, context.geometry, target.surface, lights.lights, lights.world, s.samples,
                            s.bounces, s.seed, stream=path_tracer_stream(order), contact_probe=target.contact_probe)


register_pass_kind("ao", _ao, ao.STEP_RAYS)
register_pass_kind("direct", _direct, direct.STEP_RAYS)
register_pass_kind("gather", _gather, gather.STEP_RAYS)
register_pass_kind("path", _path, indirect.STEP_RAYS)
