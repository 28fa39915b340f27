"""Light sources in Blender's units, and how much light each gives a surface point.

Blender's numbers are converted exactly as Cycles converts them, so a gibake lightmap and a
Cycles bake of the same file agree (tests/test_cycles_direct.py bakes both):

* point (and spot) of power P [W] and radius r: radiant intensity P / (4π) W/sr; with a
  radius, a disk of radius r facing the receiver with radiance P / (4π · π r²), so the
  irradiance at distance d is P / (4π (d² + r²)) at normal incidence.  (Cycles' bakes
  match the facing disk, not a sphere's P / (4π d²): docs/design_notes.md, Lights.)
* spot: a point light whose emission is cut to a cone of full angle `spot_size`, with
  Cycles' smoothstep edge over the fraction `spot_blend` of (1 − cos ½ spot_size).
* sun of strength S [W/m²]: irradiance S at normal incidence, from a disk of angular
  diameter `angle`.
* area of power P [W] and area A (square, rectangle, disk, ellipse): radiance P / (π A),
  one-sided, emitting along the light's local −Z (so it emits exactly P watts).
* world of colour C and strength k: a uniform sky of radiance C·k; an environment
  texture gives radiance by direction (core.environment).
* emissive materials (Emission colour × strength): their triangles emit that radiance
  from both sides, as Cycles' mesh lights do.

Colours are linear RGB; powers multiply the colour.  Every function here is pure NumPy.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .sampling import sample_discrete
from .vectors import dot


@dataclass
class PointLight:
    """position (3,) float64 world; radius ≥ 0; power (3,) W per channel (colour × energy)."""

    name: str
    position: np.ndarray
    radius: float
    power: np.ndarray
    casts_shadow: bool = True


@dataclass
class SpotLight(PointLight):
    """A point light limited to a cone around `direction` (unit (3,), where it points)."""

    direction: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    spot_size: float = math.pi / 4.0
    spot_blend: float = 0.15


@dataclass
class SunLight:
    """direction (3,) unit, *toward* which the light travels; strength (3,) W/m²;
    angle: angular diameter in radians."""

    name: str
    direction: np.ndarray
    strength: np.ndarray
    angle: float
    casts_shadow: bool = True


@dataclass
class AreaLight:
    """centre (3,); axis_u, axis_v (3,) half-extent vectors in the light's plane; normal (3,)
    unit emission direction (the light's −Z); shape 'SQUARE', 'RECTANGLE', 'DISK' or
    'ELLIPSE'; power (3,) W."""

    name: str
    centre: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    normal: np.ndarray
    shape: str
    power: np.ndarray
    casts_shadow: bool = True

    @property
    def area(self) -> float:
        full = 4.0 * float(np.linalg.norm(self.axis_u) * np.linalg.norm(self.axis_v))
        return full * (math.pi / 4.0 if self.shape in ("DISK", "ELLIPSE") else 1.0)

    @property
    def radiance(self):
        # A one-sided Lambertian emitter of radiance L and area A emits π L A watts.
        return self.power / (math.pi * max(self.area, 1e-30))


@dataclass
class EmissiveTriangles:
    """Every emitting triangle of the scene, sampled as one light.

    corners: (m, 3, 3) float64 scene-space positions; normals: (m, 3) unit;
    radiance: (m, 3) emitted radiance (for a textured emitter its mean over the triangle,
    which only sets how often it is picked); areas: (m,).  scene_triangles: (m,) int the
    rows' scene triangle indices, and geometry the SceneGeometry they belong to (for
    textured emission, core.geometry.SceneGeometry.emission_at, and for cosine rays that
    hit an emitter); both None for a bare set of triangles.
    """

    name: str
    corners: np.ndarray
    normals: np.ndarray
    radiance: np.ndarray
    casts_shadow: bool = True
    scene_triangles: np.ndarray = None
    geometry: object = None

    def __post_init__(self):
        edges = np.cross(self.corners[:, 1] - self.corners[:, 0], self.corners[:, 2] - self.corners[:, 0])
        self.areas = 0.5 * np.linalg.norm(edges, axis=1)
        # Triangles are picked in proportion to the power they emit (area × mean radiance),
        # so small bright emitters get their share of samples.
        power = self.areas * self.radiance.mean(axis=1)
        self.cdf = np.cumsum(power) / max(power.sum(), 1e-300)
        self.probabilities = power / max(power.sum(), 1e-300)
        # Scene triangle → row, for cosine rays that hit an emitter (MIS); −1: not emitting.
        self.row_of_triangle = None
        if self.scene_triangles is not None and self.geometry is not None:
            self.row_of_triangle = np.full(self.geometry.triangle_count, -1, dtype=np.int64)
            self.row_of_triangle[self.scene_triangles] = np.arange(len(self.scene_triangles))

    @property
    def power(self):
        return (self.areas[:, None] * self.radiance).sum(axis=0) * math.pi

    def radiance_at(self, rows, w1, w2):
        """Emitted radiance at points of rows (m,) with barycentric weights w1, w2 (m,) of
        corners 1 and 2: (m, 3) float64."""
        if self.geometry is None or not self.geometry.has_emission_textures:
            return self.radiance[rows]
        return self.geometry.emission_at(self.scene_triangles[rows], w1, w2)

    def area_pdf(self, rows):
        """Area pdf (m,) of sample_emissive_triangles at points of rows (m,)."""
        return self.probabilities[rows] / np.maximum(self.areas[rows], 1e-300)

    @classmethod
    def from_geometry(cls, geometry):
        """The emitting triangles of a SceneGeometry, or None when nothing emits."""
        emission = geometry.triangle_emission
        if emission is None or not np.any(emission > 0):
            return None
        rows = np.flatnonzero(np.any(emission > 0, axis=1))
        corners = geometry.vertices[geometry.triangles[rows]].astype(np.float64)
        radiance = geometry.mean_triangle_emission(rows)
        return cls("emission", corners, geometry.geometric_normals[rows].astype(np.float64),
                   radiance, scene_triangles=rows, geometry=geometry)


def sample_emissive_triangles(light: EmissiveTriangles, u0, u1, u2):
    """Points on emitting triangles, triangles chosen by power: (points (m, 3), rows (m,),
    barycentric weights of corners 1 and 2 (m,), (m,)).  u0 picks the triangle, u1, u2 the
    point (uniform by area); u1 None: u0 rescaled within the picked triangle's step of
    the CDF (sample_discrete), so a stratified u0 stratifies the point too."""
    index, across = sample_discrete(light.cdf, light.probabilities, u0)
    root = np.sqrt(across if u1 is None else u1)
    b0, b1 = 1.0 - root, u2 * root
    b2 = 1.0 - b0 - b1
    c = light.corners[index]
    points = c[:, 0] * b0[:, None] + c[:, 1] * b1[:, None] + c[:, 2] * b2[:, None]
    return points, index, b1, b2


@dataclass
class WorldLight:
    """The world: a uniform sky of radiance (3,) = colour × strength, or, with an
    `environment` (core.environment.EnvironmentMap), radiance by direction; `radiance` is
    then the environment's mean over the sphere (what reports and `is_dark` read)."""

    radiance: np.ndarray
    environment: object = None

    @classmethod
    def from_environment(cls, environment):
        return cls(np.asarray(environment.mean_radiance, dtype=np.float64), environment)

    @property
    def is_black(self) -> bool:
        return not np.any(np.asarray(self.radiance) > 0)

    def radiance_toward(self, directions):
        """Radiance arriving from directions (m, 3): (m, 3) float64."""
        if self.environment is None:
            return np.broadcast_to(np.asarray(self.radiance, dtype=np.float64), (len(directions), 3))
        return self.environment.radiance(directions)


@dataclass
class SceneLights:
    """What lights a scene: the lights above (scene space) and a WorldLight or None."""

    lights: list = field(default_factory=list)
    world: object = None

    @property
    def is_dark(self) -> bool:
        world_dark = self.world is None or not np.any(self.world.radiance > 0)
        return world_dark and not any(np.any(_light_power(light) > 0) for light in self.lights)


def _light_power(light):
    return light.strength if isinstance(light, SunLight) else np.asarray(light.power)


def as_world_light(world):
    """A WorldLight, or None for no world or a black one; accepts None, a (3,) radiance of a
    uniform sky (the estimators' older argument) or a WorldLight."""
    if world is None:
        return None
    if not isinstance(world, WorldLight):
        world = WorldLight(np.asarray(world, dtype=np.float64))
    return None if world.is_black else world


def point_radiant_intensity(power):
    """W/sr of a point or spot light of `power` W (Cycles: strength / (4π))."""
    return np.asarray(power, dtype=np.float64) / (4.0 * math.pi)


def spot_attenuation(light: SpotLight, to_receiver):
    """Cycles' spot cone: smoothstep over the blend band inside cos(½ spot_size).

    to_receiver: (..., 3) unit vectors from the light to the receiver.  Returns (...,).
    """
    cos_half = math.cos(0.5 * light.spot_size)
    cosine = dot(to_receiver, np.asarray(light.direction, dtype=np.float64))
    smooth = (1.0 - cos_half) * light.spot_blend
    if smooth <= 0.0:
        return (cosine > cos_half).astype(np.float64)
    t = np.clip((cosine - cos_half) / smooth, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def sample_facing_disk(centre, radius, receivers, u1, u2):
    """Uniform points on the disk of `radius` around `centre` that faces each receiver.

    receivers: (m, 3).  Returns (points (m, 3), disk normals toward the receivers (m, 3)).
    """
    from .sampling import orthonormal_basis

    toward = receivers - centre
    toward /= np.maximum(np.linalg.norm(toward, axis=1, keepdims=True), 1e-30)
    t, b = orthonormal_basis(toward.astype(np.float32))
    r = radius * np.sqrt(u1)
    phi = 2.0 * math.pi * u2
    points = centre + (r * np.cos(phi))[:, None] * t + (r * np.sin(phi))[:, None] * b
    return points, toward


def sample_cone_about(axis, cos_max, u1, u2):
    """Directions uniform in the cone of half-angle acos(cos_max) about one unit `axis`
    (3,): (m, 3) float64 from uniform u1, u2 (m,).  The sun's disk: its frame is built
    once, not per sample."""
    from .sampling import orthonormal_basis

    axis = np.asarray(axis, dtype=np.float64)
    t, b = (x[0].astype(np.float64) for x in orthonormal_basis(axis[None].astype(np.float32)))
    out = np.empty((len(u1), 3))
    _cone_directions(np.ascontiguousarray(u1, np.float64), np.ascontiguousarray(u2, np.float64), float(cos_max),
                     t, b, axis, out)
    return out


@njit(nogil=True, cache=True)
def _cone_directions(u1, u2, cos_max, t, b, axis, out):
    """sample_cone_about's arithmetic per sample, compiled: with NumPy's (m, 3)
    temporaries it was a visible share of direct light at low sample counts
    (docs/design_notes.md, Lights)."""
    for i in range(u1.shape[0]):
        cos_t = 1.0 - u1[i] * (1.0 - cos_max)
        sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
        phi = 2.0 * math.pi * u2[i]
        x, y = sin_t * math.cos(phi), sin_t * math.sin(phi)
        for k in range(3):
            out[i, k] = x * t[k] + y * b[k] + cos_t * axis[k]


def sample_area_light(light: AreaLight, u1, u2):
    """Uniform points on the light's surface: (..., 3) float64."""
    if light.shape in ("DISK", "ELLIPSE"):
        r = np.sqrt(u1)
        phi = 2.0 * math.pi * u2
        a, b = r * np.cos(phi), r * np.sin(phi)
    else:
        a, b = 2.0 * u1 - 1.0, 2.0 * u2 - 1.0
    return light.centre + a[..., None] * light.axis_u + b[..., None] * light.axis_v


def intersect_area_light(light: AreaLight, origins, directions):
    """Where rays meet the emitting (front) side of an area light: distances (m,) float64,
    inf where they miss it (behind the light, outside its shape, or travelling away).

    origins, directions: (m, 3) float32 or float64, directions unit (float32 is widened
    as astype(float64) would).  Area lights are not geometry in the tracer, so the
    cosine rays of MIS find them here.
    """
    out = np.empty(len(origins), np.float64)
    centre, normal, axis_u, axis_v = (np.asarray(x, dtype=np.float64)
                                      for x in (light.centre, light.normal, light.axis_u, light.axis_v))
    _area_light_distances(np.ascontiguousarray(origins), np.ascontiguousarray(directions), centre, normal, axis_u,
                          axis_v, light.shape in ("DISK", "ELLIPSE"), out)
    return out


@njit(nogil=True, cache=True)
def _area_light_distances(origins, directions, centre, normal, axis_u, axis_v, disk, out):
    """intersect_area_light per ray, compiled: every cosine ray of a cache record's strata
    and of a texel's hemisphere asks it, and in NumPy its dozen (m, 3) temporaries cost
    more than the rays' shading beside it.  The same operations in the same order as
    the array form it replaced, so the same bits."""
    uu = max(axis_u[0] * axis_u[0] + axis_u[1] * axis_u[1] + axis_u[2] * axis_u[2], 1e-300)
    vv = max(axis_v[0] * axis_v[0] + axis_v[1] * axis_v[1] + axis_v[2] * axis_v[2], 1e-300)
    for i in range(origins.shape[0]):
        o0, o1, o2 = np.float64(origins[i, 0]), np.float64(origins[i, 1]), np.float64(origins[i, 2])
        d0, d1, d2 = np.float64(directions[i, 0]), np.float64(directions[i, 1]), np.float64(directions[i, 2])
        facing = d0 * normal[0] + d1 * normal[1] + d2 * normal[2]  # < 0: toward the front
        out[i] = np.inf
        if not facing < 0.0:
            continue
        distance = ((centre[0] - o0) * normal[0] + (centre[1] - o1) * normal[1] + (centre[2] - o2) * normal[2]) / facing
        if not (distance > 0.0 and distance < np.inf):
            continue
        l0 = o0 + d0 * distance - centre[0]
        l1 = o1 + d1 * distance - centre[1]
        l2 = o2 + d2 * distance - centre[2]
        a = (l0 * axis_u[0] + l1 * axis_u[1] + l2 * axis_u[2]) / uu
        b = (l0 * axis_v[0] + l1 * axis_v[1] + l2 * axis_v[2]) / vv
        if (a * a + b * b <= 1.0) if disk else (abs(a) <= 1.0 and abs(b) <= 1.0):
            out[i] = distance