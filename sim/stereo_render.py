"""Rendered rectified stereo pairs of the scene: procedural texture, water, sensor noise.

Each pixel's ray is cast with the scene's ray caster (Embree) from the left and from
the right camera centre (:mod:`merrow.vision.camera` for the geometry). The surface
hit gets an albedo from a procedural texture of its *world* position, so a point
looks the same from every viewpoint and features are stable between frames:
multi-octave value noise on a hashed 3D lattice, darkened by sharp-edged spots (the
level set of a finer noise, like marine growth), with the detail finer than a few
pixels at the hit's range faded to its mean (no aliasing shimmer between the views).

Water follows the single-scattering image model: the surface radiance is attenuated
with ``exp(-c r)`` over the range ``r`` and replaced by the veiling light
(backscatter) ``B``: ``I = albedo * T + B * (1 - T)``, ``T = exp(-c r)``. The
attenuation coefficient comes from the visibility ``V`` (the range at which contrast
falls to 2 %, Koschmieder): ``c = ln(50) / V``. Rays that hit nothing within
``max_range`` see ``B``. Sensor noise is Gaussian (read noise plus a shot-noise
term), seeded, and the image is quantised to 8 bits.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from merrow.frames import FloatArray, Pose
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import StereoRenderSettings
from merrow.vision.camera import StereoCameraSettings, right_camera_pose

GreyImage = NDArray[np.uint8]

# An octave is kept in full when its wavelength spans at least this many pixels, faded
# out linearly down to half of it.
_OCTAVE_PIXELS = 4.0


@numba.njit(cache=True, inline="always")
def _lattice(ix: np.int64, iy: np.int64, iz: np.int64, salt: np.int64) -> float:
    # A 64-bit integer hash (splitmix-style mixing) of a lattice point, to [0, 1).
    h = ix * np.int64(0x9E3779B1) + iy * np.int64(0x85EBCA77) + iz * np.int64(0xC2B2AE3D) + salt
    h = (h ^ (h >> np.int64(30))) * np.int64(-4658895280553007687)  # 0xBF58476D1CE4E5B9
    h = (h ^ (h >> np.int64(27))) * np.int64(-7723592293110705685)  # 0x94D049BB133111EB
    h = h ^ (h >> np.int64(31))
    return float(h & np.int64(0xFFFFFF)) / 16777216.0


@numba.njit(cache=True, inline="always")
def _octave(x: float, y: float, z: float, salt: np.int64) -> float:
    """Value noise in [0, 1] on the unit lattice, smoothstep-interpolated (continuous slope)."""
    fx, fy, fz = math.floor(x), math.floor(y), math.floor(z)
    ix, iy, iz = np.int64(fx), np.int64(fy), np.int64(fz)
    tx, ty, tz = x - fx, y - fy, z - fz
    sx = tx * tx * (3.0 - 2.0 * tx)
    sy = ty * ty * (3.0 - 2.0 * ty)
    sz = tz * tz * (3.0 - 2.0 * tz)
    a = _lattice(ix, iy, iz, salt) + sx * (_lattice(ix + 1, iy, iz, salt) - _lattice(ix, iy, iz, salt))
    b = _lattice(ix, iy + 1, iz, salt) + sx * (_lattice(ix + 1, iy + 1, iz, salt) - _lattice(ix, iy + 1, iz, salt))
    c = _lattice(ix, iy, iz + 1, salt) + sx * (_lattice(ix + 1, iy, iz + 1, salt) - _lattice(ix, iy, iz + 1, salt))
    d = _lattice(ix, iy + 1, iz + 1, salt) + sx * (
        _lattice(ix + 1, iy + 1, iz + 1, salt) - _lattice(ix, iy + 1, iz + 1, salt)
    )
    e = a + sy * (b - a)
    f = c + sy * (d - c)
    return e + sz * (f - e)


@numba.njit(cache=True, inline="always")
def _normal_quantile(p: float) -> float:
    # Logistic approximation of the standard normal quantile (good to ~0.05 in 0.05..0.95).
    p = min(0.999, max(0.001, p))
    return 0.5513 * math.log(p / (1.0 - p))


@numba.njit(cache=True)
def _texture(
    points: NDArray[np.float64],
    footprint: NDArray[np.float64],
    scale: float,
    octaves: int,
    persistence: float,
    spot_scale: float,
    spot_cover: float,
    seed: int,
) -> NDArray[np.float64]:
    """Texture in [0, 1] at (N, 3) points: fractal value noise darkened by sharp-edged spots.

    An octave whose wavelength covers fewer than ``_OCTAVE_PIXELS`` pixel footprints is
    faded to its mean; the spots' edges are as soft as one footprint.
    """
    n = points.shape[0]
    out = np.empty(n)
    base_salt = np.int64(seed) * np.int64(1000003)
    for i in range(n):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        total = 0.0
        weight = 0.0
        amplitude = 1.0
        wavelength = scale
        for octave in range(octaves):
            fade = min(1.0, max(0.0, 2.0 * wavelength / (_OCTAVE_PIXELS * footprint[i]) - 1.0))
            value = 0.5
            if fade > 0.0:
                salt = base_salt + np.int64(octave) * np.int64(7919)
                value = 0.5 + fade * (_octave(px / wavelength, py / wavelength, pz / wavelength, salt) - 0.5)
            total += amplitude * value
            weight += amplitude
            amplitude *= persistence
            wavelength *= 0.5
        base = min(1.0, max(0.0, 0.5 + 2.0 * (total / weight - 0.5)))
        # Spots: level set of a two-octave noise, edge width about one footprint.
        salt = base_salt + np.int64(104729)
        field = 0.65 * _octave(px / spot_scale, py / spot_scale, pz / spot_scale, salt) + 0.35 * _octave(
            2.0 * px / spot_scale, 2.0 * py / spot_scale, 2.0 * pz / spot_scale, salt + np.int64(1)
        )
        width = 0.5 * footprint[i] / spot_scale + 0.02
        # The field is near-normal about 0.5 with std ~0.12: threshold at its (1 - cover) quantile.
        threshold = 0.5 + 0.12 * _normal_quantile(1.0 - spot_cover)
        t = min(1.0, max(0.0, (field - threshold + width) / (2.0 * width)))
        spot = t * t * (3.0 - 2.0 * t)
        # Spots smaller than a pixel average out: blend them towards their mean cover.
        visible = min(1.0, max(0.0, 2.0 * spot_scale / (_OCTAVE_PIXELS * footprint[i]) - 1.0))
        spot = visible * spot + (1.0 - visible) * spot_cover
        out[i] = base * (1.0 - 0.7 * spot) + 0.3 * spot * (1.0 - base)
    return out


def surface_albedo(points: FloatArray, footprint: FloatArray, settings: StereoRenderSettings) -> FloatArray:
    """Albedo (0..1) of the procedural texture at world points (N, 3), NED (m).

    Args:
        points: Surface points in the world.
        footprint: (N,) size of a pixel on the surface at each point (m); octaves
            finer than a few footprints are faded out. Use a tiny value for the full texture.
        settings: Texture settings.
    """
    texture = _texture(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(footprint, dtype=np.float64),
        settings.texture_scale,
        settings.texture_octaves,
        settings.texture_persistence,
        settings.spot_scale,
        settings.spot_cover,
        settings.texture_seed,
    )
    return settings.albedo_min + (settings.albedo_max - settings.albedo_min) * texture


class StereoRenderer:
    """Renders rectified grey stereo pairs of a scene.

    Attributes:
        scene: The scene the rays are cast against.
        camera: Stereo camera geometry (image size, field of view, baseline, mount).
        settings: Water, texture and noise.
    """

    def __init__(
        self,
        scene: Scene,
        settings: StereoRenderSettings | None = None,
        camera: StereoCameraSettings | None = None,
        seed: int = 0,
    ) -> None:
        """Set up the renderer.

        Args:
            scene: The scene to image.
            settings: Water, texture and noise; defaults when None.
            camera: Camera geometry; defaults when None.
            seed: Seed of the sensor noise.
        """
        self.scene = scene
        self.settings = settings if settings is not None else StereoRenderSettings()
        self.camera = camera if camera is not None else StereoCameraSettings()
        self.intrinsics = self.camera.intrinsics
        self._rng = np.random.default_rng(seed)
        optical = self.intrinsics.ray_directions()  # (H*W, 3) unit, optical frame
        mount_rays = optical[:, [2, 0, 1]]  # OPTICAL_TO_MOUNT @ v: (z, x, y)
        self._rays_columns: FloatArray = np.ascontiguousarray(mount_rays.T)
        # Size of one pixel on a surface at unit range, facing the camera (m / m).
        self._pixel_angle: FloatArray = optical[:, 2] ** 2 / self.intrinsics.fx

    def camera_pose(self, body_pose: Pose) -> Pose:
        """World pose of the left camera mount for a vehicle pose (NED)."""
        return Pose.from_matrix(body_pose.matrix() @ self.camera.mount_pose.matrix())

    def render(self, camera_pose: Pose) -> tuple[GreyImage, GreyImage]:
        """Render one rectified pair.

        Args:
            camera_pose: World pose of the left camera mount (x axis = viewing direction), NED.

        Returns:
            ``(left, right)`` grey images, (H, W) uint8.
        """
        right = right_camera_pose(camera_pose, self.camera.baseline)
        return self._render_one(camera_pose), self._render_one(right)

    def render_body(self, body_pose: Pose) -> tuple[GreyImage, GreyImage]:
        """Render the pair seen from a vehicle pose (body FRD in NED)."""
        return self.render(self.camera_pose(body_pose))

    def radiance(self, camera_pose: Pose) -> FloatArray:
        """Noise-free image (H, W) in [0, 1] seen from a camera mount pose (world, NED)."""
        s = self.settings
        rotation = camera_pose.rotation
        directions = (rotation @ self._rays_columns).T
        distance = self.scene.raycast_from(camera_pose.position, directions.astype(np.float32), s.max_range)
        hit = np.isfinite(distance)
        image = np.full(distance.shape, s.backscatter)
        r = distance[hit]
        points = camera_pose.position + directions[hit] * r[:, None]
        albedo = surface_albedo(points, r * self._pixel_angle[hit], s)
        transmission = np.exp(-s.attenuation * r)
        image[hit] = albedo * transmission + s.backscatter * (1.0 - transmission)
        return image.reshape(self.intrinsics.height, self.intrinsics.width)

    def _render_one(self, camera_pose: Pose) -> GreyImage:
        s = self.settings
        image = self.radiance(camera_pose)
        sigma = np.sqrt(s.read_noise**2 + s.shot_noise**2 * image)
        noisy = image + sigma * self._rng.standard_normal(image.shape)
        return np.clip(np.rint(noisy * 255.0), 0, 255).astype(np.uint8)
