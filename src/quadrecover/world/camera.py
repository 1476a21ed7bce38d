"""The down-looking camera of the simulated world (paper Sec. IV-A, mvBlueFOX).

The ground is the plane z = 0 of the world frame, so rendering is exact: a ground point
X = (x, y, 0) projects through the plane-induced homography

    u ~ K R_CW [e_x  e_y  -p_WC] (x, y, 1)^T  =: H (x, y, 1)^T,

with p_WC = p_W + R_WB t_BC the optical centre and R_WC = R_WB R_BC. Each frame is one
``cv2.warpPerspective`` of a ground-texture atlas (metres -> texels) through H⁻¹. A pixel
whose ray does not hit the ground in front of the camera shows sky (``sky_value``). A sloped
ground (world.yaml ``ground.slope_deg``) is the plane z = 0 of its own frame G: the camera is
rendered from its pose in G (``Camera.see_ground``), the same homography.

Camera frame C: z along the optical axis = body -z (it looks down), x = body -y (image right is the
vehicle's right), y = body -x (image up is forward). Pixel centres are at integer coordinates,
u = fx X/Z + cx (OpenCV's convention).

The ground texture is built from real photographs shipped with scikit-image (grass, gravel,
brick): 512-texel patches, randomly flipped/rotated, blended with a partition of unity on a
torus (so the atlas tiles seamlessly and the ground repeats every ``ground.size`` metres), with
variance-preserving blending, then modulated by a 1 m-scale contrast field and a 3 m-scale
brightness field (detail at several scales). A Gaussian pyramid is chosen per frame from the
ground footprint of the central pixel, so far or high views are not aliased.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..config import (
    PARAMS_DIR,
    ConfigError,
    check_binning,
    check_nonnegative,
    check_positive,
    check_range,
    from_mapping,
    load_yaml,
)
from ..geometry import binned_intrinsics, q_exp, q_mul, q_to_rot
from ..messages import ImageFrame
from .truth import TruthState

# Body -> camera axes: columns are the camera's x, y, z axes in body coordinates.
R_BC = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

_PHOTO_SIZE = 512  # texels, side of scikit-image's grass/gravel/brick photographs
_MAX_TEXELS_PER_PIXEL = 1.5  # above this a coarser pyramid level is used (aliasing)
_MIN_CAMERA_HEIGHT = 1e-3  # m; below this the lens touches the ground: a uniform grey frame


@dataclass(frozen=True, slots=True)
class CameraParams:
    width: int  # px
    height: int  # px
    fx: float  # px
    fy: float  # px
    cx: float  # px
    cy: float  # px
    k1: float  # 1, radial distortion coefficient (r²)
    k2: float  # 1, radial distortion coefficient (r⁴)
    frame_rate_hz: float  # Hz, 30-90
    latency: float  # s, mid-exposure to delivery
    exposure: float  # s
    blur_samples: int  # 1 = no motion blur
    noise_std: float  # DN
    t_BC: tuple[float, float, float]  # m, optical centre in body frame
    sky_value: int  # DN
    poll_rate_hz: float  # Hz, timing resolution of the delivery
    max_ground_range: float  # m
    # rad, the camera's rotation from its nominal mount R_BC as a rotation vector in camera
    # axes (the world's truth: a mounting error; the stack's calibration, vision.yaml, keeps
    # the nominal one; params/spread.yaml draws up to 2°)
    mount_rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # 1, on-sensor binning: the camera delivers width/binning x height/binning images, each pixel
    # the mean of binning x binning sensor pixels (``image()``); the fields above stay the sensor's
    binning: int = 1

    def __post_init__(self) -> None:
        check_range("camera.width", self.width, 16, 8192)
        check_range("camera.height", self.height, 16, 8192)
        check_binning("camera.binning", self.binning, self.width, self.height)
        for name in ("fx", "fy", "cx", "cy"):
            check_positive(f"camera.{name}", getattr(self, name))
        check_range("camera.k1", self.k1, -1.0, 1.0)
        check_range("camera.k2", self.k2, -1.0, 1.0)
        check_range("camera.frame_rate_hz", self.frame_rate_hz, 30.0, 90.0)
        check_nonnegative("camera.latency", self.latency)
        check_nonnegative("camera.exposure", self.exposure)
        if self.exposure >= 1.0 / self.frame_rate_hz:
            raise ConfigError("camera.exposure must be shorter than one frame period")
        check_range("camera.blur_samples", self.blur_samples, 1, 16)
        check_nonnegative("camera.noise_std", self.noise_std)
        if len(self.t_BC) != 3:
            raise ConfigError("camera.t_BC must have 3 elements")
        for v in self.t_BC:
            check_range("camera.t_BC", v, -1.0, 1.0)
        check_range("camera.sky_value", self.sky_value, 0, 255)
        check_range("camera.poll_rate_hz", self.poll_rate_hz, self.frame_rate_hz, 10000.0)
        check_positive("camera.max_ground_range", self.max_ground_range)
        if len(self.mount_rotation) != 3:
            raise ConfigError("camera.mount_rotation must have 3 elements")
        for v in self.mount_rotation:
            check_range("camera.mount_rotation", v, -0.2, 0.2)  # rad, about 11 deg

    @property
    def R_BC(self) -> np.ndarray:
        """Body -> camera axes of this camera: the nominal mount, rotated by ``mount_rotation``."""
        if not any(self.mount_rotation):
            return R_BC
        from scipy.spatial.transform import Rotation

        return R_BC @ Rotation.from_rotvec(self.mount_rotation).as_matrix()

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def image(self) -> CameraParams:
        """The camera of the delivered image: itself unbinned, else the binned image's size and
        intrinsics (``binned_intrinsics``) with the noise of a mean of binning² sensor pixels
        (independent noise: std / binning), and ``binning`` 1."""
        b = self.binning
        if b == 1:
            return self
        w, h, fx, fy, cx, cy = binned_intrinsics(
            self.width, self.height, self.fx, self.fy, self.cx, self.cy, b
        )
        return dataclasses.replace(
            self, width=w, height=h, fx=fx, fy=fy, cx=cx, cy=cy, noise_std=self.noise_std / b, binning=1
        )


@dataclass(frozen=True, slots=True)
class GroundParams:
    size: float  # m, side of the periodic atlas
    px_per_m: float  # texels per metre
    photo_stride: int  # texels between patch centres (< 512)
    contrast: float  # DN, std of the photo layer
    coarse_contrast_mod: float  # 1, relative std of the contrast modulation
    coarse_brightness: float  # DN, std of the brightness layer
    mean_level: float  # DN
    seed: int

    def __post_init__(self) -> None:
        check_positive("ground.size", self.size)
        check_positive("ground.px_per_m", self.px_per_m)
        check_range("ground.photo_stride", self.photo_stride, 128, _PHOTO_SIZE)
        n = self.size * self.px_per_m
        if abs(n - round(n)) > 1e-6 or round(n) % self.photo_stride != 0:
            raise ConfigError("ground.size * ground.px_per_m must be a whole multiple of ground.photo_stride")
        check_range("ground.size * ground.px_per_m", n, 512, 8192)
        check_nonnegative("ground.contrast", self.contrast)
        check_range("ground.coarse_contrast_mod", self.coarse_contrast_mod, 0.0, 0.9)
        check_nonnegative("ground.coarse_brightness", self.coarse_brightness)
        check_range("ground.mean_level", self.mean_level, 0.0, 255.0)


@dataclass(frozen=True, slots=True)
class CameraFaults:
    blackout: tuple[float, ...] = ()  # [t0, t1] s
    gain_ramp: tuple[float, ...] = ()  # [t0, t1, g0, g1]
    textureless_patch: tuple[float, ...] = ()  # [x_min, y_min, x_max, y_max] m in world

    def __post_init__(self) -> None:
        if len(self.blackout) not in (0, 2) or (self.blackout and self.blackout[1] < self.blackout[0]):
            raise ConfigError("faults.blackout must be [] or [t0, t1] with t1 >= t0")
        if len(self.gain_ramp) not in (0, 4) or (self.gain_ramp and self.gain_ramp[1] < self.gain_ramp[0]):
            raise ConfigError("faults.gain_ramp must be [] or [t0, t1, g0, g1] with t1 >= t0")
        for g in self.gain_ramp[2:]:
            check_range("faults.gain_ramp gain", g, 0.0, 10.0)
        p = self.textureless_patch
        if len(p) not in (0, 4) or (p and (p[2] <= p[0] or p[3] <= p[1])):
            raise ConfigError("faults.textureless_patch must be [] or [x_min, y_min, x_max, y_max]")

    def gain(self, t: float) -> float:
        if not self.gain_ramp:
            return 1.0
        t0, t1, g0, g1 = self.gain_ramp
        if t <= t0:
            return g0
        if t >= t1:
            return g1
        return g0 + (g1 - g0) * (t - t0) / (t1 - t0)

    def blacked_out(self, t: float) -> bool:
        return bool(self.blackout) and self.blackout[0] <= t < self.blackout[1]

    def patches(self) -> tuple[np.ndarray, ...]:
        """The textureless patch as a ground polygon (for ``Renderer.render_pose``), or none."""
        if not self.textureless_patch:
            return ()
        x0, y0, x1, y1 = self.textureless_patch
        return (np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float),)


def load_camera_config(path=None) -> tuple[CameraParams, GroundParams, CameraFaults]:
    data = load_yaml(path or PARAMS_DIR / "camera.yaml")
    for key in ("camera", "ground", "faults"):
        if key not in data:
            raise ConfigError(f"missing section {key}")
    return (
        from_mapping(CameraParams, data["camera"], "camera"),
        from_mapping(GroundParams, data["ground"], "ground"),
        from_mapping(CameraFaults, data["faults"], "faults"),
    )


# --------------------------------------------------------------------------- geometry


def camera_pose(
    p_W: np.ndarray, q_WB: np.ndarray, t_BC: np.ndarray, R_bc: np.ndarray = R_BC
) -> tuple[np.ndarray, np.ndarray]:
    """Optical centre p_WC (m) and rotation R_WC of the camera for the body pose (p_W, q_WB),
    mounted at t_BC with body -> camera axes ``R_bc`` (the nominal ``R_BC`` unless given)."""
    R_WB = q_to_rot(q_WB)
    return p_W + R_WB @ t_BC, R_WB @ R_bc


def ground_homography(K: np.ndarray, p_WC: np.ndarray, R_WC: np.ndarray) -> np.ndarray:
    """H with u ~ H (x, y, 1)^T for the ground point (x, y, 0): K R_CW [e_x e_y -p_WC]."""
    R_CW = R_WC.T
    G = np.empty((3, 3))
    G[:, 0] = R_CW[:, 0]
    G[:, 1] = R_CW[:, 1]
    G[:, 2] = -R_CW @ p_WC
    return K @ G


def project_world_point(
    K: np.ndarray, p_WC: np.ndarray, R_WC: np.ndarray, X_W: np.ndarray
) -> np.ndarray | None:
    """Ideal pinhole pixel of the world point X_W, or None when it is behind the camera."""
    X_C = R_WC.T @ (X_W - p_WC)
    if X_C[2] <= 0.0:
        return None
    return np.array([K[0, 0] * X_C[0] / X_C[2] + K[0, 2], K[1, 1] * X_C[1] / X_C[2] + K[1, 2]])


# --------------------------------------------------------------------------- ground texture


@dataclass(frozen=True)
class GroundTexture:
    """A periodic texture atlas: level l texel (i, j) is the world point ((j 2^l - n/2)/s, (i 2^l - n/2)/s)."""

    levels: tuple  # uint8 arrays, level 0 is n x n texels, each next level half the size
    px_per_m: float  # texels per metre at level 0
    mean_level: float  # DN, the atlas mean (far ground shows this)

    @property
    def n(self) -> int:
        return self.levels[0].shape[0]

    def atlas_from_ground(self, level: int) -> np.ndarray:
        """3x3 map from ground (x, y, 1) in metres to texel coordinates at ``level``."""
        s = self.px_per_m / (1 << level)
        c = 0.5 * self.n / (1 << level)
        return np.array([[s, 0.0, c], [0.0, s, c], [0.0, 0.0, 1.0]])


def _raised_cosine_window(size: int, ramp: int) -> np.ndarray:
    """1-D weights: cos² ramp over ``ramp`` texels at each end, 1 in the middle (w² partitions unity)."""
    w = np.ones(size)
    if ramp > 0:
        x = (np.arange(ramp) + 0.5) / ramp
        w[:ramp] = np.sin(0.5 * math.pi * x)
        w[-ramp:] = w[:ramp][::-1]
    return w


def _periodic_smooth_field(n: int, cells: int, rng: np.random.Generator) -> np.ndarray:
    """Unit-std smooth random field on an n x n torus with about ``cells`` blobs per side (float32)."""
    g = rng.standard_normal((cells, cells)).astype(np.float32)
    pad = 2
    gp = np.pad(g, pad, mode="wrap")
    coarse = 16  # texels per sample of the intermediate grid; the field is smooth at this scale
    m = n // coarse
    cell = m / cells
    mid = cv2.resize(gp, (int(round((cells + 2 * pad) * cell)),) * 2, interpolation=cv2.INTER_CUBIC)
    off = int(round(pad * cell))
    mid = np.pad(mid[off : off + m, off : off + m], 1, mode="wrap")
    big = cv2.resize(mid, ((m + 2) * coarse,) * 2, interpolation=cv2.INTER_LINEAR)
    f = big[coarse : coarse + n, coarse : coarse + n]
    f = f - f.mean()
    return f / max(float(f.std()), 1e-9)


def _pyramid_level_down(img: np.ndarray) -> np.ndarray:
    """pyrDown of a periodic image keeping periodicity (wrap-pad, reduce, crop)."""
    pad = 8
    p = np.pad(img, pad, mode="wrap")
    d = cv2.pyrDown(p)
    return np.ascontiguousarray(
        d[pad // 2 : pad // 2 + img.shape[0] // 2, pad // 2 : pad // 2 + img.shape[1] // 2]
    )


@functools.lru_cache(maxsize=4)
def build_ground_texture(ground: GroundParams) -> GroundTexture:
    """The seamless multi-scale ground atlas (cached: built once per process per parameter set)."""
    from skimage import data as skdata

    rng = np.random.default_rng(ground.seed)
    photos = []
    for img in (skdata.grass(), skdata.gravel(), skdata.brick()):
        f = img.astype(np.float32)
        f = (f - f.mean()) / f.std()
        photos.append(f)
    n = int(round(ground.size * ground.px_per_m))
    S = ground.photo_stride
    P = _PHOTO_SIZE
    ramp = P - S
    w1 = _raised_cosine_window(P, ramp).astype(np.float32)
    w = np.outer(w1, w1)
    w2 = w * w
    # Accumulate on a canvas with a border of ``ramp`` texels, then fold the border onto the
    # opposite side: patches that straddle the atlas edge wrap around (a torus).
    acc = np.zeros((n + ramp, n + ramp), np.float32)
    wsq = np.zeros((n + ramp, n + ramp), np.float32)
    cells = n // S
    for ci in range(cells):
        for cj in range(cells):
            k = int(rng.integers(len(photos)))
            patch = np.rot90(photos[k], int(rng.integers(4)))
            if rng.integers(2):
                patch = patch[:, ::-1]
            gain = float(rng.uniform(0.8, 1.2))
            r0, c0 = ci * S, cj * S  # canvas offset ramp/2 => atlas texel (r0 - ramp/2)
            acc[r0 : r0 + P, c0 : c0 + P] += (gain * w) * patch
            wsq[r0 : r0 + P, c0 : c0 + P] += w2

    def fold(a: np.ndarray) -> np.ndarray:
        h = ramp // 2
        out = a[h : h + n, h : h + n].copy()
        out[-h:, :] += a[:h, h : h + n]
        out[:h, :] += a[n + h :, h : h + n]
        out[:, -h:] += a[h : h + n, :h]
        out[:, :h] += a[h : h + n, n + h :]
        out[-h:, -h:] += a[:h, :h]
        out[:h, :h] += a[n + h :, n + h :]
        out[-h:, :h] += a[:h, n + h :]
        out[:h, -h:] += a[n + h :, :h]
        return out

    fine = fold(acc) / np.sqrt(np.maximum(fold(wsq), 1e-12))  # variance-preserving blend
    size_m = ground.size
    mod = _periodic_smooth_field(n, max(2, int(round(size_m / 1.0))), rng)  # 1 m-scale contrast
    bright = _periodic_smooth_field(n, max(2, int(round(size_m / 3.0))), rng)  # 3 m-scale brightness
    contrast = ground.contrast * np.clip(1.0 + ground.coarse_contrast_mod * mod, 0.4, None)
    img = ground.mean_level + contrast * fine + ground.coarse_brightness * bright  # float32
    level0 = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    levels = [level0]
    while levels[-1].shape[0] >= 64 and len(levels) < 8:
        levels.append(_pyramid_level_down(levels[-1]))
    return GroundTexture(tuple(levels), ground.px_per_m, float(level0.mean()))


# --------------------------------------------------------------------------- rendering


def _undistort_normalised(
    xd: np.ndarray, yd: np.ndarray, k1: float, k2: float
) -> tuple[np.ndarray, np.ndarray]:
    """Invert r_d = r (1 + k1 r² + k2 r⁴) by fixed-point iteration."""
    xu, yu = xd.copy(), yd.copy()
    for _ in range(20):
        r2 = xu * xu + yu * yu
        f = 1.0 + k1 * r2 + k2 * r2 * r2
        xu, yu = xd / f, yd / f
    return xu, yu


@dataclass
class Renderer:
    """Everything a frame needs that does not change per frame: K, atlas, noise bank, maps."""

    params: CameraParams
    texture: GroundTexture
    K: np.ndarray = field(init=False)
    _K_render: np.ndarray = field(init=False)
    _render_size: tuple[int, int] = field(init=False)
    _maps: tuple | None = field(init=False)

    def __post_init__(self) -> None:
        p = self.params
        if p.binning != 1:
            raise ValueError(
                "Renderer renders the delivered image: pass CameraParams.image() (make_renderer does)"
            )
        self.K = p.K
        self._maps = None
        self._K_render = self.K.copy()
        self._render_size = (p.width, p.height)
        if p.k1 != 0.0 or p.k2 != 0.0:
            # Render an ideal pinhole view on a canvas large enough for every distorted pixel,
            # then remap it once through fixed maps.
            uu, vv = np.meshgrid(np.arange(p.width, dtype=np.float64), np.arange(p.height, dtype=np.float64))
            xd, yd = (uu - p.cx) / p.fx, (vv - p.cy) / p.fy
            xu, yu = _undistort_normalised(xd, yd, p.k1, p.k2)
            # Pixels where the polynomial cannot be inverted (beyond its fold-over) see nothing.
            r2 = xu * xu + yu * yu
            f = 1.0 + p.k1 * r2 + p.k2 * r2 * r2
            valid = (np.hypot(xu * f - xd, yu * f - yd) < 1e-6) & (f > 0.0)
            mx, my = p.fx * xu + p.cx, p.fy * yu + p.cy
            limit = 0.25 * max(p.width, p.height)  # px, largest margin rendered around the pinhole view
            valid &= (mx > -limit) & (mx < p.width - 1 + limit) & (my > -limit) & (my < p.height - 1 + limit)
            mx, my = np.where(valid, mx, -1e4), np.where(valid, my, -1e4)
            left = int(math.ceil(max(0.0, -mx[valid].min()))) + 2
            top = int(math.ceil(max(0.0, -my[valid].min()))) + 2
            right = int(math.ceil(max(0.0, mx[valid].max() - (p.width - 1)))) + 2
            bottom = int(math.ceil(max(0.0, my[valid].max() - (p.height - 1)))) + 2
            self._K_render[0, 2] += left
            self._K_render[1, 2] += top
            self._render_size = (p.width + left + right, p.height + top + bottom)
            self._maps = cv2.convertMaps(
                (mx + left).astype(np.float32), (my + top).astype(np.float32), cv2.CV_16SC2
            )

    def render_pose(
        self, p_W: np.ndarray, q_WB: np.ndarray, patches=(), R_WG: np.ndarray | None = None
    ) -> np.ndarray:
        """Noise-free image (uint8 H x W) of the ground seen from the body pose (p_W, q_WB).

        ``patches``: textureless regions of the ground, convex polygons (N x 2 arrays of x, y
        in m in the ground's plane) drawn in the texture's mean grey over the warped texture.
        ``R_WG``: a sloped ground's frame (``dynamics.GroundParams.R_WG``; level if None): the
        texture lies in its x-y plane, so the camera is rendered from its pose in that frame."""
        p_WC, R_WC = camera_pose(
            np.asarray(p_W, float), np.asarray(q_WB, float), np.asarray(self.params.t_BC), self.params.R_BC
        )
        if R_WG is not None:
            p_WC, R_WC = R_WG.T @ p_WC, R_WG.T @ R_WC
        img = self._render_camera(p_WC, R_WC, patches)
        if self._maps is not None:
            img = cv2.remap(
                img,
                self._maps[0],
                self._maps[1],
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
        return img

    def _render_camera(self, p_WC: np.ndarray, R_WC: np.ndarray, patches=()) -> np.ndarray:
        w, h = self._render_size
        K = self._K_render
        tex = self.texture
        height = float(p_WC[2])
        if height < _MIN_CAMERA_HEIGHT:
            return np.full((h, w), int(round(tex.mean_level)), np.uint8)
        fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
        # K⁻¹ of a pinhole K in closed form (no LAPACK call per frame).
        K_inv = np.array([[1.0 / fx, 0.0, -cx / fx], [0.0, 1.0 / fy, -cy / fy], [0.0, 0.0, 1.0]])
        # World z of the (unnormalised) ray through pixel (u, v): a u + b v + c.
        a, b, c = (float(x) for x in R_WC[2, :] @ K_inv)
        # Texel footprint of the central pixel picks the pyramid level (anti-aliasing): the
        # optical axis (0, 0, 1)_C has world z R_WC[2, 2] and meets the ground at range h / -z.
        dz_c = float(R_WC[2, 2])
        ground_range = height / -dz_c if dz_c < -1e-3 else self.params.max_ground_range
        texels = ground_range / fx * tex.px_per_m  # texels per pixel at the centre
        level = min(
            len(tex.levels) - 1, max(0, math.ceil(math.log2(max(texels, 1e-9) / _MAX_TEXELS_PER_PIXEL)))
        )
        # The ground repeats every atlas period: move the camera by whole periods to the period
        # it sees from the centre of the atlas (same image; keeps warpPerspective off its slow
        # wrap-around border path).
        period = tex.n / tex.px_per_m
        px = float(p_WC[0]) - period * round(float(p_WC[0]) / period)
        py = float(p_WC[1]) - period * round(float(p_WC[1]) / period)
        # H = K R_CW [e_x e_y -p] (ground_homography), so H⁻¹ = [e_x e_y -p]⁻¹ R_WC K⁻¹ with
        # [e_x e_y -p]⁻¹ = [[1, 0, -p_x/p_z], [0, 1, -p_y/p_z], [0, 0, -1/p_z]].
        B = np.array([[1.0, 0.0, -px / height], [0.0, 1.0, -py / height], [0.0, 0.0, -1.0 / height]])
        M = tex.atlas_from_ground(level) @ (B @ (R_WC @ K_inv))
        n_level = tex.levels[level].shape[0]
        # dz, the world z of the ray (u, v, 1) scaled to unit depth, is linear in (u, v): the
        # ground point's depth along the optical axis is height / -dz. Ground deeper than
        # max_ground_range shows the texture mean (haze); dz >= 0 never meets the ground (sky).
        # Both regions are half-planes of the image, filled as polygons; only the bounding box
        # of the near ground is warped.
        far_dz = -height / self.params.max_ground_range
        mean = int(round(tex.mean_level))
        if max(c, a * (w - 1) + c, b * (h - 1) + c, a * (w - 1) + b * (h - 1) + c) <= far_dz:
            border = _warp_border(M, 0, 0, w - 1, h - 1, n_level)
            img = cv2.warpPerspective(tex.levels[level], M, (w, h), flags=_WARP_FLAGS, borderMode=border)
            for poly in patches:
                _fill_ground_polygon(img, poly, K, p_WC, R_WC, mean)
            return img
        img = np.full((h, w), mean, np.uint8)
        near = _half_plane_polygon(w, h, -a, -b, far_dz - c)
        if near is not None:
            u0, v0 = (int(max(0, math.floor(x) - 1)) for x in near.min(axis=0))
            u1, v1 = (int(min(lim, math.ceil(x) + 2)) for x, lim in zip(near.max(axis=0), (w, h)))
            T = np.array([[1.0, 0.0, u0], [0.0, 1.0, v0], [0.0, 0.0, 1.0]])  # ROI pixel -> image pixel
            border = _warp_border(M, u0, v0, u1 - 1, v1 - 1, n_level)
            cv2.warpPerspective(
                tex.levels[level],
                M @ T,
                (u1 - u0, v1 - v0),
                dst=img[v0:v1, u0:u1],
                flags=_WARP_FLAGS,
                borderMode=border,
            )
            for poly in patches:
                _fill_ground_polygon(img, poly, K, p_WC, R_WC, mean)
            _fill_half_plane(img, a, b, c - far_dz, mean)
        _fill_half_plane(img, a, b, c, self.params.sky_value)
        return img


_WARP_FLAGS = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP


def _warp_border(M: np.ndarray, u0: float, v0: float, u1: float, v1: float, n: int) -> int:
    """The border mode for warping the pixel box [u0, u1] x [v0, v1] through M (pixel -> texel).

    When the whole box maps inside the n x n atlas level (every bilinear neighbour a real
    texel) the border is never read, and OpenCV's vectorised path for BORDER_REPLICATE is
    about 25 % faster than its BORDER_WRAP path; otherwise the periodic ground needs WRAP.
    The box maps to a convex quadrilateral when the homography's denominator is positive
    at its four corners, so checking the corners suffices."""
    lo, hi = 1.0, n - 3.0  # texels: a margin for the fixed-point rounding of the coordinates
    for u, v in ((u0, v0), (u1, v0), (u0, v1), (u1, v1)):
        den = M[2, 0] * u + M[2, 1] * v + M[2, 2]
        if den <= 1e-12:
            return cv2.BORDER_WRAP
        x = (M[0, 0] * u + M[0, 1] * v + M[0, 2]) / den
        y = (M[1, 0] * u + M[1, 1] * v + M[1, 2]) / den
        if not (lo <= x <= hi and lo <= y <= hi):
            return cv2.BORDER_WRAP
    return cv2.BORDER_REPLICATE


def _half_plane_polygon(w: int, h: int, a: float, b: float, c: float) -> np.ndarray | None:
    """The part of the image rectangle where a u + b v + c >= 0, as polygon vertices (or None)."""
    corners = [(0.0, 0.0), (w - 1.0, 0.0), (w - 1.0, h - 1.0), (0.0, h - 1.0)]
    f = [a * u + b * v + c for u, v in corners]
    poly = []
    for i in range(4):  # Sutherland-Hodgman against one edge
        (u0, v0), (u1, v1) = corners[i], corners[(i + 1) % 4]
        f0, f1 = f[i], f[(i + 1) % 4]
        if f0 >= 0.0:
            poly.append((u0, v0))
        if (f0 >= 0.0) != (f1 >= 0.0):
            s = f0 / (f0 - f1)
            poly.append((u0 + s * (u1 - u0), v0 + s * (v1 - v0)))
    return np.array(poly) if len(poly) >= 3 else None


def _fill_ground_polygon(
    img, poly_W: np.ndarray, K: np.ndarray, p_WC: np.ndarray, R_WC: np.ndarray, value: int
) -> None:
    """Paint the ground polygon ``poly_W`` (N x 2, convex, world x, y in m) with ``value``.

    The polygon is first clipped to the ground in front of the camera (depth along the optical
    axis >= a few cm; depth is linear on the ground plane), so that the plane homography maps
    it to a proper image polygon; sky and haze are painted over it afterwards."""
    r = R_WC[:, 2]  # optical axis in world: depth of ground point X is r . (X - p_WC)
    d0 = -float(r @ p_WC)
    min_depth = 0.02  # m
    pts = [tuple(v) for v in np.asarray(poly_W, float)]
    f = [r[0] * x + r[1] * y + d0 - min_depth for x, y in pts]
    clipped = []
    for i in range(len(pts)):  # Sutherland-Hodgman against the near plane
        (x0, y0), (x1, y1) = pts[i], pts[(i + 1) % len(pts)]
        f0, f1 = f[i], f[(i + 1) % len(pts)]
        if f0 >= 0.0:
            clipped.append((x0, y0))
        if (f0 >= 0.0) != (f1 >= 0.0):
            s = f0 / (f0 - f1)
            clipped.append((x0 + s * (x1 - x0), y0 + s * (y1 - y0)))
    if len(clipped) < 3:
        return
    H = ground_homography(K, p_WC, R_WC)
    g = np.column_stack([np.array(clipped), np.ones(len(clipped))]) @ H.T
    uv = g[:, :2] / g[:, 2:3]
    lim = 1e5  # px: keeps fixed-point coordinates inside int32
    uv = np.clip(uv, -lim, lim)
    cv2.fillPoly(img, [np.round(uv * 16.0).astype(np.int32)], int(value), lineType=cv2.LINE_AA, shift=4)


def _fill_half_plane(img: np.ndarray, a: float, b: float, c: float, value: int) -> None:
    """Set the pixels with a u + b v + c >= 0 to ``value``."""
    poly = _half_plane_polygon(img.shape[1], img.shape[0], a, b, c)
    if poly is not None:
        cv2.fillPoly(img, [np.round(poly).astype(np.int32)], int(value))


@functools.lru_cache(maxsize=4)
def make_renderer(params: CameraParams, ground: GroundParams) -> Renderer:
    """The renderer of this camera's delivered image (binned if it bins) and ground (cached:
    the atlas takes seconds to build)."""
    return Renderer(params.image(), build_ground_texture(ground))


def render(p_W: np.ndarray, q_WB: np.ndarray, renderer: Renderer | None = None) -> np.ndarray:
    """Pure rendering of the default camera and ground for the body pose (no noise, no faults)."""
    if renderer is None:
        cam, ground, _ = load_camera_config()
        renderer = make_renderer(cam, ground)
    return renderer.render_pose(p_W, q_WB)


class _NoiseBank:
    """Pre-drawn Gaussian noise (seeded); each frame adds a random crop of one of a few banks.

    The noise is stored as its positive and negative parts in uint8, so adding it is two
    saturating OpenCV operations, in place (about 0.06 ms), instead of a per-frame normal
    draw (5 ms).
    """

    def __init__(
        self, shape: tuple[int, int], std: float, rng: np.random.Generator, n: int = 2, margin: int = 64
    ):
        h, w = shape
        self.shape = shape
        self.margin = margin
        self.bank = []
        for _ in range(n):
            z = np.clip(np.rint(rng.standard_normal((h + margin, w + margin)) * std), -255, 255)
            self.bank.append((np.clip(z, 0, 255).astype(np.uint8), np.clip(-z, 0, 255).astype(np.uint8)))

    def draw(self, rng: np.random.Generator) -> tuple[int, int, int]:
        """The random part of one frame's noise: (bank, row offset, column offset)."""
        k = int(rng.integers(len(self.bank)))
        dy, dx = (int(v) for v in rng.integers(self.margin, size=2))
        return k, dy, dx

    def apply(self, img: np.ndarray, drawn: tuple[int, int, int]) -> np.ndarray:
        """Add the noise ``drawn`` to ``img`` in place, saturating; returns ``img``."""
        h, w = self.shape
        k, dy, dx = drawn
        pos, neg = self.bank[k]
        cv2.add(img, pos[dy : dy + h, dx : dx + w], dst=img)
        cv2.subtract(img, neg[dy : dy + h, dx : dx + w], dst=img)
        return img


_IMAGE = ImageFrame.__dict__["image"]  # the frame's own slot for its pixels


class RenderedOnRead(ImageFrame):
    """An ``ImageFrame`` whose pixels are rendered when ``image`` is first read
    (``Camera._exposure``): a frame nobody reads (the stack ignores frames before stage 3)
    costs no rendering. The same pixels as rendered at once; the frame is a camera frame like
    any other to every reader."""

    __slots__ = ("_render",)

    def __init__(self, t: float, render):
        self.t = t
        self._render = render

    @property
    def image(self) -> np.ndarray:
        if self._render is not None:
            _IMAGE.__set__(self, self._render())
            self._render = None
        return _IMAGE.__get__(self)


def event_poll_rate(params: CameraParams) -> float:
    """Hz, how often the world need ask the camera: on the ``poll_rate_hz`` grid (the timing
    resolution), only the points where an exposure or a delivery can fall. With the frame
    period and the latency whole multiples of the grid step (20 and 10 steps by default), that
    is every gcd-th step (10 ms): the same frames at the same times as polling every step,
    for a tenth of the world's calls into Python. Otherwise every step."""
    steps = [params.poll_rate_hz / params.frame_rate_hz, params.latency * params.poll_rate_hz]
    whole = [round(s) for s in steps]
    if any(abs(s - w) > 1e-9 * max(1.0, s) for s, w in zip(steps, whole)) or whole[0] < 1:
        return params.poll_rate_hz
    return params.poll_rate_hz / math.gcd(*whole)


class Camera:
    """The camera as a world sensor (``world/sensor.py``): polled on ``poll_rate_hz``'s grid
    where its events can fall (``event_poll_rate``), exposes a
    frame every 1/frame_rate_hz, delivers it ``latency`` seconds later as
    ``ImageFrame(t=mid-exposure time, image)``.
    """

    def __init__(self, params: CameraParams, ground: GroundParams, faults: CameraFaults | None = None):
        params = params.image()  # a binned camera is rendered directly at its delivered size
        self.params = params
        self.faults = faults or CameraFaults()
        self.renderer = make_renderer(params, ground)
        # textureless ground regions (world polygons): the configured one, and any a scenario
        # lays down during the run (``add_textureless_patch``)
        self.patches: list[np.ndarray] = list(self.faults.patches())
        self.rate_hz = event_poll_rate(params)
        self._period = 1.0 / params.frame_rate_hz
        self._noise: _NoiseBank | None = None
        self._next_exposure = 0.0
        self._pending: collections.deque = collections.deque()
        self.frames_exposed = 0
        self._R_WG: np.ndarray | None = None  # the ground's frame when sloped (see_ground)

    def see_ground(self, ground) -> None:
        """Render this ground (``dynamics.GroundParams``: level or sloped); the world calls it
        when the sensor is added (``sensor.py``)."""
        self._R_WG = ground.R_WG if ground.sloped else None

    def footprint_along_body_x(self, height: float) -> float:
        """m of level ground the image spans along the body x axis, seen level from ``height`` m."""
        p = self.params
        u, v = np.abs(R_BC.T @ np.array([1.0, 0.0, 0.0]))[:2]  # body x in camera axes
        return height * (u * p.width / p.fx + v * p.height / p.fy)

    def add_textureless_patch(self, polygon_W) -> None:
        """Make the convex ground polygon (N x 2 world x, y in m) uniform grey from now on."""
        poly = np.asarray(polygon_W, float)
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.isfinite(poly).all():
            raise ConfigError("textureless patch must be N >= 3 finite (x, y) corners")
        self.patches.append(poly)

    def start(self, t0: float, rng: np.random.Generator) -> None:
        self._next_exposure = t0 + self._period
        self._pending.clear()
        self.frames_exposed = 0
        p = self.params
        self._noise = _NoiseBank((p.height, p.width), p.noise_std, rng) if p.noise_std > 0.0 else None

    def expose(self, truth: TruthState, t: float, rng: np.random.Generator) -> np.ndarray:
        """The image exposed around time t (mid-exposure) of the true state ``truth``."""
        return self._exposure(truth, t, rng)()

    def _exposure(self, truth: TruthState, t: float, rng: np.random.Generator):
        """What the image exposed around t will be, as a function that renders it: the pose,
        the ground's patches, the gain and the noise's random draws are taken now (the random
        stream advances as if it were rendered now), the pixels when it is called."""
        p = self.params
        if self.faults.blacked_out(t):
            return lambda: np.zeros((p.height, p.width), np.uint8)
        p_W, v_W = np.array(truth.p_W, float), np.array(truth.v_W, float)
        q_WB, omega_B = np.array(truth.q_WB, float), np.array(truth.omega_B, float)
        patches, R_WG, renderer = list(self.patches), self._R_WG, self.renderer
        g = self.faults.gain(t)
        noise = self._noise
        drawn = noise.draw(rng) if noise is not None else None

        def render() -> np.ndarray:
            if p.blur_samples <= 1 or p.exposure <= 0.0:
                img = renderer.render_pose(p_W, q_WB, patches, R_WG)
            else:
                # Motion blur: average of homographies over the exposure at constant v_W, omega_B.
                acc = np.zeros((p.height, p.width), np.float32)
                for k in range(p.blur_samples):
                    tau = (k / (p.blur_samples - 1) - 0.5) * p.exposure
                    q = q_mul(q_WB, q_exp(omega_B * tau))
                    acc += renderer.render_pose(p_W + v_W * tau, q, patches, R_WG)
                img = np.clip(np.rint(acc / p.blur_samples), 0, 255).astype(np.uint8)
            if g != 1.0:
                img = cv2.convertScaleAbs(img, alpha=g)
            if drawn is not None:
                img = noise.apply(img, drawn)
            return img

        return render

    def sample(self, truth: TruthState, t: float, rng: np.random.Generator) -> ImageFrame | None:
        if self._noise is None and self.params.noise_std > 0.0:
            self.start(t - self._period, rng)
        if t >= self._next_exposure - 1e-9:
            self.frames_exposed += 1
            self._pending.append(RenderedOnRead(t, self._exposure(truth, t, rng)))
            while self._next_exposure <= t + 1e-9:
                self._next_exposure += self._period
        if self._pending and t >= self._pending[0].t + self.params.latency - 1e-9:
            return self._pending.popleft()
        return None


# --------------------------------------------------------------------------- benchmarks


def run_benchmarks(n: int = 300):
    """Render time per 752x480 frame (``quadrecover bench``; the VO times are in
    ``quadrecover.onboard.vision.bench``). Poses drift at 1.5 m with a small wobble."""
    from ..benchtools import time_per_call
    from ..geometry import q_from_rpy

    cam, ground, _ = load_camera_config()
    k = [0]

    def pose():
        k[0] += 1
        t = k[0] * 0.02
        return np.array([0.7 * t, 0.3 * t, 1.5]), q_from_rpy(
            0.03 * math.sin(3.1 * t), 0.03 * math.sin(2.3 * t), 0.2
        )

    out = []
    cam = dataclasses.replace(cam, binning=1)  # 752x480 unless a row says binned
    plain = make_renderer(dataclasses.replace(cam, noise_std=0.0), ground)
    out.append(
        time_per_call(
            "camera render 752x480 (homography warp)", lambda: plain.render_pose(*pose()), n, "aim <= 1500 us"
        )
    )
    rng = np.random.default_rng(0)
    for binning in (1, 2):
        camera = Camera(dataclasses.replace(cam, binning=binning), ground)
        camera.start(0.0, rng)

        def expose(camera=camera):
            p, q = pose()
            truth = TruthState(0.0, p, np.zeros(3), q, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(4))
            return camera.expose(truth, 0.0, rng)

        size = "752x480" if binning == 1 else "binned 2x2, 376x240"
        out.append(
            time_per_call(f"camera frame with sensor noise ({size})", expose, n, "aim <= 600 us (issue 20)")
        )
    blur = make_renderer(dataclasses.replace(cam, noise_std=0.0, k1=-0.2, k2=0.03), ground)
    out.append(
        time_per_call(
            "camera render with radial distortion (remap)", lambda: blur.render_pose(*pose()), n // 3
        )
    )
    tilted = q_from_rpy(0.0, -np.deg2rad(80.0), 0.0)
    out.append(
        time_per_call(
            "camera render near the horizon (sky mask)",
            lambda: plain.render_pose(np.array([0, 0, 1.5]), tilted),
            n // 3,
        )
    )
    return out
