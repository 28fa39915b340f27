"""Every setting of a bake, declared once, and `BakeSettings`, the values the core reads.

The common settings are declared here; each method declares its own group in its module
(core.methods, through core.estimator).  `all_settings()` lists them all in the order the
command line's help, the panel and the README show them.  `BakeSettings` is a dataclass
with one field per setting of scope 'bake', made from the declarations.
"""

import dataclasses
from functools import lru_cache

from .errors import BakeInputError
from .estimator import estimator_named, estimators
from .memory import MAX_RESOLUTION
from .schema import Choice, FromScene, Setting
from .unwrap import UNWRAP_QUALITIES

LIGHTING_CHOICES = (
    Choice("ao", "Ambient Occlusion", "Occlusion within the AO distance, 1 = unoccluded"),
    Choice("direct", "Direct Light",
           "Irradiance / π from lights and the world, as Cycles' Diffuse bake (Direct, no Color)"),
    Choice("indirect", "Indirect Light", "Irradiance / π of light that bounced, as Cycles' Diffuse bake (Indirect)"),
    Choice("full", "Full Light", "Direct and indirect light together"),
)
LIGHT_LIGHTINGS = ("direct", "indirect", "full")
GI_LIGHTINGS = ("indirect", "full")

# Passes that only feed a later pass's lookups (the direct light of an indirect-only bake,
# gathers before the last) take this share of the rays, at least this many: each of their
# texels is averaged with the many others the next pass's rays reach.
INTERMEDIATE_PASS_FRACTION = 0.25
INTERMEDIATE_PASS_MIN_SAMPLES = 4


def pass_samples(samples: int, bounce: int, last: int) -> int:
    """Rays per texel of gather pass `bounce` (0: the direct pass): the last one shows;
    earlier ones only feed the next pass's lookups."""
    if bounce == last:
        return int(samples)
    return max(min(int(samples), INTERMEDIATE_PASS_MIN_SAMPLES), int(round(samples * INTERMEDIATE_PASS_FRACTION)))


def _common_before_method():
    return (
        Setting("lighting", "choice", "ao", "what the lightmap holds: AO, or direct, indirect or all light "
                "(irradiance / π)", choices=LIGHTING_CHOICES, panel="main"),
    )


def _method_setting():
    choices = tuple(Choice(e.name, e.label, e.description) for e in estimators().values())
    return Setting("method", "choice", "brute", "estimator: " + ", ".join(
        f"`{e.name}` {e.summary}" for e in estimators().values()), choices=choices, panel="main")


def _common_after_method():
    return (
        Setting("objects", "names", None, "objects to bake (a name given twice is baked once, with a warning); "
                "everything the render sees occludes whether baked or not (README: What is baked)", scope="job",
                ui=False, metavar="NAME", default_text="every mesh object enabled for rendering whose evaluated "
                "mesh has faces, holdouts left out"),
        Setting("uv_source", "choice", "auto", "where the lightmap's UVs come from", scope="job", panel="uv",
                label="UV Source", choices=(
                    Choice("auto", "Auto", "The 'GIBake' UV map if the object has it, else an xatlas unwrap"),
                    Choice("existing", "Existing UV Map", "The UV map named by UV Map"),
                    Choice("xatlas", "xatlas Unwrap", "Always a new xatlas unwrap (stored as UV map 'GIBake')"))),
        Setting("uv_map", "text", "UVMap", "the existing UV map to bake onto with `--uv-source existing` "
                "(giving `--uv-map` alone implies it)", scope="job", panel="uv", label="UV Map", metavar="NAME",
                shown_when=("uv_source", "existing")),
        Setting("size_mode", "choice", "resolution", "how each lightmap's size is chosen", scope="job",
                panel="quality", cli=False, label="Size", choices=(
                    Choice("resolution", "Resolution", "Same texels per side for every object"),
                    Choice("density", "Texel Density", "Texels per metre of surface, rounded to a power of two"))),
        Setting("resolution", "int", 256, "texels per side", minimum=1, maximum=MAX_RESOLUTION, soft_min=16,
                soft_max=4096, metavar="N", panel="quality", shown_when=("size_mode", "resolution")),
        Setting("texel_density", "float", 32.0, "texels per metre of surface, rounded to a power of two",
                scope="job", minimum=0.01, soft_max=1024.0, panel="quality", cli=False, label="Texels per Metre",
                shown_when=("size_mode", "density")),
        Setting("min_resolution", "int", 32, "smallest texels per side by texel density", scope="job", minimum=1,
                maximum=MAX_RESOLUTION, panel="quality", cli=False, label="Resolution Min",
                shown_when=("size_mode", "density")),
        Setting("max_resolution", "int", 2048, "largest texels per side by texel density", scope="job",
                minimum=1, maximum=MAX_RESOLUTION, panel="quality", cli=False, label="Resolution Max",
                shown_when=("size_mode", "density")),
        Setting("samples", "int", 128, "rays per texel (AO: cosine-weighted hemisphere rays; direct: footprint "
                "samples, each sampling every light once; indirect: the gather's or the paths' rays)", minimum=1,
                maximum=1 << 20, soft_max=4096, unit="rays", metavar="N", panel="quality"),
        Setting("direct_samples", "int", 0, "rays per texel for the direct light", minimum=0, maximum=1 << 20,
                soft_max=4096, unit="rays", lightings=LIGHT_LIGHTINGS, metavar="N", panel="quality",
                default_text="0: `--samples`, a quarter of them (at least 4) for `indirect`, which only looks it "
                             "up (an eighth with `--method pbgi`, whose surfels average it)"),
        Setting("bounces", "int", 4, "diffuse bounces of indirect light", minimum=0, maximum=1024,
                lightings=GI_LIGHTINGS, metavar="N", panel="quality", from_scene=FromScene(
                    "diffuse_bounces", "use_scene_bounces", "Scene Bounces",
                    "Use Render › Light Paths › Diffuse bounces, as a Cycles bake of this file does",
                    "the scene's Light Paths › Diffuse, as Cycles")),
        Setting("ao_distance", "float", 10.0, "AO ray length", minimum=0.0, soft_max=100.0, unit="m",
                lightings=("ao",), panel="quality", label="AO Distance", metavar="D", from_scene=FromScene(
                    "ao_distance", "use_world_ao_distance", "World AO Distance",
                    "Use World › Light Settings › Distance, as Cycles' AO bake does",
                    "the scene's World › Light Settings › Distance, as Cycles")),
        Setting("adaptive_threshold", "float", 0.0, "adaptive sampling: a texel whose relative noise after a "
                "quarter of its rays (at least 8) is below this gets no more rays, the others get the rest (as "
                "Cycles' noise threshold)", minimum=0.0, maximum=1.0, soft_max=0.1, zero="off", methods=("brute",),
                lightings=LIGHT_LIGHTINGS, panel="quality", label="Noise Threshold", metavar="T"),
        Setting("debug_samples", "text", "", "a PNG per object into this folder: the rays each texel received "
                "with adaptive sampling (white: the most)", metavar="PATH", ui=False, methods=("brute",),
                lightings=LIGHT_LIGHTINGS),
        Setting("denoise", "bool", False, "denoise the lightmaps (Intel Open Image Denoise's lightmap filter, "
                "UV charts apart; README: Denoising)", panel="quality"),
        Setting("seed", "int", 0, "random seed; the same seed gives the same image for any thread count",
                minimum=0, maximum=(1 << 31) - 1, panel="quality", metavar="S"),
        Setting("threads", "int", 0, "worker threads", minimum=0, maximum=1024, zero="all cores",
                panel="quality", metavar="T"),
        Setting("cluster", "text", "", "bake on a Dask cluster: a scheduler's address (tcp://host:8786), or "
                "local:N for N local worker processes; the images are the same as this machine's", scope="job",
                panel="quality", metavar="ADDRESS", default_text="this machine"),
        Setting("margin", "int", 4, "dilation around UV charts", minimum=0, maximum=64, unit="texels",
                panel="uv", metavar="PX"),
        Setting("unwrap_quality", "choice", "balanced", "how hard xatlas works on new unwraps: `fast` small "
                "charts, `balanced` xatlas' own charts up to 1000 triangles and bounded above, `best` xatlas' own "
                "charts at every size and its exhaustive packing (minutes on 100 k triangles)", panel="uv",
                label="Unwrap Quality", choices=tuple(Choice(q.name, q.label, q.help)
                                                      for q in UNWRAP_QUALITIES.values())),
        Setting("out", "text", "out", "output folder", scope="job", ui=False, metavar="DIR",
                default_text="`out/`"),
        Setting("output_dir", "text", "//gibake/", "folder of the lightmap images ('//' is the .blend's folder; "
                "packed into an unsaved file)", scope="job", cli=False, panel="output", label="Output"),
        Setting("image_format", "choice", "exr_half", "file format of the lightmap images", scope="job",
                cli=False, panel="output", label="Format", choices=(
                    Choice("exr_half", "OpenEXR Half", "16-bit float EXR"),
                    Choice("exr_float", "OpenEXR Float", "32-bit float EXR"),
                    Choice("png16", "PNG 16-bit", "16-bit PNG (AO only: values in [0, 1])"))),
        Setting("save", "flag", False, "store new unwraps as UV map `GIBake` and save the .blend", scope="job",
                ui=False, default_text="off: the .blend is never written"),
        Setting("changed_only", "flag", False, "bake only the objects whose lightmap in the output folder is out "
                "of date (its content key, stored in the image, differs: README, Incremental re-bake); the others "
                "keep their files", scope="job", ui=False, default_text="off: every object is baked"),
        Setting("quiet", "flag", False, "print only errors", scope="job", ui=False),
    )


@lru_cache(maxsize=None)
def all_settings() -> tuple:
    """Every Setting: the common ones, then each method's group in menu order."""
    common = _common_before_method() + (_method_setting(),) + _common_after_method()
    grouped = []
    for estimator in estimators().values():
        for setting in estimator.settings:
            if setting.group != estimator.name:
                raise RuntimeError(f"setting {setting.name} of method {estimator.name} is in group {setting.group}")
            grouped.append(setting)
    every = common + tuple(grouped)
    names = [s.name for s in every]
    if len(set(names)) != len(names):
        raise RuntimeError("two settings share a name")
    return every


def setting_named(name: str) -> Setting:
    return next(s for s in all_settings() if s.name == name)


def bake_settings() -> tuple:
    """The settings the core reads (BakeSettings' fields), in declaration order."""
    return tuple(s for s in all_settings() if s.scope == "bake")


def applies(setting: Setting, method: str, lighting: str) -> bool:
    """Whether a bake with this method and lighting reads the setting."""
    if setting.group not in ("common", method):
        return False
    if setting.methods is not None and method not in setting.methods:
        return False
    return setting.lightings is None or lighting in setting.lightings


class _BakeSettingsMethods:
    def validate(self):
        """Raise BakeInputError (one line naming the setting) for any unacceptable value."""
        for setting in bake_settings():
            setting.check(getattr(self, setting.name))
        estimator = estimator_named(self.method)
        if self.lighting not in estimator.lightings:
            raise BakeInputError(f"method '{self.method}' cannot bake {self.lighting} "
                                 f"(it bakes {', '.join(estimator.lightings)})")
        estimator.check(self)

    @property
    def texel_samples(self) -> int:
        """Footprint rays per texel for the direct light: what the lightmap shows needs a
        texel's worth; for 'indirect' it only feeds the first bounce's lookups."""
        if self.lighting == "indirect":
            return int(self.direct_samples) or pass_samples(self.samples, 0, -1)
        return int(self.direct_samples) or int(self.samples)

    @property
    def thread_count(self) -> int:
        from .scheduler import default_thread_count

        return int(self.threads) or default_thread_count()

    def as_report(self) -> dict:
        """The settings as report.json lists them (threads resolved)."""
        return {**dataclasses.asdict(self), "threads": self.thread_count}


BakeSettings = dataclasses.make_dataclass(
    "BakeSettings", [(s.name, object, dataclasses.field(default=s.default)) for s in bake_settings()],
    bases=(_BakeSettingsMethods,), namespace={"__module__": __name__, "__doc__": (
        "What the core reads of a bake's settings: one field per Setting of scope 'bake' "
        "(core.settings.all_settings), defaulting to its declared default.")})

