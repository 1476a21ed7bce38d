# On-board visual odometry (paper Sec. III-B stage 3, Sec. IV-A). The calibration here is what the on-board computer
# believes about its camera; by default it equals the simulated camera (params/camera.yaml),
# and a test checks that. SI units, pixels in px.
calibration:
  width: 752  # px, mvBlueFOX-MLC200w (paper Sec. IV-A)
  height: 480  # px
  fx: 315.5  # px, rpg_svo down-looking test camera (rpg_svo documentation: fx = fy = 315.5, cx = 376, cy = 240)
  fy: 315.5  # px
  cx: 376.0  # px
  cy: 240.0  # px
  binning: 2  # 1, the camera's on-sensor binning (1, 2 or 4): frames arrive width/binning x height/binning (376x240); the values above stay the full-resolution sensor's. Equals camera.yaml's (a test checks it)
  k1: 0.0  # 1, radial distortion r^2 term (own VO undistorts points; the SVO binding cannot)
  k2: 0.0  # 1, radial distortion r^4 term
  t_BC: [0.06, 0.0, -0.03]  # m, optical centre in the body frame (camera x = body -y, y = body -x, z = body -z)

frontend:
  backend: own  # "own" (OpenCV VO here) or "svo" (SVO 1.0 via svo-cpp); chosen by measurement, see bench.py
  min_init_height: 0.2  # m, below this the height hint is not trusted for the scale (TeraRanger One min range 0.2 m)
  max_init_height: 14.0  # m, TeraRanger One max range (paper Sec. IV-A)
  lost_reset_time: 1.0  # s, LOST for longer than this -> reset and re-initialise (new session). Assumption
  min_quality: 0.15  # 1, below this a tracked pose is reported as LOST-quality (no measurement). Assumption

svo:
  # svo-cpp 1.5.0 (pinned in pyproject). Names are SVO's Config keys (rpg_svo config.cpp defaults noted).
  max_fts: 120  # 1, features tracked per frame (SVO default 120)
  # px settings are sensor pixels (752x480), divided by calibration.binning for SVO (svo_backend.py)
  grid_size: 25  # px, feature grid cell (SVO default 25)
  init_min_disparity: 40.0  # px, median KLT disparity before the second keyframe (SVO default 50)
  init_min_tracked: 50  # 1, (SVO default 50)
  init_min_inliers: 40  # 1, homography RANSAC inliers (SVO default 40)
  quality_min_fts: 50  # 1, fewer tracked features = tracking bad (SVO default 50)
  quality_max_drop_fts: 40  # 1, (SVO default 40)
  kfselect_mindist: 0.12  # 1, keyframe distance relative to scene depth (SVO default 0.12)
  n_pyr_levels: 3  # 1, (SVO default 3)
  # false: when SVO leaves RELOCALIZING the adapter resets it and re-initialises instead of
  # trusting the relocalised pose (measured here: after 0.5 s of black frames at 0.76 m/s
  # drift, SVO "relocalised" 0.46 m off and kept that offset; tests/vision blackout test).
  trust_relocalisation: false

own:
  grid_cols: 16  # 1, feature grid columns (752 / 16 = 47 px cells)
  grid_rows: 10  # 1, feature grid rows (480 / 10 = 48 px cells)
  corner_quality: 0.01  # 1, goodFeaturesToTrack quality level relative to the best corner in a cell
  min_corner_distance: 10.0  # px
  target_features: 150  # 1, features kept alive; new corners fill empty cells below this
  # px settings are sensor pixels (752x480) whatever the binning: the VO keeps its points in sensor pixels
  track_half_resolution: true  # unbinned camera only: KLT and corner detection on the 376x240 pyrDown image, about 5x faster, drift still < 0.3 % (tests/vision); a binned frame is tracked as delivered
  klt_window: 9  # px of the tracking image (18 full-resolution px), KLT window side
  klt_levels: 3  # 1, pyramid levels above the tracking image: braking in stage 4 rotates the camera at several rad/s, tens of px per frame at 50 Hz (1 level lost tracking in 6 of 20 indoor throws)
  klt_fb_threshold: 0.0  # px, forward-backward KLT check while tracking; 0 = off (PnP-RANSAC rejects outliers; halves the KLT cost)
  # While tracking, a constant-velocity motion model predicts each track (own_vo.py, step 4), so
  # KLT needs fewer levels: 1 level is 0.5 ms instead of 0.75 ms per frame, with drift equal or
  # lower on the tests/vision sequences (0 levels: 0.3 ms, but drift up to 1.5x). Measured.
  klt_predicted_levels: 1  # 1, pyramid levels above the tracking image for predicted tracks
  klt_predicted_min_ok: 0.9  # 1, fewer tracked than this share with the prediction -> full pyramid from the last position (about 1 % of frames). Assumption
  # PnP: the prediction refined by LM on all tracks, then on the inliers, is the pose when at
  # least this share are inliers (in the indoor throws 88 % of the frames have no outlier track,
  # 99 % fewer than 5 %); otherwise PnP-RANSAC. Saves about 0.5 ms per frame. Measured.
  pnp_fast_inliers: 0.8  # 1
  init_min_features: 100  # 1, corners needed for a first keyframe (SVO uses 100)
  init_min_disparity: 40.0  # px, median disparity before the homography is decomposed
  init_min_inliers: 60  # 1, homography RANSAC inliers
  init_max_frames: 60  # 1, frames in INITIALIZING before the first keyframe is replaced
  ransac_threshold: 2.0  # px, homography and PnP RANSAC reprojection threshold
  pnp_min_inliers: 25  # 1, fewer inliers -> LOST
  triangulation_min_angle: 0.035  # rad (about 2 deg), parallax before a candidate becomes a map point
  max_reprojection_error: 2.0  # px, triangulated points above this are dropped
  # New corners get their depth from the ground plane fitted to the tracked map points
  # (own_vo.py, step 5). Without it the map thins out while hovering (no parallax for new
  # corners) and tracking is lost in stage 5: 6 of 20 indoor throws fell back from lock.
  ground_plane_prior: true
  reloc_min_inliers: 30  # 1, PnP inliers against the last keyframe to relocalise
