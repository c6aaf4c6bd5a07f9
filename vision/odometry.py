"""Stereo visual odometry with OpenCV: KLT-tracked corners, stereo triangulation, PnP with RANSAC.

Every frame pair is a keyframe. On each pair:

1. Corners (Shi-Tomasi, ``cv2.goodFeaturesToTrack``) are found in the left image and
   matched into the right image along the same row by pyramidal Lucas-Kanade, started
   from the SGBM disparity when there is one; a match is kept when it stays on its row
   and agrees with the SGBM disparity. Its 3D point (left optical frame) follows from
   the disparity: ``z = fx * baseline / d``.
2. The previous pair's 3D points are tracked into the current left image by KLT with a
   forward-backward check; ``cv2.solvePnPRansac`` finds the motion ``X_now = R X_prev + t``
   and ``cv2.solvePnPRefineLM`` refines it on the inliers.
3. A weighted Gauss-Newton refinement follows, each reprojection weighted by the
   inverse of its covariance ``pixel_std^2 I + J_X Sigma_X J_X^T`` (tracking noise plus
   the stereo point's uncertainty from ``pixel_std`` and ``disparity_std``). The
   covariance of the six motion parameters is the inverse information
   ``(sum J^T W J)^-1`` (``J`` from ``cv2.projectPoints``), scaled up by the inliers'
   normalised residual ``chi^2 / (2 n - 6)`` when it exceeds 1; it is mapped to the
   output's ``[dx, dy, dz, droll, dpitch, dyaw]`` by the Jacobian of that mapping
   (central differences).

Output frame convention (the same as :mod:`merrow.sim.visual_odometry` and the EKF's
relative VO update, :meth:`merrow.estimation.ekf.NavigationEkf`): ``delta`` is the pose
of the *body* (FRD) at the current keyframe expressed in the body frame at the previous
keyframe, ``delta.position = R_prev^T (p_now - p_prev)`` and ``delta.rpy`` the ZYX angles
of ``R_prev^T R_now``. The camera motion is moved to the body with the left camera's
mount: ``D_body = C_prev D_optical C_now^-1``, ``C`` the optical frame in the body at
each pair (they differ while a tilt servo turns the camera).

Failure (``valid=False``) is reported with a reason in :attr:`StereoVisualOdometry.status`
when too few corners have stereo depth (open water, turbidity, a blank view), too
few are tracked, RANSAC keeps too few inliers, or the motion is implausible. After a
failure the next sample is relative to the failed pair (its ``t_previous`` says so),
like the simulated odometry, and the EKF re-clones its keyframe pose on every sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from merrow.frames import FloatArray, Pose, wrap_angle
from merrow.types import VisualOdometrySample
from merrow.vision.camera import StereoCameraSettings, camera_matrix, optical_in_body
from merrow.vision.settings import StereoVoSettings

# Covariance of an invalid sample (never fused: the EKF skips invalid samples first).
_INVALID_COVARIANCE = np.diag([1e4] * 6)
_DIFFERENCE_STEP = 1e-6


@dataclass(frozen=True)
class VoStatus:
    """What the last frame pair gave the odometry.

    Attributes:
        t: Time of the pair (s).
        valid: Whether a valid sample came out of it.
        reason: ``"ok"``, ``"first_frame"``, ``"few_stereo_points"`` (of the previous
            pair), ``"few_tracked"``, ``"pnp_failed"``, ``"few_inliers"`` or ``"implausible_motion"``.
        stereo_points: Corners of this pair with stereo depth (for the next sample).
        tracked: Previous corners tracked into this pair.
        inliers: PnP inliers.
        residual_scale: Square root of the normalised residual ``chi^2 / (2 n - 6)`` of
            the inliers (1 when they scatter as the noise model says); nan without a solution.
    """

    t: float
    valid: bool
    reason: str
    stereo_points: int = 0
    tracked: int = 0
    inliers: int = 0
    residual_scale: float = math.nan


@dataclass
class _Keyframe:
    t: float
    image: NDArray[np.uint8]
    pixels: NDArray[np.float32]  # (N, 1, 2) left pixels
    points: FloatArray  # (N, 3) left optical frame (m)
    disparities: FloatArray  # (N,) stereo disparity of each point (px)
    optical_in_body: FloatArray  # (4, 4) the left optical frame in the body at this pair (a tilt moves it)


class StereoVisualOdometry:
    """Frame-to-frame stereo visual odometry on rectified grey pairs.

    Attributes:
        camera: Stereo camera geometry and mount.
        settings: Tracking and estimation settings.
        status: What the last pair gave (None before the first).
    """

    def __init__(self, camera: StereoCameraSettings, settings: StereoVoSettings | None = None) -> None:
        """Set up the odometry.

        Args:
            camera: Stereo camera geometry (intrinsics, baseline) and the left camera's mount.
            settings: Tracking and estimation settings; defaults when None.
        """
        self.camera = camera
        self.settings = settings if settings is not None else StereoVoSettings()
        self.status: VoStatus | None = None
        self._k = camera_matrix(camera.intrinsics)
        self._focal_baseline = camera.focal_baseline
        self._optical_in_body = optical_in_body(camera.mount_pose)
        s = self.settings
        self._klt_window = (s.klt_window, s.klt_window)
        self._klt_criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.01)
        self._previous: _Keyframe | None = None
        self._guess: tuple[FloatArray, FloatArray] | None = None

    def reset(self) -> None:
        """Forget the previous pair: the next pair starts over (no sample)."""
        self._previous = None
        self._guess = None
        self.status = None

    def process(
        self,
        t: float,
        left: NDArray[np.uint8],
        right: NDArray[np.uint8],
        disparity: FloatArray | None = None,
        mount: Pose | None = None,
    ) -> VisualOdometrySample | None:
        """Take one rectified pair.

        Args:
            t: Capture time (s), increasing.
            left: Left grey image (H, W) uint8.
            right: Right grey image (H, W) uint8.
            disparity: SGBM disparity of the pair (px, nan where none) to seed and check
                the stereo matches; None matches without it.
            mount: The left camera's mount in the body (FRD) at this pair, for a camera
                on a tilt servo; None is the camera settings' fixed mount.

        Returns:
            None for the first pair, else the motion since the previous pair (``valid``
            False on failure; :attr:`status` tells why).
        """
        t = float(t)
        optical = self._optical_in_body if mount is None else optical_in_body(mount)
        keyframe = self._stereo_points(t, left, right, disparity, optical)
        previous, self._previous = self._previous, keyframe
        if previous is None:
            self.status = VoStatus(t, False, "first_frame", stereo_points=len(keyframe.points))
            return None
        sample, status = self._motion(previous, keyframe)
        self.status = status
        return sample

    def _track(
        self,
        image: NDArray[np.uint8],
        target: NDArray[np.uint8],
        points: NDArray[np.float32],
        guess: NDArray[np.float32] | None = None,
    ) -> tuple[NDArray[np.float32], NDArray[np.uint8], NDArray[np.float32]]:
        """Pyramidal Lucas-Kanade of ``points`` from ``image`` into ``target`` (from ``guess`` when given)."""
        flags = cv2.OPTFLOW_USE_INITIAL_FLOW if guess is not None else 0
        moved, found, error = cv2.calcOpticalFlowPyrLK(
            image,
            target,
            points,
            guess.copy() if guess is not None else None,
            winSize=self._klt_window,
            maxLevel=self.settings.klt_levels,
            criteria=self._klt_criteria,
            flags=flags,
        )
        return np.asarray(moved, np.float32), np.asarray(found, np.uint8), np.asarray(error, np.float32)

    def _stereo_points(
        self,
        t: float,
        left: NDArray[np.uint8],
        right: NDArray[np.uint8],
        disparity: FloatArray | None,
        optical: FloatArray,
    ) -> _Keyframe:
        s = self.settings
        empty = _Keyframe(t, left, np.zeros((0, 1, 2), np.float32), np.zeros((0, 3)), np.zeros(0), optical)
        corners = cv2.goodFeaturesToTrack(
            left, s.max_features, s.quality_level, s.min_feature_distance, blockSize=s.feature_block_size
        )
        if corners is None or len(corners) == 0:
            return empty
        points32: NDArray[np.float32] = np.asarray(corners, dtype=np.float32)
        u, v = points32[:, 0, 0], points32[:, 0, 1]
        prior = np.full(len(points32), self._focal_baseline / 3.0)
        sgbm = np.full(len(points32), np.nan)
        if disparity is not None:
            sgbm = disparity[np.rint(v).astype(int), np.rint(u).astype(int)]
            prior = np.where(np.isfinite(sgbm), sgbm, prior)
        guess = points32.copy()
        guess[:, 0, 0] -= prior.astype(np.float32)
        matched, found, _ = self._track(left, right, points32, guess)
        d = u - matched[:, 0, 0]
        keep = (found[:, 0] == 1) & (np.abs(matched[:, 0, 1] - v) < s.stereo_row_px) & (d > 0)
        if disparity is not None:
            keep &= np.isfinite(sgbm) & (np.abs(d - np.nan_to_num(sgbm)) < s.sgbm_agreement_px)
        with np.errstate(divide="ignore"):
            z = self._focal_baseline / np.where(d > 0, d, np.nan)
        keep &= (z >= s.min_depth) & (z <= s.max_depth)
        if not keep.any():
            return empty
        k = self._k
        z, uk, vk = z[keep], u[keep].astype(float), v[keep].astype(float)
        points = np.stack([(uk - k[0, 2]) / k[0, 0] * z, (vk - k[1, 2]) / k[1, 1] * z, z], axis=1)
        return _Keyframe(t, left, points32[keep], points, d[keep].astype(float), optical)

    def _motion(self, previous: _Keyframe, current: _Keyframe) -> tuple[VisualOdometrySample, VoStatus]:
        s = self.settings
        t = current.t
        n_stereo = len(current.points)

        def fail(reason: str, tracked: int = 0, inliers: int = 0) -> tuple[VisualOdometrySample, VoStatus]:
            self._guess = None
            sample = VisualOdometrySample(
                t=t, t_previous=previous.t, delta=Pose(), covariance=_INVALID_COVARIANCE.copy(), valid=False
            )
            return sample, VoStatus(t, False, reason, n_stereo, tracked, inliers)

        if len(previous.points) < s.min_stereo_points:
            return fail("few_stereo_points")
        tracked, found, _ = self._track(previous.image, current.image, previous.pixels)
        back, found_back, _ = self._track(current.image, previous.image, tracked)
        error = np.linalg.norm((back - previous.pixels)[:, 0], axis=1)
        ok = (found[:, 0] == 1) & (found_back[:, 0] == 1) & (error < s.forward_backward_px)
        h, w = current.image.shape
        ok &= (tracked[:, 0, 0] >= 0) & (tracked[:, 0, 0] <= w - 1) & (tracked[:, 0, 1] >= 0)
        ok &= tracked[:, 0, 1] <= h - 1
        n_tracked = int(ok.sum())
        if n_tracked < s.min_inliers:
            return fail("few_tracked", n_tracked)
        objects = previous.points[ok]
        pixels = tracked[ok, 0].astype(np.float64)
        if self._guess is not None:
            rvec0, tvec0 = self._guess[0].copy(), self._guess[1].copy()
        else:
            rvec0, tvec0 = np.zeros((3, 1)), np.zeros((3, 1))
        success, rvec, tvec, inliers = cv2.solvePnPRansac(
            objects,
            pixels,
            self._k,
            None,
            rvec0,
            tvec0,
            useExtrinsicGuess=self._guess is not None,
            iterationsCount=s.ransac_iterations,
            reprojectionError=s.ransac_threshold_px,
            confidence=s.ransac_confidence,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )
        if not success or inliers is None:
            return fail("pnp_failed", n_tracked)
        index = inliers[:, 0]
        if len(index) < s.min_inliers:
            return fail("few_inliers", n_tracked, len(index))
        refined_r, refined_t = cv2.solvePnPRefineLM(objects[index], pixels[index], self._k, None, rvec, tvec)
        rvec_lm, tvec_lm = np.asarray(refined_r, dtype=float), np.asarray(refined_t, dtype=float)
        # Re-select the inliers at the refined motion, then the weighted refinement on them.
        projected, _ = cv2.projectPoints(objects, rvec_lm, tvec_lm, self._k, None)
        residual = np.linalg.norm(projected[:, 0] - pixels, axis=1)
        index = np.flatnonzero(residual < s.ransac_threshold_px)
        if len(index) < s.min_inliers:
            return fail("few_inliers", n_tracked, len(index))
        disparities = previous.disparities[ok][index]
        rvec, tvec, parameter_covariance, scale = self._weighted_refinement(
            objects[index], disparities, pixels[index], rvec_lm, tvec_lm
        )
        if not np.all(np.isfinite(parameter_covariance)):
            return fail("pnp_failed", n_tracked, len(index))
        delta, to_output = _body_delta(
            rvec[:, 0], tvec[:, 0], previous.optical_in_body, np.asarray(np.linalg.inv(current.optical_in_body), float)
        )
        if (
            float(np.linalg.norm(delta.position)) > s.max_translation
            or math.degrees(float(np.linalg.norm(rvec))) > s.max_rotation_deg
        ):
            return fail("implausible_motion", n_tracked, len(index))
        covariance = to_output @ parameter_covariance @ to_output.T
        covariance = 0.5 * (covariance + covariance.T)
        self._guess = (rvec.copy(), tvec.copy())
        sample = VisualOdometrySample(t=t, t_previous=previous.t, delta=delta, covariance=covariance, valid=True)
        return sample, VoStatus(t, True, "ok", n_stereo, n_tracked, len(index), scale)

    def _point_covariances(self, objects: FloatArray, disparities: FloatArray) -> FloatArray:
        """(N, 3, 3) covariance of the stereo points from the pixel and disparity noise."""
        s = self.settings
        k = self._k
        z = objects[:, 2]
        cov = np.zeros((len(objects), 3, 3))
        cov[:, 0, 0] = (s.pixel_std * z / k[0, 0]) ** 2
        cov[:, 1, 1] = (s.pixel_std * z / k[1, 1]) ** 2
        # X is proportional to 1 / d: dX/dd = -X / d.
        scaled = objects / disparities[:, None]
        cov += (s.disparity_std**2) * np.einsum("ni,nj->nij", scaled, scaled)
        return cov

    def _weighted_refinement(
        self, objects: FloatArray, disparities: FloatArray, pixels: FloatArray, rvec: FloatArray, tvec: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """Gauss-Newton on the reprojections, each weighted by its own covariance.

        A point's reprojection covariance is ``pixel_std^2 I + J_X Sigma_X J_X^T``: the
        tracking noise now plus the stereo point's own uncertainty (far points count
        less). The motion covariance is the inverse information, scaled up by the
        normalised residual ``chi^2 / (2 n - 6)`` when the inliers scatter more than
        the noise model says (blur, turbidity).

        Returns:
            ``(rvec, tvec, covariance of [rvec, tvec], residual scale)``.
        """
        s = self.settings
        point_cov = self._point_covariances(objects, disparities)
        fx, fy = self._k[0, 0], self._k[1, 1]
        n = len(objects)
        params = np.concatenate([rvec.reshape(3), tvec.reshape(3)]).astype(float)
        information = np.eye(6)
        chi2 = 0.0
        for _ in range(s.refine_iterations + 1):
            projected, jacobian = cv2.projectPoints(objects, params[:3], params[3:], self._k, None)
            residual = projected[:, 0] - pixels  # (N, 2)
            jac = jacobian[:, :6].reshape(n, 2, 6)
            rotation, _ = cv2.Rodrigues(params[:3])
            y = objects @ rotation.T + params[3:]
            proj_y = np.zeros((n, 2, 3))
            proj_y[:, 0, 0] = fx / y[:, 2]
            proj_y[:, 0, 2] = -fx * y[:, 0] / y[:, 2] ** 2
            proj_y[:, 1, 1] = fy / y[:, 2]
            proj_y[:, 1, 2] = -fy * y[:, 1] / y[:, 2] ** 2
            proj_x = proj_y @ rotation
            cov = proj_x @ point_cov @ proj_x.transpose(0, 2, 1) + s.pixel_std**2 * np.eye(2)
            a, b, c = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
            det = a * c - b * b
            weight = np.stack([np.stack([c, -b], 1), np.stack([-b, a], 1)], 1) / det[:, None, None]
            weighted_jac = weight @ jac  # (N, 2, 6)
            weighted_residual = (weight @ residual[:, :, None])[:, :, 0]  # (N, 2)
            information = np.einsum("nki,nkj->ij", jac, weighted_jac)
            gradient = np.einsum("nki,nk->i", jac, weighted_residual)
            chi2 = float(np.sum(residual * weighted_residual))
            try:
                step = np.linalg.solve(information, -gradient)
            except np.linalg.LinAlgError:
                return rvec, tvec, np.full((6, 6), np.nan), math.nan
            params = params + step
        scale = chi2 / max(1, 2 * n - 6)
        covariance = max(1.0, scale) * np.linalg.inv(information)
        rvec_out: FloatArray = params[:3].reshape(3, 1).astype(float)
        tvec_out: FloatArray = params[3:].reshape(3, 1).astype(float)
        return rvec_out, tvec_out, np.asarray(covariance, dtype=float), math.sqrt(scale)


def _delta_vector(parameters: FloatArray, previous_optical: FloatArray, body_in_optical: FloatArray) -> FloatArray:
    """The body delta ``eta`` of the points' motion ``[rvec, tvec]``, between two pairs' mounts.

    ``previous_optical`` is the previous pair's optical frame in the body,
    ``body_in_optical`` the body in the current pair's optical frame.
    """
    rotation, _ = cv2.Rodrigues(parameters[:3].reshape(3, 1))
    points_motion = np.eye(4)  # X_now = R X_prev + t
    points_motion[:3, :3] = rotation
    points_motion[:3, 3] = parameters[3:]
    # The camera's pose now in its previous frame is the inverse of the points' motion.
    body = previous_optical @ np.linalg.inv(points_motion) @ body_in_optical
    return Pose.from_matrix(body).eta


def _body_delta(
    rvec: FloatArray, tvec: FloatArray, previous_optical: FloatArray, body_in_optical: FloatArray
) -> tuple[Pose, FloatArray]:
    """The body delta pose and the Jacobian of its ``eta`` with respect to ``[rvec, tvec]``."""
    parameters = np.concatenate([rvec, tvec]).astype(float)
    eta = _delta_vector(parameters, previous_optical, body_in_optical)
    jacobian = np.empty((6, 6))
    for i in range(6):
        step = np.zeros(6)
        step[i] = _DIFFERENCE_STEP
        plus = _delta_vector(parameters + step, previous_optical, body_in_optical)
        minus = _delta_vector(parameters - step, previous_optical, body_in_optical)
        difference = plus - minus
        difference[3:] = wrap_angle(difference[3:])
        jacobian[:, i] = difference / (2.0 * _DIFFERENCE_STEP)
    return Pose.from_eta(eta), jacobian
