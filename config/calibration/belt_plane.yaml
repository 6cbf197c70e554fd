%YAML:1.0
---
# The camera's pose relative to the plane the objects move in (thesis Sec. 3.4.2: a checkerboard
# laid on the belt, cv::solvePnP): rvec (Rodrigues, radians) and tvec (metres) take a point in
# the belt frame (x along the belt, y across it, z up, origin at the ROI centre on the belt
# surface) into the camera frame (x right, y down, z forward). These are the conveyor scene's
# (config/scenes/conveyor.toml [camera.pose]: 1.8 m above the ROI centre, looking straight
# down, image up = belt +y): replace them with your own.
rvec: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 3.141592653589793, 0., 0. ]
tvec: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0., 0., 1.8 ]
