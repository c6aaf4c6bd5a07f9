"""The simulated stereo head of ``sensing: stereo``: rendered pairs through merrow's vision front end.

The head is the depth camera (:class:`merrow.sim.depth_camera.DepthCamera`): the same
field of view, mount, tilt servo and range, with images ``factor`` times larger on each
axis. Each pair is rendered at the true camera pose (:mod:`merrow.sim.stereo_render`)
and goes through :class:`merrow.vision.frontend.StereoFrontEnd`, the code a vehicle runs
on its own camera: OpenCV SGBM depth and stereo visual odometry. What the map and the
estimator get is what OpenCV made of the images, never the ray cast itself.

The SGBM depth is reduced to the depth camera's size (each pixel the median of its
block where most of the block matched and the matches agree, :meth:`StereoCamera._reduce`)
and put in the :class:`~merrow.types.DepthFrame` convention,
with the frame's range ``R`` the shorter of the camera's range (and the water's
visibility) and the head's range for the map
(:meth:`~merrow.sim.sensor_settings.StereoSettings.map_range`, where the depth's
standard deviation ``sigma(z) = z^2 / (fx b) * disparity_std`` reaches
``max_depth_std``):

* a depth ``z <= R`` is kept;
* a depth with ``z - 3 sigma(z) >= R`` becomes ``+inf`` (nothing up to ``R`` along that ray);
* open water (a textureless pixel far from every match,
  :attr:`~merrow.vision.settings.SgbmSettings.open_water_px`) stays ``+inf``;
* a depth in between, or another pixel without a match, is ``nan`` (no information);
* a depth below ``min_range`` becomes ``nan``.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from merrow.frames import FloatArray, Pose
from merrow.sim.depth_camera import DepthCamera
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import StereoSettings
from merrow.sim.stereo_render import StereoRenderer
from merrow.types import DepthFrame, StereoPair, VisualOdometrySample
from merrow.vision.frontend import StereoFrontEnd, StereoFrontEndSettings


class StereoCamera:
    """Rendered stereo pairs of the depth camera's view, turned into depth and odometry by OpenCV.

    Attributes:
        settings: The stereo settings.
        depth_camera: The camera whose geometry, servo and range the head shares.
        renderer: Draws the pairs.
        front_end: SGBM depth and visual odometry (as on a vehicle).
        last_pair: The last rendered pair, None before the first.
    """

    def __init__(
        self,
        settings: StereoSettings,
        depth_camera: DepthCamera,
        scene: Scene,
        seed: int,
        *,
        visibility: float | None = None,
    ) -> None:
        """Set up the head.

        Args:
            settings: Rate, image factor, baseline, rendering, matcher and odometry.
            depth_camera: The camera the head shares its geometry, servo and range with.
            scene: The scene to image.
            seed: Seed of the image noise.
            visibility: The water's visibility (m), which replaces the rendering's own;
                None keeps ``settings.render.visibility``.
        """
        self.settings = settings
        self.depth_camera = depth_camera
        config = depth_camera.config
        camera = settings.camera(config)
        render = settings.render if visibility is None else replace(settings.render, visibility=float(visibility))
        self.renderer = StereoRenderer(scene, render, camera, seed=seed)
        self.front_end = StereoFrontEnd(
            StereoFrontEndSettings(
                camera=camera, sgbm=settings.sgbm, odometry=settings.odometry, depth_every=settings.depth_every
            )
        )
        self.last_pair: StereoPair | None = None
        self.max_range = min(depth_camera.max_range, settings.map_range(config))
        """The frames' ``max_range`` (m): the camera's (with the visibility), or the head's for the map."""
        self._depth_std_per_z2 = settings.depth_std_per_z2(config)

    def capture(self, t: float, body_pose: Pose) -> tuple[DepthFrame | None, VisualOdometrySample | None]:
        """Render one pair at the true vehicle pose and run the front end on it.

        Args:
            t: Capture time (s).
            body_pose: True vehicle pose (body FRD in NED).

        Returns:
            ``(depth frame or None, odometry sample or None)``: the depth frame at the
            depth camera's size, stamped with the true camera pose (as the ideal camera's,
            for coverage; the map places it by the estimate) and the mount at capture;
            no odometry sample for the first pair.
        """
        camera = self.depth_camera
        camera.slew(t)
        mount = camera.mount
        camera_pose = camera.camera_pose(body_pose)
        left, right = self.renderer.render(camera_pose)
        self.last_pair = StereoPair(float(t), left, right)
        frame, sample = self.front_end.process(t, left, right, camera_pose=camera_pose, mount=mount)
        if frame is None:
            return None, sample
        depth = self._reduce(frame.depth)
        with np.errstate(invalid="ignore"):
            no_return = np.isposinf(depth)  # open water (merrow.vision.depth)
            beyond = depth > self.max_range
            clear = no_return | (beyond & (depth - 3.0 * self._depth_std_per_z2 * depth * depth >= self.max_range))
            depth[beyond] = np.nan
            depth[clear] = np.inf
            depth[depth < camera.config.min_range] = np.nan
        reduced = DepthFrame(
            t=float(t),
            camera_pose=camera_pose,
            intrinsics=camera.intrinsics,
            depth=depth,
            max_range=self.max_range,
            mount=mount,
        )
        return reduced, sample

    def _reduce(self, depth: FloatArray) -> FloatArray:
        """Each ``factor`` x ``factor`` block's median depth where its matches agree, else nan.

        A block keeps its median when most of its pixels have a depth and they spread by
        no more than the depth's own three sigma: an isolated false match (SGBM's
        speckle at range) does not reach the map as a phantom surface. A block of open
        water (``+inf`` in most pixels) stays ``+inf``.
        """
        f = self.settings.factor
        if f == 1:
            return depth.copy()
        h, w = depth.shape
        blocks = depth.reshape(h // f, f, w // f, f).transpose(0, 2, 1, 3).reshape(h // f, w // f, f * f)
        count = f * f
        with warnings.catch_warnings(), np.errstate(invalid="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)  # all-nan blocks: nan, as meant
            finite = np.isfinite(blocks)
            matched = np.where(finite, blocks, np.nan)
            median = np.nanmedian(matched, axis=2)
            spread = np.nanmax(matched, axis=2) - np.nanmin(matched, axis=2)
            agree = (finite.sum(axis=2) * 2 > count) & (spread <= 3.0 * self._depth_std_per_z2 * median * median)
            water = np.isposinf(blocks).sum(axis=2) * 2 > count
        out = np.full(median.shape, np.nan)
        out[agree] = median[agree]
        out[water] = np.inf
        return out
