"""A monocular visual odometry on OpenCV in the spirit of SVO [15].

Pipeline (map frame R = camera frame of the first keyframe; x_C = R_CR X_R + t_CR):

1. First keyframe: Shi-Tomasi corners, at most one per cell of a grid (even coverage, as
   SVO's feature grid); at least ``init_min_features`` or the frame is not used.
2. Initialisation: pyramidal KLT tracks the corners frame to frame (forward-backward
   checked) until their median disparity to the first keyframe reaches
   ``init_min_disparity``. The ground is a plane, so the two views are related by the
   homography H = R + t nᵀ/d (normalised coordinates). H is fitted with RANSAC and decomposed
   with the known K (``cv2.decomposeHomographyMat``); of the up to four (R, t/d, n) only those
   that put every inlier in front of both cameras survive, and of those the one whose plane
   normal n is closest to the expected ground direction (the attitude hint, or the optical
   axis) is taken. Map points are the intersections of the first keyframe's rays with that
   plane, X = x̂ d / (nᵀ x̂).
3. Metric scale: with d = 1 the current camera's distance to the plane is 1 - nᵀc (c its
   centre); the map and poses are multiplied by s = h_C / (1 - nᵀc) with h_C the metric
   camera height from the height hint (paper Sec. III-B, stage 3). ``scale`` = s.
4. Tracking: a constant-velocity motion model predicts the pose; KLT starts each track at
   its map point's projection under it and so needs only the finest pyramid levels (the full
   pyramid from the previous position if too many tracks fail). The pose is the prediction
   refined by Levenberg-Marquardt on all tracks and then on the inliers; PnP-RANSAC only
   when more than a fifth are outliers. Outlier tracks are dropped.
   Quality = inlier ratio x coverage (inliers / half the feature target), in [0, 1].
5. Mapping: when tracks fall below ``target_features`` the frame becomes a keyframe and new
   corners are detected in empty grid cells. With ``ground_plane_prior`` a corner whose ray
   meets the plane fitted to the tracked map points becomes a map point at once (the scene
   is the ground plane; hovering gives no parallax). Otherwise they are candidates (SVO's seeds) until their
   parallax to the frame they were born in exceeds ``triangulation_min_angle``; then they
   are triangulated (midpoint of the two rays), checked for positive depth and reprojection
   error, and become map points.
6. Lost (too few PnP inliers): each new frame tries to relocalise by KLT from the last
   keyframe's map features (prior = the keyframe's pose) and PnP; enough inliers -> tracking
   again. The front-end resets after a timeout.

Full 6-DoF pose (c_R, R_RC). Deterministic: OpenCV's RANSAC uses a fixed seed.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .frontend import BackendResult, CameraCalibration, GroundHint, OwnVoParams, TrackingState

_KLT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
_KLT_MIN_EIG = 1e-3  # minimum eigenvalue of the KLT structure tensor (rejects flat patches)
_PNP_ITERATIONS = 100  # RANSAC cap (it stops earlier at 99.9 % confidence)
_MIN_DEPTH = 1e-3  # in map units: points closer than this to a camera are rejected
_MAX_MAP_POINTS = 2000  # map points kept before unobserved ones are dropped (at keyframes)
_RELOC_FB_THRESHOLD = 1.0  # px, forward-backward KLT check always used when relocalising
_SHIFT_DOWNSAMPLE = 4  # relocalisation: phase correlation on images reduced by this factor
_MIN_SHIFT_RESPONSE = 0.05  # phase-correlation peak below this = no reliable shift


def _image_shift(img0: np.ndarray, img1: np.ndarray, downsample: int) -> tuple[tuple[float, float], float]:
    """Translation (px of the given images) that moves img0's content onto img1, and the peak response."""
    downsample = max(1, downsample)
    size = (img0.shape[1] // downsample, img0.shape[0] // downsample)
    a = cv2.resize(img0, size, interpolation=cv2.INTER_AREA).astype(np.float32)
    b = cv2.resize(img1, size, interpolation=cv2.INTER_AREA).astype(np.float32)
    win = cv2.createHanningWindow(size, cv2.CV_32F)
    (dx, dy), response = cv2.phaseCorrelate(a, b, win)
    return (dx * downsample, dy * downsample), float(response)


class OwnVo:
    """``VoBackend``: grid corners + KLT + homography initialisation + PnP tracking."""

    name = "own"

    def __init__(self, calibration: CameraCalibration, params: OwnVoParams):
        self.cal = calibration
        self.p = params
        self.K = calibration.K
        self.dist = calibration.dist_coeffs
        self._distorted = bool(calibration.k1 or calibration.k2)
        self._f = np.array([calibration.fx, calibration.fy])  # px, focal lengths (pinhole projection)
        self._c = np.array([calibration.cx, calibration.cy])  # px, principal point
        self._win = (params.klt_window, params.klt_window)
        self._cell_w = calibration.width / params.grid_cols
        self._cell_h = calibration.height / params.grid_rows
        # The tracking image: a binned camera's frame as delivered, else the frame, reduced 2x
        # by pyrDown if track_half_resolution. Everything else stays in sensor pixels: sensor
        # u = track u / scale + offset (pyrDown texel i is sensor 2i; a binned image maps by
        # its own intrinsics, calibration.image(): u_image = scale (u - offset)).
        image = calibration.image()
        self._half = params.track_half_resolution and calibration.binning == 1
        self._scale = image.fx / calibration.fx if calibration.binning > 1 else (0.5 if self._half else 1.0)
        self._offset = np.float32(calibration.cx - image.cx / self._scale if calibration.binning > 1 else 0.0)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        self.state = TrackingState.NOT_INITIALIZED
        self.scale = math.nan
        self._prev_pyr = None
        # live tracks in the previous/current frame
        self._px = np.empty((0, 2), np.float32)
        self._pid = np.empty(0, np.int64)  # map point index, or -1 for a candidate
        self._cand_f = np.empty((0, 3))  # candidate bearing (unit) in R at birth
        self._cand_c = np.empty((0, 3))  # camera centre in R at birth
        self._cand_px0 = np.empty((0, 2))  # pixel at birth
        self._X = np.empty((0, 3))  # map points in R
        self._rvec = np.zeros(3)
        self._tvec = np.zeros(3)
        self._t = math.nan  # s, time of the frame being processed
        self._t_pose: float | None = None  # s, time of the frame (rvec, tvec) belongs to
        self._last_pose = None  # (t, rvec, tvec) of the tracked frame before that, for the motion model
        # initialisation
        self._ref_px = np.empty((0, 2), np.float32)
        self._ref_normal = np.array([0.0, 0.0, 1.0])
        self._init_frames = 0
        # last keyframe for relocalisation
        self._kf = None  # (pyramid, px (N,2) float32, pid (N,), rvec, tvec)

    # ------------------------------------------------------------------ helpers
    def _pyramid(self, image: np.ndarray):
        # The image KLT and the corner detector work on: the OpenCV 5 Python binding takes no
        # prebuilt pyramids in calcOpticalFlowPyrLK, so this is an image (half resolution by
        # default: a Gaussian pyrDown, texel i at full-resolution 2i). Pixels elsewhere stay
        # in full-resolution coordinates.
        return cv2.pyrDown(image) if self._half else image

    def _to_track(self, px) -> np.ndarray:
        """Sensor pixels -> tracking-image pixels (float32)."""
        return (np.asarray(px, np.float32) - self._offset) * np.float32(self._scale)

    def _from_track(self, px) -> np.ndarray:
        """Tracking-image pixels -> sensor pixels (float32)."""
        return np.asarray(px, np.float32) / np.float32(self._scale) + self._offset

    def _klt(
        self,
        pyr0,
        pyr1,
        p0: np.ndarray,
        p1_guess: np.ndarray | None = None,
        fb_threshold: float | None = None,
        levels: int | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Track p0 from pyr0 to pyr1 (forward-backward checked if the threshold > 0); returns (p1, ok)."""
        fb_threshold = self.p.klt_fb_threshold if fb_threshold is None else fb_threshold
        levels = self.p.klt_levels if levels is None else levels
        if len(p0) == 0:
            return p0.copy(), np.zeros(0, bool)
        s = self._scale
        p0 = np.ascontiguousarray(self._to_track(p0)).reshape(-1, 1, 2)
        flags = 0
        guess = None
        if p1_guess is not None:
            guess = np.ascontiguousarray(self._to_track(p1_guess)).reshape(-1, 1, 2).copy()
            flags = cv2.OPTFLOW_USE_INITIAL_FLOW
        p1, st, _ = cv2.calcOpticalFlowPyrLK(
            pyr0,
            pyr1,
            p0,
            guess,
            winSize=self._win,
            maxLevel=levels,
            criteria=_KLT_CRITERIA,
            flags=flags,
            minEigThreshold=_KLT_MIN_EIG,
        )
        ok = st.ravel() == 1
        if fb_threshold > 0.0:  # forward-backward check (doubles the cost)
            p0b, stb, _ = cv2.calcOpticalFlowPyrLK(
                pyr1,
                pyr0,
                p1,
                p0.copy(),
                winSize=self._win,
                maxLevel=levels,
                criteria=_KLT_CRITERIA,
                flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                minEigThreshold=_KLT_MIN_EIG,
            )
            fb = np.linalg.norm(p0b.reshape(-1, 2) - p0.reshape(-1, 2), axis=1) / s
            ok &= (stb.ravel() == 1) & (fb < fb_threshold)
        p1 = self._from_track(p1.reshape(-1, 2))
        w, h = self.cal.width, self.cal.height
        ok &= (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
        return p1, ok

    def _detect(self, image: np.ndarray, occupied_px: np.ndarray) -> np.ndarray:
        """At most one corner per grid cell that has no live track (``image``: the tracking image)."""
        p = self.p
        s = self._scale
        mask = np.full(image.shape, 255, np.uint8)
        if len(occupied_px):
            cells = self._cells(occupied_px)
            for c in np.unique(cells):
                r, q = divmod(int(c), p.grid_cols)
                y0, x0 = int(r * self._cell_h * s), int(q * self._cell_w * s)
                mask[y0 : int((r + 1) * self._cell_h * s), x0 : int((q + 1) * self._cell_w * s)] = 0
        corners = cv2.goodFeaturesToTrack(
            image,
            maxCorners=4 * p.grid_cols * p.grid_rows,
            qualityLevel=p.corner_quality,
            minDistance=p.min_corner_distance * s,
            mask=mask,
            blockSize=3 if s < 1.0 else 5,
        )
        if corners is None:
            return np.empty((0, 2), np.float32)
        corners = self._from_track(corners.reshape(-1, 2))
        _, first = np.unique(self._cells(corners), return_index=True)  # strongest first per cell
        return corners[np.sort(first)].astype(np.float32)

    def _cells(self, px: np.ndarray) -> np.ndarray:
        p = self.p
        col = np.clip((px[:, 0] / self._cell_w).astype(int), 0, p.grid_cols - 1)
        row = np.clip((px[:, 1] / self._cell_h).astype(int), 0, p.grid_rows - 1)
        return row * p.grid_cols + col

    def _normalised(self, px: np.ndarray) -> np.ndarray:
        """Pixels -> normalised image coordinates (undistorted), shape (N, 2)."""
        px = np.asarray(px, np.float64).reshape(-1, 2)
        if self._distorted:
            return cv2.undistortPoints(px.reshape(-1, 1, 2), self.K, self.dist).reshape(-1, 2)
        return np.column_stack(
            ((px[:, 0] - self.K[0, 2]) / self.K[0, 0], (px[:, 1] - self.K[1, 2]) / self.K[1, 1])
        )

    def _project(
        self, X: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, min_depth: float | None = None
    ) -> np.ndarray | None:
        """Pixels of the map points X at the pose (rvec, tvec), shape (N, 2); with ``min_depth``,
        None if a point is not at least that far in front of the camera. Without lens
        distortion the pinhole is evaluated here (cheaper than cv2.projectPoints for ~150 points)."""
        if len(X) == 0:
            return np.empty((0, 2))
        R, _ = cv2.Rodrigues(np.asarray(rvec, np.float64))
        X_C = X @ R.T
        X_C += np.asarray(tvec, np.float64).ravel()
        if min_depth is not None and not (X_C[:, 2] > min_depth).all():
            return None
        if self._distorted:
            uv, _ = cv2.projectPoints(X.reshape(-1, 1, 3), rvec, tvec, self.K, self.dist)
            return uv.reshape(-1, 2)
        uv = X_C[:, :2] * self._f
        uv /= X_C[:, 2:3]
        uv += self._c
        return uv

    def _pose_R(self) -> tuple[np.ndarray, np.ndarray]:
        R_CR, _ = cv2.Rodrigues(self._rvec)
        return -R_CR.T @ self._tvec, R_CR.T

    def _result(self, n: int, quality: float, initialized_now: bool = False) -> BackendResult:
        if self.state is TrackingState.TRACKING:
            c_R, R_RC = self._pose_R()
            return BackendResult(self.state, c_R, R_RC, n, quality, initialized_now)
        return BackendResult(self.state, None, None, n, quality, False)

    # ------------------------------------------------------------------ per frame
    def process(self, image: np.ndarray, t: float, hint: GroundHint | None) -> BackendResult:
        pyr = self._pyramid(image)
        self._t = t
        try:
            if self.state is TrackingState.NOT_INITIALIZED:
                res = self._first_keyframe(image, pyr, hint)
            elif self.state is TrackingState.INITIALIZING:
                res = self._initialise(image, pyr, hint)
            elif self.state is TrackingState.TRACKING:
                res = self._track(image, pyr)
            else:
                res = self._relocalise(image, pyr)
        finally:
            self._prev_pyr = pyr
        return res

    def _first_keyframe(self, image, pyr, hint: GroundHint | None) -> BackendResult:
        corners = self._detect(pyr, np.empty((0, 2)))
        if len(corners) < self.p.init_min_features:
            return self._result(len(corners), 0.0)
        self._ref_px = corners
        self._px = corners.copy()
        self._ref_normal = (
            hint.normal_C.copy()
            if hint is not None and hint.normal_C is not None
            else np.array([0.0, 0.0, 1.0])
        )
        self._init_frames = 0
        self.state = TrackingState.INITIALIZING
        return BackendResult(self.state, None, None, len(corners), 0.0, False, first_keyframe_now=True)

    def _initialise(self, image, pyr, hint: GroundHint | None) -> BackendResult:
        p = self.p
        self._init_frames += 1
        px, ok = self._klt(self._prev_pyr, pyr, self._px)
        self._ref_px, self._px = self._ref_px[ok], px[ok]
        if len(self._px) < p.init_min_inliers or self._init_frames > p.init_max_frames:
            self.state = TrackingState.NOT_INITIALIZED  # start over with this frame as first keyframe
            return self._first_keyframe(image, pyr, hint)
        disparity = float(np.median(np.linalg.norm(self._px - self._ref_px, axis=1)))
        if disparity < p.init_min_disparity or hint is None:
            return self._result(len(self._px), 0.0)
        return self._homography_init(image, pyr, hint)

    def _homography_init(self, image, pyr, hint: GroundHint) -> BackendResult:
        p = self.p
        x_ref = self._normalised(self._ref_px)
        x_cur = self._normalised(self._px)
        thr = p.ransac_threshold / self.K[0, 0]
        H, inl = cv2.findHomography(x_ref, x_cur, cv2.RANSAC, thr, maxIters=500, confidence=0.999)
        if H is None or inl is None or int(inl.sum()) < p.init_min_inliers:
            return self._result(len(self._px), 0.0)
        inl = inl.ravel().astype(bool)
        n_sol, Rs, ts, ns = cv2.decomposeHomographyMat(H, np.eye(3))
        good = cv2.filterHomographyDecompByVisibleRefpoints(
            Rs,
            ns,
            x_ref[inl].reshape(-1, 1, 2).astype(np.float32),
            x_cur[inl].reshape(-1, 1, 2).astype(np.float32),
        )
        candidates = range(n_sol) if good is None else [int(i) for i in np.ravel(good)]
        best, best_dot = None, -2.0
        for i in candidates:
            n = ns[i].ravel()
            if n[2] < 0.0:  # plane normal must point away from the camera, into the view
                continue
            dot = float(n @ self._ref_normal)
            if dot > best_dot:
                best, best_dot = i, dot
        if best is None:
            return self._result(len(self._px), 0.0)
        R = Rs[best]
        t_unit = ts[best].ravel()  # for plane distance d = 1
        n = ns[best].ravel() / np.linalg.norm(ns[best])
        # (H = R + t n^T / d) Rays of the first keyframe meet the plane n^T X = 1.
        xh = np.column_stack((x_ref, np.ones(len(x_ref))))
        denom = xh @ n
        X = xh / np.where(denom > 1e-6, denom, np.nan)[:, None]
        c_cur = -R.T @ t_unit
        d_cur = 1.0 - float(n @ c_cur)  # current camera's distance to the plane, map units
        if not (d_cur > _MIN_DEPTH):
            return self._result(len(self._px), 0.0)
        s = hint.plane_distance / d_cur  # metric scale from the height hint
        X *= s
        rvec, _ = cv2.Rodrigues(R)
        tvec = t_unit * s
        keep = inl & np.all(np.isfinite(X), axis=1) & (X[:, 2] > _MIN_DEPTH)
        if keep.sum() < p.init_min_inliers:
            return self._result(len(self._px), 0.0)
        rvec, tvec = cv2.solvePnPRefineLM(
            X[keep], self._px[keep].astype(np.float64), self.K, self.dist, rvec, tvec
        )
        err = np.linalg.norm(self._project(X[keep], rvec, tvec) - self._px[keep], axis=1)
        idx = np.flatnonzero(keep)[err < p.max_reprojection_error]
        if len(idx) < p.init_min_inliers:
            return self._result(len(self._px), 0.0)
        self._X = X[idx].copy()
        self._px = self._px[idx].copy()
        self._pid = np.arange(len(idx))
        self._cand_f = np.empty((0, 3))
        self._cand_c = np.empty((0, 3))
        self._cand_px0 = np.empty((0, 2))
        self._rvec, self._tvec = rvec.ravel().astype(float), tvec.ravel().astype(float)
        self._t_pose, self._last_pose = self._t, None
        self.scale = s
        self.state = TrackingState.TRACKING
        self._keyframe(image, pyr)
        return self._result(len(idx), self._quality(len(idx), len(idx)), initialized_now=True)

    def _quality(self, n_inliers: int, n_used: int) -> float:
        ratio = n_inliers / max(n_used, 1)
        coverage = min(1.0, n_inliers / (0.5 * self.p.target_features))
        return float(ratio * coverage)

    def _pnp(self, X: np.ndarray, px: np.ndarray, rvec0: np.ndarray, tvec0: np.ndarray):
        """Pose from a prior, refined on the inliers; returns (ok, rvec, tvec, inlier mask).

        KLT tracks rarely fail (in the indoor throws 88 % of the frames have no outlier and 99 %
        fewer than 5 %), so the prior is first refined by Levenberg-Marquardt on all points; if
        at least the share ``pnp_fast_inliers`` of them then reproject within ``ransac_threshold`` (once
        more refined on those) that is the pose. Otherwise PnP-RANSAC from the prior decides.
        """
        p = self.p
        n = len(X)
        if n < max(6, p.pnp_min_inliers):
            return False, rvec0, tvec0, np.zeros(n, bool)
        X = np.ascontiguousarray(X, np.float64)
        px = np.ascontiguousarray(px, np.float64)
        rvec, tvec = cv2.solvePnPRefineLM(
            X, px, self.K, self.dist, rvec0.reshape(3, 1).copy(), tvec0.reshape(3, 1).copy()
        )
        mask = self._inliers(X, px, rvec, tvec)
        n_in = int(mask.sum())
        if n_in >= p.pnp_min_inliers and n_in >= p.pnp_fast_inliers * n:
            if n_in < n:  # drop the outliers' pull on the pose
                rvec, tvec = cv2.solvePnPRefineLM(X[mask], px[mask], self.K, self.dist, rvec, tvec)
                mask = self._inliers(X, px, rvec, tvec)
                n_in = int(mask.sum())
            if n_in >= p.pnp_min_inliers and n_in >= p.pnp_fast_inliers * n and np.all(np.isfinite(tvec)):
                return True, rvec.ravel().astype(float), tvec.ravel().astype(float), mask
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            X.reshape(-1, 1, 3),
            px.reshape(-1, 1, 2),
            self.K,
            self.dist,
            rvec0.copy().reshape(3, 1),
            tvec0.copy().reshape(3, 1),
            useExtrinsicGuess=True,
            iterationsCount=_PNP_ITERATIONS,
            reprojectionError=p.ransac_threshold,
            confidence=0.999,
        )
        mask = np.zeros(n, bool)
        if not ok or inl is None or len(inl) < p.pnp_min_inliers:
            return False, rvec0, tvec0, mask
        mask[inl.ravel()] = True
        rvec, tvec = cv2.solvePnPRefineLM(X[mask], px[mask], self.K, self.dist, rvec, tvec)
        mask = self._inliers(X, px, rvec, tvec)
        if mask.sum() < p.pnp_min_inliers or not np.all(np.isfinite(tvec)):
            return False, rvec0, tvec0, np.zeros(n, bool)
        return True, rvec.ravel().astype(float), tvec.ravel().astype(float), mask

    def _inliers(self, X: np.ndarray, px: np.ndarray, rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
        """Points reprojecting within ``ransac_threshold`` px."""
        d = self._project(X, rvec, tvec) - px
        return np.einsum("ij,ij->i", d, d) < self.p.ransac_threshold**2

    def _track(self, image, pyr) -> BackendResult:
        # Tracks start where the constant-velocity pose puts them, so the coarse pyramid levels
        # are not needed; if too many are lost that way, the full pyramid from the last pose.
        prior = self._predicted_pose()
        guess = None if prior is None else self._predicted_px(*prior)
        px = None
        if guess is not None:
            px, ok = self._klt(
                self._prev_pyr,
                pyr,
                self._px,
                guess,
                levels=min(self.p.klt_predicted_levels, self.p.klt_levels),
            )
            if ok.sum() < self.p.klt_predicted_min_ok * len(ok):
                px = None
        if px is None:
            prior = (self._rvec, self._tvec)
            px, ok = self._klt(self._prev_pyr, pyr, self._px)
        self._keep(ok)
        self._px = px[ok]
        is_map = self._pid >= 0
        good, rvec, tvec, inl = self._pnp(self._X[self._pid[is_map]], self._px[is_map], *prior)
        if not good:
            self.state = TrackingState.LOST
            self._last_pose = None
            return self._result(int(inl.sum()), 0.0)
        self._last_pose = (
            None if self._t_pose is None else (self._t_pose, self._rvec, self._tvec)
        )  # for the motion model
        n_used = int(is_map.sum())
        if not inl.all():
            keep = np.ones(len(self._px), bool)
            keep[np.flatnonzero(is_map)[~inl]] = False
            self._keep(keep)
            self._px = self._px[keep]
        self._rvec, self._tvec = rvec, tvec
        self._t_pose = self._t
        self._triangulate_candidates()
        if len(self._px) < self.p.target_features:
            self._keyframe(image, pyr)
        n_in = int(inl.sum())
        return self._result(n_in, self._quality(n_in, n_used))

    def _predicted_pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """This frame's pose (rvec, tvec) under constant velocity, or None without a motion model.

        With x_C = R_k X + t_k the pose of the last frame and (R_j, t_j) the one before, the
        frame-to-frame motion is dR = R_k R_jᵀ, dt = t_k - dR t_j; it is scaled to this frame's
        time step (rotation vector and translation times the ratio of the steps) and applied
        once more: R = dR R_k, t = dR t_k + dt."""
        if self._last_pose is None or self._t_pose is None:
            return None
        t_j, rvec_j, tvec_j = self._last_pose
        dt_last = self._t_pose - t_j
        if not dt_last > 0.0:
            return None
        f = (self._t - self._t_pose) / dt_last
        if not 0.25 <= f <= 2.0:
            return None
        R_k, _ = cv2.Rodrigues(self._rvec)
        R_j, _ = cv2.Rodrigues(rvec_j)
        dR = R_k @ R_j.T
        d_t = self._tvec - dR @ tvec_j
        if f != 1.0:
            w, _ = cv2.Rodrigues(dR)
            dR, _ = cv2.Rodrigues(w * f)
            d_t = d_t * f
        rvec, _ = cv2.Rodrigues(dR @ R_k)
        return rvec.ravel(), dR @ self._tvec + d_t

    def _predicted_px(self, rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray | None:
        """The tracks' pixels at the pose (rvec, tvec): map points projected, candidates moved by
        the median shift of the map points; None if a map point is not in front of the camera."""
        is_map = self._pid >= 0
        if not is_map.any():
            return None
        X = self._X[self._pid[is_map]]
        uv = self._project(X, rvec, tvec, min_depth=_MIN_DEPTH)
        if uv is None:
            return None
        guess = np.empty_like(self._px)
        guess[is_map] = uv
        if not is_map.all():
            guess[~is_map] = self._px[~is_map] + np.median(uv - self._px[is_map], axis=0)
        return guess if np.all(np.isfinite(guess)) else None

    def _keep(self, mask: np.ndarray) -> None:
        """Drop tracks (and candidate data) where mask is False; self._px is filtered by the caller."""
        if mask.all():
            return
        cand = self._pid < 0
        cand_keep = mask[cand]
        self._cand_f = self._cand_f[cand_keep]
        self._cand_c = self._cand_c[cand_keep]
        self._cand_px0 = self._cand_px0[cand_keep]
        self._pid = self._pid[mask]

    def _triangulate_candidates(self) -> None:
        cand = np.flatnonzero(self._pid < 0)
        if len(cand) == 0:
            return
        c_R, R_RC = self._pose_R()
        x = self._normalised(self._px[cand])
        f2 = np.column_stack((x, np.ones(len(x)))) @ R_RC.T
        f2 /= np.linalg.norm(f2, axis=1, keepdims=True)
        f1 = self._cand_f
        cosang = np.clip(np.sum(f1 * f2, axis=1), -1.0, 1.0)
        ready = np.arccos(cosang) >= self.p.triangulation_min_angle
        if not ready.any():
            return
        f1r, f2r, c1 = f1[ready], f2[ready], self._cand_c[ready]
        # Midpoint of c1 + a f1 and c2 + b f2: least squares in (a, b).
        b_vec = c_R[None, :] - c1
        d12 = np.sum(f1r * f2r, axis=1)
        denom = 1.0 - d12 * d12
        e1 = np.sum(f1r * b_vec, axis=1)
        e2 = np.sum(f2r * b_vec, axis=1)
        a = (e1 - d12 * e2) / denom
        b = (d12 * e1 - e2) / denom
        X = 0.5 * ((c1 + a[:, None] * f1r) + (c_R[None, :] + b[:, None] * f2r))
        err = np.linalg.norm(self._project(X, self._rvec, self._tvec) - self._px[cand[ready]], axis=1)
        valid = (
            (a > _MIN_DEPTH)
            & (b > _MIN_DEPTH)
            & (err < self.p.max_reprojection_error)
            & np.all(np.isfinite(X), axis=1)
        )
        rows = cand[ready]
        new_ids = np.arange(len(self._X), len(self._X) + int(valid.sum()))
        self._X = np.vstack((self._X, X[valid]))
        pid = self._pid.copy()
        pid[rows[valid]] = new_ids
        # Ready candidates became map points or are dropped; the others stay candidates
        # (candidate arrays follow the order of the pid < 0 tracks).
        drop = np.zeros(len(self._pid), bool)
        drop[rows[~valid]] = True
        self._cand_f = self._cand_f[~ready]
        self._cand_c = self._cand_c[~ready]
        self._cand_px0 = self._cand_px0[~ready]
        self._pid = pid[~drop]
        self._px = self._px[~drop]

    def _keyframe(self, image, pyr) -> None:
        """Remember this frame for relocalisation and fill empty grid cells with candidates."""
        is_map = self._pid >= 0
        if len(self._X) > _MAX_MAP_POINTS:  # forget points no track sees any more (bounded memory)
            used = np.unique(self._pid[is_map])
            remap = np.full(len(self._X), -1, np.int64)
            remap[used] = np.arange(len(used))
            self._X = self._X[used]
            self._pid = np.where(self._pid >= 0, remap[np.maximum(self._pid, 0)], -1)
        self._kf = (
            pyr,
            self._px[is_map].copy(),
            self._pid[is_map].copy(),
            self._rvec.copy(),
            self._tvec.copy(),
        )
        new = self._detect(pyr, self._px)
        room = max(0, self.p.target_features + self.p.grid_cols - len(self._px))
        new = new[:room]
        if len(new) == 0:
            return
        c_R, R_RC = self._pose_R()
        x = self._normalised(new)
        f = np.column_stack((x, np.ones(len(x)))) @ R_RC.T
        f /= np.linalg.norm(f, axis=1, keepdims=True)
        if self.p.ground_plane_prior:
            new, f = self._seed_on_ground_plane(new, f, c_R, is_map)
            if len(new) == 0:
                return
        self._px = np.vstack((self._px, new)).astype(np.float32)
        self._pid = np.concatenate((self._pid, np.full(len(new), -1)))
        self._cand_f = np.vstack((self._cand_f, f))
        self._cand_c = np.vstack((self._cand_c, np.repeat(c_R[None, :], len(new), axis=0)))
        self._cand_px0 = np.vstack((self._cand_px0, new))

    def _seed_on_ground_plane(self, new: np.ndarray, f: np.ndarray, c_R: np.ndarray, is_map: np.ndarray):
        """New corners whose ray meets the ground plane of the map become map points at once.

        The scene is the ground plane (the map was initialised from its homography), so a
        new corner's depth is where its ray meets the plane fitted to the tracked map points.
        Without it, corners born while hovering never get the parallax to be triangulated,
        the map thins out as points leave the view, and tracking is lost in stage 5. Returns
        the corners left as candidates (rays not meeting the plane in front of the camera).
        """
        pts = self._X[self._pid[is_map]]
        if len(pts) < self.p.pnp_min_inliers:
            return new, f
        centre = pts.mean(axis=0)
        _, sv, vt = np.linalg.svd(pts - centre, full_matrices=False)
        if sv[1] < 1e-9 or sv[2] > 0.05 * sv[1]:  # not a plane: keep the candidate path
            return new, f
        n = vt[2]
        denom = f @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = ((centre - c_R) @ n) / denom
        on_plane = np.isfinite(depth) & (depth > _MIN_DEPTH)
        if on_plane.any():
            X = c_R[None, :] + depth[on_plane, None] * f[on_plane]
            ids = np.arange(len(self._X), len(self._X) + len(X))
            self._X = np.vstack((self._X, X))
            self._px = np.vstack((self._px, new[on_plane])).astype(np.float32)
            self._pid = np.concatenate((self._pid, ids))
        return new[~on_plane], f[~on_plane]

    def _relocalise(self, image, pyr) -> BackendResult:
        if self._kf is None:
            return self._result(0, 0.0)
        kf_pyr, kf_px, kf_pid, kf_rvec, kf_tvec = self._kf
        # Prior for the tracks: the global image shift to the keyframe (phase correlation at
        # quarter resolution). A down-looking camera mostly translates, and during a blackout
        # the vehicle keeps drifting, beyond what KLT's pyramid alone would catch.
        shift, response = _image_shift(kf_pyr, pyr, int(round(_SHIFT_DOWNSAMPLE * self._scale)))
        guess = (
            kf_px + np.float32(shift) / np.float32(self._scale) if response > _MIN_SHIFT_RESPONSE else kf_px
        )
        px, ok = self._klt(kf_pyr, pyr, kf_px, guess, fb_threshold=_RELOC_FB_THRESHOLD)
        if ok.sum() < self.p.reloc_min_inliers:
            return self._result(int(ok.sum()), 0.0)
        X = self._X[kf_pid[ok]]
        good, rvec, tvec, inl = self._pnp(X, px[ok], kf_rvec, kf_tvec)
        if not good or inl.sum() < self.p.reloc_min_inliers:
            return self._result(int(inl.sum()), 0.0)
        self._rvec, self._tvec = rvec, tvec
        self._t_pose, self._last_pose = self._t, None
        self._px = px[ok][inl].astype(np.float32)
        self._pid = kf_pid[ok][inl]
        self._cand_f = np.empty((0, 3))
        self._cand_c = np.empty((0, 3))
        self._cand_px0 = np.empty((0, 2))
        self.state = TrackingState.TRACKING
        n_in = int(inl.sum())
        if len(self._px) < self.p.target_features:
            self._keyframe(image, pyr)
        return self._result(n_in, self._quality(n_in, int(ok.sum())))
