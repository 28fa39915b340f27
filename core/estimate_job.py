"""What an estimator is given: the targets, the scene, the pool, progress and cancel.

An `EstimateJob` is made by the pipeline (core.bake) for one bake and handed to the
method's `estimate` (core.estimator).  Its `run_passes` and `follow` turn an estimator's
work into the bake's progress: every target's share of the work is counted in texels ×
passes, so a bar moves evenly whatever the method.
"""

from dataclasses import dataclass, field

import numpy as np

from .errors import BakeCancelled
from .log import BakeLog
from .passes import PassSpec, make_pass, step_rays
from .scheduler import WorkPool, run_work
from .texel_rays import pass_work_items
from .timing import Stopwatch


@dataclass
class EstimateJob:
    """settings: core.settings.BakeSettings; geometry: core.geometry.SceneGeometry;
    targets: [core.targets.TargetWork] in target order; scene_lights:
    core.lights.SceneLights; tracer: core.tracer.Tracer over every occluder, on `pool`;
    timer: the bake's stages (core.timing.Stopwatch); statistics: {method name: the
    report's entry}; should_stop: callable() → bool or None; levels: the
    core.gather.LightmapLevels bounce passes read (start_levels); ray_budget: footprint
    rays per texel so far, one (k,) int64 per target (run_adaptive), or None; cluster: a
    core.cluster.ClusterBackend that runs the passes' work items on a cluster, or None
    for this machine's pool.
    """

    settings: object
    geometry: object
    targets: list
    scene_lights: object
    tracer: object
    pool: WorkPool
    timer: Stopwatch
    log: BakeLog = field(default_factory=BakeLog)
    statistics: dict = field(default_factory=dict)
    should_stop: object = None
    total_work: float = 1.0
    done_work: float = 0.0
    levels: object = None
    ray_budget: list = None
    cluster: object = None

    @property
    def texel_count(self) -> int:
        return sum(t.texels.count for t in self.targets)

    @property
    def targets_label(self) -> str:
        """How progress messages name the targets of a pass over all of them."""
        names = [t.lightmap.name for t in self.targets]
        return ", ".join(names) if len(names) <= 3 else f"{len(names)} objects"

    def plan(self, passes: float):
        """Set the bake's progress scale: `passes` passes over every target's texels."""
        self.total_work = max(1.0, float(self.texel_count) * passes)
        self.done_work = 0.0

    def check_stop(self):
        if self.should_stop is not None and self.should_stop():
            raise BakeCancelled("bake cancelled")

    def follow(self, steps, message: str, work: float):
        """Run a generator of fractions under the 'trace' timer, as (fraction of the bake,
        message) steps; it counts for `work` texel-passes.  Returns the generator's value.
        A stop request ends it between steps (BakeCancelled), the generator closed first
        so that it can wait for work of its own still running."""
        start = self.done_work
        try:
            while True:
                with self.timer.part("trace"):
                    try:
                        fraction = next(steps)
                    except StopIteration as finished:
                        self.done_work = start + work
                        return finished.value
                yield ((start + fraction * work) / self.total_work, message)
                self.check_stop()
        finally:
            steps.close()

    def run_passes(self, specs, message: str, work: float = None):
        """Run the passes of core.passes.PassSpecs (e.g. one per target) as one stream of
        work items on the pool; returns their values in spec order.  work: texel-passes
        they count for (default: one pass over every target)."""
        work = self.texel_count if work is None else work
        if self.cluster is not None:
            return (yield from self.cluster.run_passes(self, specs, message, work))
        passes = [make_pass(self, spec) for spec in specs]
        steps = run_work(self.pool, pass_work_items(passes), self.should_stop, step_rays(specs))
        yield from self.follow(steps, message, work)
        return [p.values for p in passes]

    def run_everywhere(self, kind: str, message: str, **params):
        """run_passes of one pass of `kind` (with `params`) per target: [values]."""
        specs = [PassSpec(kind, order, params) for order in range(len(self.targets))]
        return (yield from self.run_passes(specs, f"{message} {self.targets_label}"))

    def run_direct_light(self):
        """The whole bake as one direct-light pass per texel (brute force's, without
        adaptive sampling): what a method that only caches or renders the bounces bakes for
        `--lighting direct`.  Returns [values] per target."""
        self.plan(1)
        return (yield from self.run_everywhere("direct", "direct light on", samples=self.settings.texel_samples))

    def run_adaptive(self, kind: str, message: str, samples: int, threshold: float, cosine_samples: int = None,
                     **params):
        """run_everywhere of a pass of `kind` with `samples` rays per texel, adaptively
        (core.adaptive) when threshold > 0: the first rays of every texel, then the rest
        of the same rays only where the first ones' relative noise is above the
        threshold.  cosine_samples: for a split direct pass, its hemisphere_samples.
        Adds each texel's rays to `ray_budget` (one (k,) int64 per target).  Returns
        [values] per target."""
        from .adaptive import combined_means, first_samples, unconverged_texels

        if cosine_samples is not None:
            params = {**params, "hemisphere_samples": cosine_samples}
        if self.ray_budget is None:
            self.ray_budget = [np.zeros(t.texels.count, np.int64) for t in self.targets]
        if not threshold:
            values = yield from self.run_everywhere(kind, message, samples=samples, **params)
            for budget in self.ray_budget:
                budget += int(samples)
            return values
        samples = int(samples)
        first = first_samples(samples)
        label = f"{message} {self.targets_label}"
        specs = [PassSpec(kind, order, {**params, "samples": samples, "window": (0, first), "with_variance": True})
                 for order in range(len(self.targets))]
        passes = [make_pass(self, spec) for spec in specs]
        steps = run_work(self.pool, pass_work_items(passes), self.should_stop, step_rays(specs))
        yield from self.follow(steps, label, self.texel_count * first / samples)
        for budget in self.ray_budget:
            budget += first
        values = [p.values for p in passes]
        work = self.texel_count * (samples - first) / samples
        if first >= samples:
            return values
        rows = [unconverged_texels(p.values, p.variances, threshold, t.texels) for p, t in zip(passes, self.targets)]
        refine = [PassSpec(kind, order, {**params, "samples": samples, "window": (first, samples), "refine_rows": r})
                  for order, r in enumerate(rows) if len(r)]
        if not refine:
            self.done_work += work
            return values
        # A split direct pass's second part comes from its first cosine rays only.
        used_cosine = None if cosine_samples is None else max(1, min(samples, cosine_samples))
        weights = ((first, samples - first) if used_cosine is None else
                   ((first, min(first, used_cosine)), (samples - first, used_cosine - min(first, used_cosine))))
        second = [make_pass(self, spec) for spec in refine]
        steps = run_work(self.pool, pass_work_items(second), self.should_stop, step_rays(refine))
        yield from self.follow(steps, label, work)
        for spec, texel_pass in zip(refine, second):
            order, r = spec.target, spec.params["refine_rows"]
            values[order] = combined_means(values[order], texel_pass.values[r], r, *weights)
            self.ray_budget[order][r] += samples - first
        return values

    def ray_budget_statistics(self):
        """{"min", "mean", "max"} footprint rays per texel over every target and pass
        run through run_adaptive, or None."""
        if self.ray_budget is None:
            return None
        every = np.concatenate(self.ray_budget) if self.ray_budget else np.zeros(1, np.int64)
        return {"min": int(every.min()), "mean": round(float(every.mean()), 3), "max": int(every.max())}

    def start_levels(self):
        """The lightmap levels bounce passes read (core.gather.LightmapLevels), empty."""
        from .gather import LightmapLevels

        self.levels = LightmapLevels(self)
        return self.levels

    def done(self, work: float, message: str):
        """Count `work` texel-passes done outside run_passes / follow; one progress step."""
        self.done_work += work
        return (self.done_work / self.total_work, message)
