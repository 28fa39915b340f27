"""The bake on a Dask cluster: the same passes, work items and random streams as on this
machine, run by worker processes on any number of machines.

A bake's work is passes over the targets' texels (core.passes), each cut into work items
with their own random streams (core.texel_rays).  Here the scene is shipped to every
worker once (`ScenePayload`: geometry, lights, the targets' UVs and resolutions, the
settings); each worker rebuilds the targets' texels, surfaces and contact probes and its
own Embree scene from it, and the items become Dask tasks that return their values.  A
pass's values depend only on its spec and the scene, so the images are the same as the
local bake's, bit for bit, whichever worker runs an item; a task lost with its worker is
run again by Dask and gives the same values.  The lightmap levels that gather passes read
are shipped once per bounce.

The irradiance cache's records (core.irradiance_cache) run here as record-chunk tasks
(CacheStrata): a placement iteration's chunks are traced, prepared and shaded on the
workers, which keep the strata they made; each bounce's re-shading and the records'
irradiance and gradients run as tasks on the worker holding the chunks (any other worker
makes them again from the same chunk and streams: the same values).  Only what the
choice of the next records needs comes back: radii per record, then per bounce each
record's irradiance and gradients.

The distributed engine is Dask's (`distributed`): a scheduler and workers started with
`dask scheduler` / `dask worker`, or `local:N` for a LocalCluster of N worker processes.
It is imported only for a distributed bake.
"""

import itertools
import os
import pickle
import threading
import time
import uuid
import warnings
from contextlib import closing
from dataclasses import dataclass, field

from .errors import BakeCancelled, BakeInputError
from .passes import make_pass

# A scheduler that does not answer within this many seconds is an error, before anything
# is exported or traced.
CONNECT_TIMEOUT_SECONDS = 4.0
# A scheduler with no worker yet gets this long for one to join (workers started with it
# connect within a second or two) before the bake is refused.
WORKER_WAIT_SECONDS = 8.0
# Work items per task: about 10 ms to 0.2 s of tracing each, against Dask's few
# milliseconds per task (docs/design_notes.md, Distributed bake).
ITEMS_PER_TASK = 1
# PBGI receiver chunks (core.pbgi.RECEIVERS_PER_ITEM receivers, a few to tens of
# milliseconds each) per task: a tenth of a second or more of rendering per task.
PBGI_ITEMS_PER_TASK = 8
# Record chunks (core.irradiance_cache.CHUNK_STRATA strata each, tens of milliseconds of
# tracing and shading) per task, at most: fewer when an iteration has too few chunks to
# give every worker two tasks.
CHUNKS_PER_TASK = 4
# Worker contexts kept per worker process: the bake (or float32 frame) running now and the
# one before, whose last tasks may still be finishing.
CONTEXTS_KEPT = 2


def _distributed():
    try:
        import distributed
    except ImportError:
        raise BakeInputError("a distributed bake needs the 'distributed' package (it comes with `make setup` "
                             "and with the extension's wheels)") from None
    return distributed


@dataclass
class ClusterSession:
    """A connection to a Dask scheduler (and the LocalCluster behind `local:N`)."""

    address: str
    client: object
    local_cluster: object = None

    def close(self):
        self.client.close()
        if self.local_cluster is not None:
            self.local_cluster.close()

    def workers(self) -> dict:
        """{worker address: its thread count} now."""
        try:
            info = self.client.scheduler_info(n_workers=-1)  # else only the first few are listed
        except TypeError:  # a `distributed` from before that argument lists them all
            info = self.client.scheduler_info()
        return {address: worker.get("nthreads", 1) for address, worker in info.get("workers", {}).items()}


def connect(address: str) -> ClusterSession:
    """A ClusterSession with `address`: a scheduler's (tcp://host:8786), or local:N for N
    local worker processes.  Raises BakeInputError at once, naming the address, when the
    scheduler cannot be reached."""
    distributed = _distributed()
    if address.startswith("local:"):
        try:
            count = int(address.split(":", 1)[1])
        except ValueError:
            count = 0
        if count < 1:
            raise BakeInputError(f"cluster '{address}': local:N needs a number of worker processes N ≥ 1")
        import logging

        cluster = distributed.LocalCluster(n_workers=count, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=logging.ERROR)
        client = distributed.Client(cluster)
        # The bake's own scheduler: no dropping of the shipped data's copies between
        # passes (ClusterBackend._ship), which every worker reads again.
        client.amm.stop()
        return _with_package_on_workers(ClusterSession(address, client, cluster))
    try:
        client = distributed.Client(address, timeout=f"{CONNECT_TIMEOUT_SECONDS}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise BakeInputError(f"cannot reach the cluster scheduler at {address}: {exc}") from None
    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT_SECONDS)
    except (TimeoutError, OSError):
        client.close()
        raise BakeInputError(f"the cluster scheduler at {address} has no workers (none joined within "
                             f"{WORKER_WAIT_SECONDS:g} s): start `dask worker {address}` on the machines that "
                             "should bake") from None
    return _with_package_on_workers(ClusterSession(address, client))


def _with_package_on_workers(session: ClusterSession) -> ClusterSession:
    """The session, once the scheduler and every worker (and every one that joins later)
    can import this package under its name here (core.worker_package: in Blender it is
    `bl_ext.<repository>.gibake`)."""
    from .worker_package import PACKAGE_NAME, package_plugins

    try:
        for plugin in package_plugins():
            session.client.register_plugin(plugin, name=f"gibake-package-{PACKAGE_NAME}")
    except ImportError as exc:
        session.close()
        raise BakeInputError(f"cluster '{session.address}': {exc}") from None
    return session


@dataclass
class ScenePayload:
    """What every worker needs, shipped once: key (unique per bake and frame), settings,
    geometry, scene_lights, and per target (instance index, resolution, corner UVs,
    footprint width, the lights that reach it or None for all: core.culling)."""

    key: str
    settings: object
    geometry: object
    scene_lights: object
    targets: list


@dataclass
class ClusterStatistics:
    """The report's 'cluster' entry, accumulated over a bake's frames."""

    address: str = ""
    workers: dict = field(default_factory=dict)
    tasks: dict = field(default_factory=dict)
    task_kinds: dict = field(default_factory=dict)
    task_seconds: dict = field(default_factory=dict)
    shipped_bytes: int = 0
    returned_bytes: int = 0
    ship_seconds: float = 0.0
    workers_lost: list = field(default_factory=list)
    tasks_rerun: int = 0
    strata_rederived: int = 0
    rays: int = 0

    def as_report(self) -> dict:
        return {"address": self.address, "workers": self.workers, "tasks": self.tasks, "task_kinds": self.task_kinds,
                "task_seconds": {k: round(v, 6) for k, v in self.task_seconds.items()},
                "shipped_bytes": int(self.shipped_bytes), "returned_bytes": int(self.returned_bytes),
                "ship_seconds": round(self.ship_seconds, 6),
                "workers_lost": sorted(self.workers_lost), "tasks_rerun": int(self.tasks_rerun),
                "strata_rederived": int(self.strata_rederived), "rays": int(self.rays)}


class ClusterBackend:
    """Runs a bake's passes on the cluster (core.estimate_job.EstimateJob.run_passes).

    The passes are also built here, for their layout (work items and the values array):
    a worker builds the same pass from the same spec and computes the items' values.
    """

    def __init__(self, session: ClusterSession, statistics: ClusterStatistics):
        self.session = session
        self.statistics = statistics
        self._scene = None
        self._levels = []
        self._strata = []
        self._number = itertools.count()
        self.rays = 0  # traced by the workers for this bake (or frame)
        statistics.address = session.address
        for address, threads in session.workers().items():
            statistics.workers[address] = threads

    def ship_scene(self, job):
        """Ship the scene of an EstimateJob to every worker (once per bake or frame)."""
        payload = ScenePayload(uuid.uuid4().hex, job.settings, job.geometry, job.scene_lights,
                               [(t.lightmap.instance_index, t.lightmap.resolution, t.lightmap.corner_uvs,
                                 t.texels.footprint_width, t.lights) for t in job.targets])
        self._scene = self._ship(payload)
        self._levels = []
        self._key = payload.key

    def _ship(self, data):
        """A future of `data` on every worker, for tasks to read: the result of a task that
        returns it, not scattered data.  A scheduler's active memory manager may drop
        copies no task is waiting for (the bake's own LocalCluster does not), and
        scattered data whose last copy dies with its worker is lost, failing every task
        that reads it; a task's result is computed again from the task, which the
        scheduler keeps."""
        start = time.perf_counter()
        self.statistics.shipped_bytes += pickled_bytes(data)
        client = self.session.client
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Dask's "large graph" warning: the data travels once, in the task
            future = client.submit(_shipped, data, key=f"gibake-data-{uuid.uuid4().hex}", pure=False)
        _distributed().wait(future)
        # A copy on every worker, so that tasks spread rather than queue where the data is.
        client.replicate([future])
        self.statistics.ship_seconds += time.perf_counter() - start
        return future

    def _ship_levels(self, job):
        """Ship the lightmap levels the workers do not have yet."""
        levels = [] if job.levels is None else job.levels.hit_light.levels
        for level in levels[len(self._levels):]:
            self._levels.append(self._ship(level))

    def run_passes(self, job, specs, message, work):
        """As EstimateJob.run_passes, on the cluster: a generator yielding progress,
        returning the passes' values."""
        client = self.session.client
        self._ship_levels(job)
        passes = [make_pass(job, spec) for spec in specs]
        futures = {}
        for number, (spec, texel_pass) in enumerate(zip(specs, passes)):
            items = texel_pass.items
            for first in range(0, len(items), ITEMS_PER_TASK):
                indices = list(range(first, min(first + ITEMS_PER_TASK, len(items))))
                cost = sum((items[i].stop - items[i].start) * texel_pass.rays.samples for i in indices)
                key = f"gibake-{self._key}-{next(self._number)}"
                future = client.submit(run_items, self._scene, spec, indices, list(self._levels), key=key,
                                       priority=cost, retries=2)
                futures[future] = (number, indices, cost)
        start_work = job.done_work
        # closing: a caller that stops taking steps (the operator's cancel) still cancels
        # the tasks left, at once.
        with closing(self._completed(futures, job.should_stop)) as finished:
            for (number, indices, _), values, fraction in finished:
                texel_pass = passes[number]
                for index, value in zip(indices, values):
                    texel_pass.values[texel_pass.items[index]] = value
                job.done_work = start_work + work * fraction
                yield (job.done_work / job.total_work, message)
        job.done_work = start_work + work
        return [p.values for p in passes]

    def _completed(self, futures, should_stop):
        """Yield (the task's entry in `futures`, its values, fraction of the cost done) as
        tasks finish, counting each worker's tasks, seconds and rays; raises BakeCancelled
        when should_stop() turns True after a task.  futures: {future: (…, cost)} of tasks
        returning (values, worker, seconds, rays).  Whatever ends the run, the tasks left
        are cancelled and reruns and lost workers noted."""
        distributed = _distributed()
        total = max(1.0, float(sum(entry[-1] for entry in futures.values())))
        done = 0.0
        remaining = set(futures)
        statistics = self.statistics
        try:
            for future, (values, worker, seconds, rays) in distributed.as_completed(futures, with_results=True):
                remaining.discard(future)
                entry = futures[future]
                statistics.tasks[worker] = statistics.tasks.get(worker, 0) + 1
                kinds = statistics.task_kinds.setdefault(_task_kind(future.key), {})
                kinds[worker] = kinds.get(worker, 0) + 1
                statistics.task_seconds[worker] = statistics.task_seconds.get(worker, 0.0) + seconds
                statistics.rays += rays
                statistics.returned_bytes += pickled_bytes(values)
                self.rays += rays
                done += entry[-1]
                yield entry, values, done / total
                if should_stop is not None and should_stop():
                    raise BakeCancelled("bake cancelled")
        finally:
            if remaining:
                self.session.client.cancel(list(remaining))
            self._note_reruns_and_lost_workers(list(futures))

    def cache_strata(self, job, order):
        """A core.irradiance_cache.TexelIrradianceCache's `remote` for target `order`: its
        record chunks as tasks here."""
        strata = CacheStrata(self, job, order)
        self._strata.append(strata)
        return strata

    def release_cache_strata(self):
        """Free the strata the workers keep for this bake (or frame)."""
        self._strata = []
        try:
            self.session.client.run(_free_strata, self._key)
        except Exception:  # noqa: BLE001 - a worker gone with its memory; the bake's result stands
            pass

    def pbgi_renderer(self):
        """A core.pbgi.PbgiScene's `remote`: its renders as receiver-chunk tasks here."""
        return PbgiRenderer(self)

    def _note_reruns_and_lost_workers(self, futures):
        """Count the tasks the scheduler ran more than once (their worker died) and note
        the workers gone, in one round trip to the scheduler (the cache's rounds are
        many and short); asked while the futures are held, as the scheduler forgets
        released tasks."""
        keys = {f.key for f in futures}

        def ask(dask_scheduler, keys=keys):
            tasks = dask_scheduler.tasks
            return (sum(1 for key in keys if key in tasks and tasks[key].suspicious),
                    {address: worker.nthreads for address, worker in dask_scheduler.workers.items()})

        try:
            reruns, now = self.session.client.run_on_scheduler(ask)
        except Exception:  # noqa: BLE001 - the count is for the report; the bake is done
            return
        self.statistics.tasks_rerun += reruns
        for address in self.statistics.workers:
            if address not in now and address not in self.statistics.workers_lost:
                self.statistics.workers_lost.append(address)
        for address, threads in now.items():
            self.statistics.workers.setdefault(address, threads)


def _task_kind(key) -> str:
    """What a task of this backend does, from its key: 'ic' (cache records), 'pbgi'
    (receiver chunks) or 'texels' (texel passes' work items)."""
    part = str(key).split("-")[1:2]
    return part[0] if part and part[0] in ("ic", "pbgi") else "texels"


def pickled_bytes(data) -> int:
    """Bytes of `data` pickled (arrays counted by their buffers, not copied)."""
    buffers = []
    header = pickle.dumps(data, protocol=5, buffer_callback=buffers.append)
    return len(header) + sum(buffer.raw().nbytes for buffer in buffers)


class CacheStrata:
    """A TexelIrradianceCache's record chunks on the cluster (its `remote`): placement's
    chunks as tasks, each worker keeping the strata of the chunks it ran; each later
    evaluation (records_at) as tasks on the worker holding them.  What comes back: the
    radii's ingredients per record, then per evaluation each record's irradiance and
    gradients (84 bytes).  place_round and records_round do the same for several caches
    in one round of tasks."""

    def __init__(self, backend: ClusterBackend, job, order: int):
        self.backend, self.job, self.order = backend, job, order
        self.shading = None
        self.tasks = []  # (chunks, the worker that ran them), in record order

    def records(self, cache, level, with_hemisphere):
        return records_round([(cache, level, with_hemisphere)])[0]


def _run_round(backend, job, tasks):
    """tasks: [(submit(cost) → future, cost)]; their values in order once all are done
    (cancel: BakeCancelled)."""
    futures = {submit(cost): (number, cost) for number, (submit, cost) in enumerate(tasks)}
    results = [None] * len(tasks)
    with closing(backend._completed(futures, job.should_stop)) as finished:
        for (number, _), values, _ in finished:
            results[number] = values
    return results


def place_round(requests):
    """Placement iterations of caches on the cluster (their `remote` a CacheStrata of one
    backend), as one round of tasks: requests [(cache, RecordChunks, StrataShading)];
    returns each request's chunk summaries (TexelIrradianceCache.placed_chunks')."""
    strata = requests[0][0].remote
    backend, job = strata.backend, strata.job
    client = backend.session.client
    backend._ship_levels(job)
    statistics = backend.statistics
    workers = max(1, len(statistics.workers) - len(statistics.workers_lost))
    chunk_count = sum(len(chunks) for _, chunks, _ in requests)
    size = max(1, min(CHUNKS_PER_TASK, -(-chunk_count // (2 * workers))))
    tasks, groups = [], []
    for number, (cache, chunks, shading) in enumerate(requests):
        order = cache.remote.order
        cache.remote.shading = shading
        for first in range(0, len(chunks), size):
            group = chunks[first:first + size]

            def submit(cost, group=group, shading=shading, order=order):
                statistics.shipped_bytes += pickled_bytes((group, shading))
                return client.submit(place_chunks, backend._scene, list(backend._levels), order, group, shading,
                                     key=f"gibake-ic-{backend._key}-{next(backend._number)}", priority=cost,
                                     retries=2)

            tasks.append((submit, sum(len(chunk.rows) for chunk in group)))
            groups.append((number, group))
    summaries = [[] for _ in requests]
    for (number, group), (values, holder) in zip(groups, _run_round(backend, job, tasks)):
        cache, _, shading = requests[number]
        summaries[number].extend(values)
        if shading.keep:
            cache.remote.tasks.append((group, holder))
    return summaries


def records_round(requests):
    """Evaluations of caches on the cluster as one round of tasks, each on the worker
    keeping its chunks: requests [(cache, level, with_hemisphere)] (records_at's);
    returns each request's (irradiance, rotational, translational) per chunk."""
    strata = requests[0][0].remote
    backend, job = strata.backend, strata.job
    client = backend.session.client
    backend._ship_levels(job)
    statistics = backend.statistics
    tasks, owners = [], []
    for number, (cache, level, with_hemisphere) in enumerate(requests):
        remote = cache.remote
        for group, holder in remote.tasks:
            def submit(cost, group=group, holder=holder, remote=remote, cache=cache, level=level,
                       with_hemisphere=with_hemisphere):
                radii = [cache.radii[chunk.records] for chunk in group]
                statistics.shipped_bytes += pickled_bytes((group, radii))
                return client.submit(chunk_records, backend._scene, list(backend._levels), remote.order, group,
                                     remote.shading, level, with_hemisphere, radii,
                                     key=f"gibake-ic-{backend._key}-{next(backend._number)}", priority=cost,
                                     retries=2, workers=[holder], allow_other_workers=True)

            tasks.append((submit, sum(len(chunk.rows) for chunk in group)))
            owners.append(number)
    parts = [[] for _ in requests]
    for number, (values, rederived) in zip(owners, _run_round(backend, job, tasks)):
        parts[number].extend(values)
        statistics.strata_rederived += rederived
    return parts


class PbgiRenderer:
    """Renders a PbgiScene's receivers on the cluster: the tree and the micro-buffer are
    shipped once per scene, each render's receivers and radiance once per render, and
    every task renders PBGI_ITEMS_PER_TASK of the scene's receiver chunks with the same
    kernel as this machine (each receiver independent of the others: the same values).
    The weights each receiver saw come back with its values, so the bounces re-read them
    here."""

    def __init__(self, backend: ClusterBackend):
        self.backend = backend
        self._fixed = None

    def render(self, scene, points, fixed, per_render, items, outputs, should_stop):
        """core.pbgi.PbgiScene._render's chunks (items: (start, stop) receiver ranges) on
        the cluster, written into `outputs` (light, world, covered arrays); a generator
        yielding the fraction done, returning each item's record triple in order."""
        backend = self.backend
        client = backend.session.client
        if self._fixed is None:
            self._fixed = backend._ship(fixed)
        points_future, render_future = backend._ship(points), backend._ship(per_render)
        futures = {}
        for first in range(0, len(items), PBGI_ITEMS_PER_TASK):
            chunk = items[first:first + PBGI_ITEMS_PER_TASK]
            cost = sum(stop - start for start, stop in chunk)
            key = f"gibake-pbgi-{backend._key}-{next(backend._number)}"
            future = client.submit(render_receivers, self._fixed, points_future, render_future, chunk, key=key,
                                   priority=cost, retries=2)
            futures[future] = (first, chunk, cost)
        results = [None] * len(items)
        with closing(backend._completed(futures, should_stop)) as finished:
            for (first, chunk, _), values, fraction in finished:
                for offset, ((start, stop), (record, rows)) in enumerate(zip(chunk, values)):
                    results[first + offset] = record
                    for out, part in zip(outputs, rows):
                        out[start:stop] = part
                yield fraction
        return results


# --- on the workers ---------------------------------------------------------------------

_contexts = {}
# A worker runs as many tasks at once as it has threads: the first ones of a bake must not
# each build the context or a pass.
_building = threading.Lock()


class WorkerContext:
    """A worker's copy of a bake: what core.passes.make_pass reads (settings, geometry,
    targets, scene_lights, tracer, levels), rebuilt from a ScenePayload."""

    def __init__(self, payload: ScenePayload):
        from .contact import contact_probe_for
        from .gather import LightmapLevels
        from .targets import TargetLightmap, TargetWork
        from .texels import rasterize_texels, texel_surface
        from .timing import Stopwatch
        from .tracer import Tracer

        import numpy as np

        self.settings = payload.settings
        self.geometry = geometry = payload.geometry
        self.scene_lights = payload.scene_lights
        self.timer = Stopwatch()
        self.tracer = Tracer(geometry.vertices, geometry.triangles, threads=1)
        self.pool = self.tracer.pool
        self.targets = []
        for index, resolution, corner_uvs, footprint_width, lights in payload.targets:
            texels = rasterize_texels(np.asarray(corner_uvs)[geometry.kept_local_triangles[index]], resolution,
                                      resolution, footprint_width)
            start, _ = geometry.instance_triangle_ranges[index]
            lightmap = TargetLightmap(geometry.instances[index].name, index, resolution, texels.count,
                                      corner_uvs=corner_uvs)
            self.targets.append(TargetWork(lightmap, texels, texel_surface(texels, geometry, start),
                                           contact_probe_for(geometry, index), lights))
        self.levels = LightmapLevels(self)
        self._passes = {}
        self._caches = {}
        # (target, placement iteration, chunk number) → core.irradiance_cache._StrataBatch
        self.strata = {}

    def tracers(self):
        """Every tracer of this context: the scene's, the contact probes' and the targets' AO
        tracers (core.culling), those made so far."""
        tracers = [self.tracer] + [t.contact_probe.tracer for t in self.targets if t.contact_probe is not None]
        return tracers + [t.ao_tracer for t in self.targets if t.ao_tracer is not None and t.ao_tracer is not self.tracer]

    def hit_light(self, levels):
        """The core.gather.HitLight of the bake's levels so far (`levels`, as shipped)."""
        if len(levels) > len(self.levels.hit_light.levels):
            self.levels.hit_light.levels = list(levels)
        return self.levels.hit_light

    def cache(self, order):
        """Target `order`'s TexelIrradianceCache (before placement: what a chunk reads)."""
        from .methods.ic import target_cache

        with _building:
            cache = self._caches.get(order)
            if cache is None:
                cache = self._caches[order] = target_cache(self, order)
        return cache

    def texel_pass(self, spec, levels):
        self.hit_light(levels)
        # Parameters may hold arrays (adaptive sampling's rows to refine): keyed by their bytes.
        key = (spec.kind, spec.target, pickle.dumps(sorted(spec.params.items()), protocol=pickle.HIGHEST_PROTOCOL))
        with _building:
            texel_pass = self._passes.get(key)
            if texel_pass is None:
                texel_pass = self._passes[key] = make_pass(self, spec)
        return texel_pass


def _one_kernel_thread():
    """Compiled kernels run on the task's own thread: a worker runs a task per thread it
    has (one per core), and kernels spreading over every core besides spin against each
    other and the other tasks (a kernel launch took 5–10× as long on a busy worker).
    numba's setting is per calling thread; kernels give the same values on any count."""
    import numba

    if numba.get_num_threads() != 1:
        numba.set_num_threads(1)


def _context(payload):
    _one_kernel_thread()
    with _building:
        context = _contexts.get(payload.key)
        if context is None:
            while len(_contexts) >= CONTEXTS_KEPT:
                _contexts.pop(next(iter(_contexts)))
            context = _contexts[payload.key] = WorkerContext(payload)
    return context


def run_items(payload, spec, indices, levels):
    """A task: the values of work items `indices` of the pass of `spec`, computed on this
    worker; returns (values, this worker's address, seconds, rays traced)."""
    start = time.perf_counter()
    context = _context(payload)
    texel_pass = context.texel_pass(spec, levels)
    tracers = context.tracers()
    rays_before = sum(t.rays_traced_by_this_thread() for t in tracers)
    values = [texel_pass.bake_item(index) for index in indices]
    rays = sum(t.rays_traced_by_this_thread() for t in tracers) - rays_before
    return values, _worker_address(), time.perf_counter() - start, rays


def render_receivers(fixed, points, per_render, chunk):
    """A task: PBGI receiver ranges `chunk` ((start, stop) pairs) rendered on this worker;
    returns ([(the weights it saw, (light, world, covered) rows) per range], this worker's
    address, seconds, rays traced: none)."""
    import numpy as np

    from .pbgi_raster import render_range

    start_time = time.perf_counter()
    _one_kernel_thread()
    count = len(points[0])
    outputs = (np.zeros((count, 3)), np.zeros((count, 3)), np.zeros(count))
    values = []
    for start, stop in chunk:
        record = render_range(start, stop, *points, *fixed, *per_render, *outputs)
        values.append((record, tuple(out[start:stop].copy() for out in outputs)))
    return values, _worker_address(), time.perf_counter() - start_time, 0


def _worker_address():
    """This Dask worker's address (a process id outside a worker)."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"pid {os.getpid()}"


def _shipped(data):
    """A task: `data` (ClusterBackend._ship)."""
    return data


def _rays_now(context):
    return sum(t.rays_traced_by_this_thread() for t in context.tracers())


def place_chunks(payload, levels, order, chunks, shading):
    """A task: record chunks (core.irradiance_cache.RecordChunk) of target `order` traced
    and shaded as StrataShading `shading` says, kept here unless shading.keep is False;
    returns ((each chunk's radii ingredients, this worker's address), this worker's
    address, seconds, rays traced)."""
    start = time.perf_counter()
    context = _context(payload)
    rays_before = _rays_now(context)
    cache = context.cache(order)
    hit_light = context.hit_light(levels) if shading.gathered else None
    batches, summaries = cache.placed_chunks(chunks, shading, hit_light)
    if shading.keep:
        for chunk, batch in zip(chunks, batches):
            context.strata[(order, chunk.iteration, chunk.number)] = batch
    address = _worker_address()
    return (summaries, address), address, time.perf_counter() - start, _rays_now(context) - rays_before


def chunk_records(payload, levels, order, chunks, shading, level, with_hemisphere, radii):
    """A task: the records' (irradiance, rotational, translational gradients) of record
    chunks of target `order` at `level` (TexelIrradianceCache.records_at), from the
    strata this worker kept, or made again here as place_chunks made them (their worker
    died, or the scheduler moved the task); radii: the records' final radii per chunk.
    Returns ((values per chunk, chunks made again), this worker's address, seconds, rays
    traced)."""
    start = time.perf_counter()
    context = _context(payload)
    rays_before = _rays_now(context)
    cache = context.cache(order)
    hit_light = context.hit_light(levels) if shading.gathered else None
    missing = [chunk for chunk in chunks if (order, chunk.iteration, chunk.number) not in context.strata]
    if missing:
        batches, _ = cache.placed_chunks(missing, shading, hit_light)
        for chunk, batch in zip(missing, batches):
            context.strata[(order, chunk.iteration, chunk.number)] = batch
    batches = [context.strata[(order, chunk.iteration, chunk.number)] for chunk in chunks]
    values = cache.batch_records(batches, radii, level, hit_light, with_hemisphere)
    return (values, len(missing)), _worker_address(), time.perf_counter() - start, _rays_now(context) - rays_before


def _free_strata(key):
    """Drop the strata and caches this worker keeps for the bake `key`."""
    context = _contexts.get(key)
    if context is not None:
        context.strata.clear()
        context._caches.clear()
