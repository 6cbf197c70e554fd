%YAML:1.0
---
# Camera intrinsics (thesis Sec. 3.4.2: Zhang's calibration) in the layout OpenCV's calibration
# tools write with cv::FileStorage. These are the conveyor scene's camera
# (config/scenes/conveyor.toml [camera]): replace them with your camera's own calibration.
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 800., 0., 320., 0., 800., 240., 0., 0., 1. ]
# k1, k2, p1, p2, k3
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.05, 0.01, 0., 0., 0. ]
