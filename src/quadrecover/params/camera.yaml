# The down-looking camera of the simulated world (what the on-board VO sees): a global-shutter monochrome
# camera like the paper's mvBlueFOX-MLC200w (Sec. IV-A), looking at a textured flat ground.
# SI units; pixel quantities in px, grey levels in DN (0-255).
camera:
  width: 752  # px, mvBlueFOX-MLC200w sensor width (paper Sec. IV-A)
  height: 480  # px, mvBlueFOX-MLC200w sensor height (paper Sec. IV-A)
  fx: 315.5  # px, rpg_svo's down-looking test camera (rpg_svo documentation), about 100 deg horizontal FOV
  fy: 315.5  # px, same source
  cx: 376.0  # px, same source
  cy: 240.0  # px, same source
  # 1, on-sensor binning: 2 averages 2x2 pixels and delivers 376x240 with halved intrinsics (the paper's
  # mvBlueFOX-MLC200w sensor supports 2x2 binning); 1, 2 or 4. The values above stay the full-resolution
  # sensor's; the delivered image's are CameraParams.image() (world/camera.py). 2 by measurement (README,
  # "Camera binning"): the same tracking and recovery as 752x480, at 1.4-1.6x the speed; 1 = the paper's 752x480
  binning: 2
  k1: 0.0  # 1, radial distortion r_d = r (1 + k1 r^2 + k2 r^4) on normalised radius; 0 = ideal pinhole (assumption)
  k2: 0.0  # 1, see k1
  frame_rate_hz: 50.0  # Hz, frames per second; 30-90 allowed (checked in world/camera.py)
  latency: 0.010  # s, mid-exposure to delivery on board (USB transfer + driver). Assumption, a few ms to tens of ms
  exposure: 0.002  # s, exposure time; used for motion blur. Assumption: bright indoor scene, 1-5 ms
  blur_samples: 1  # 1, homographies averaged over the exposure; 1 = no motion blur (assumption: off by default)
  noise_std: 2.0  # DN, std of additive Gaussian sensor noise; 0 = off. Assumption: a few DN for a CMOS at good light
  t_BC: [0.06, 0.0, -0.03]  # m, optical centre in the body frame (front, under the frame). Assumption
  sky_value: 230  # DN, grey level of pixels whose ray misses the ground in front (assumption: bright sky/ceiling)
  poll_rate_hz: 1000.0  # Hz, the timing resolution of exposures and deliveries; the world asks the camera only at the points of this grid where one can fall (camera.py event_poll_rate: every 10 ms by default); assumption
  mount_rotation: [0.0, 0.0, 0.0]  # rad, rotation vector (camera axes) of the true mount from the nominal one: the world's truth only (0: as calibrated; params/spread.yaml draws it)
  max_ground_range: 20.0  # m, ground deeper than this (along the optical axis) shows the texture mean grey (haze); assumption

ground:
  size: 12.0  # m, side of the square texture atlas; the ground repeats periodically (seamless) beyond it
  px_per_m: 256.0  # texels per metre at the finest level (about 4 mm, the footprint of a pixel at 1.2 m height)
  photo_stride: 384  # texels between the centres of neighbouring photo patches (patches are 512, so 128 overlap)
  contrast: 38.0  # DN, std of the fine (photo) layer
  coarse_contrast_mod: 0.2  # 1, relative std of the 1 m-scale contrast modulation
  coarse_brightness: 18.0  # DN, std of the 3 m-scale brightness layer
  mean_level: 118.0  # DN, mean grey of the ground
  seed: 7  # 1, seed of the texture layout (which photo, flips, modulation fields)

faults:
  # Each list is empty when the fault is off.
  blackout: []  # [t0, t1] s: black frames for exposures in [t0, t1) (fault camera_blackout: 0.5 s by default)
  gain_ramp: []  # [t0, t1, g0, g1]: brightness gain g0 before t0, g1 after t1, linear between (dark-to-bright)
  textureless_patch: []  # [x_min, y_min, x_max, y_max] m in world: uniform grey ground there (fault textureless_patch: vision fails over it)
