# A downward stereo pair and a forward camera, as a Kalibr camchain (kalibr_calibrate_cameras writes this form):
# cam0 and cam1 0.30 m apart (radial-tangential lenses), cam2 a fisheye turned 15 deg forward (to the image's top).
# T_cn_cnm1 takes camera n-1's coordinates to camera n's (Kalibr's "yaml formats").
cam0:
  camera_model: pinhole
  intrinsics: [533.8, 533.8, 319.5, 239.5]
  distortion_model: radtan
  distortion_coeffs: [-0.12, 0.03, 0.0004, -0.0002]
  resolution: [640, 480]
cam1:
  camera_model: pinhole
  intrinsics: [531.2, 531.9, 321.0, 238.4]
  distortion_model: radtan
  distortion_coeffs: [-0.118, 0.029, -0.0003, 0.0001]
  resolution: [640, 480]
  T_cn_cnm1:
  - [0.99998, 0.0, -0.00628, -0.30]
  - [0.0, 1.0, 0.0, 0.0]
  - [0.00628, 0.0, 0.99998, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
cam2:
  camera_model: pinhole
  intrinsics: [500.0, 500.0, 319.5, 239.5]
  distortion_model: equidistant
  distortion_coeffs: [0.02, -0.01, 0.002, 0.0]
  resolution: [640, 480]
  T_cn_cnm1:
  - [1.0, 0.0, 0.0, 0.15]
  - [0.0, 0.96592583, 0.25881905, 0.0]
  - [0.0, -0.25881905, 0.96592583, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
