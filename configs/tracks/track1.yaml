# Track 1 as measured on the real DeepNNCar (scope-lab-vu/deep-nn-car): photo data/real-car/tracks.png,
# left panel, rectified by scripts/measure_track1_photo.py
# (measurements: docs/fit/diagnosis/track1-octagon-measure.json).
# An octagon: a 2.32 x 2.93 m rectangle (centerline) with 45-deg chamfers of 0.73 m, driven clockwise;
# each kink rounded by an arc of R 0.85 m (cuts 7 cm inside the kink); long straights 0.58 and 1.19 m.
# Sampled every 0.25 m; the simulator's periodic spline passes through these points.
name: track1
lane_width: 0.59      # m, between the inner edges of the two tape lines (photo: left 0.75, right 0.56, top 0.54, bottom 0.49)
line_width: 0.05      # m, width of each white tape line
tarp: [3.05, 3.66]    # m, the 10' x 12' blue tarp (x right, y up)
start: 0              # laps start at centerline[0] (middle of the bottom side); the car faces centerline[1]
centerline:
  - [1.525, 0.365]
  - [1.275, 0.365]
  - [1.027, 0.392]
  - [0.798, 0.489]
  - [0.606, 0.648]
  - [0.461, 0.851]
  - [0.382, 1.087]
  - [0.369, 1.336]
  - [0.369, 1.586]
  - [0.369, 1.836]
  - [0.369, 2.086]
  - [0.369, 2.336]
  - [0.384, 2.585]
  - [0.466, 2.821]
  - [0.612, 3.022]
  - [0.806, 3.178]
  - [1.037, 3.273]
  - [1.285, 3.297]
  - [1.535, 3.297]
  - [1.785, 3.297]
  - [2.033, 3.270]
  - [2.262, 3.173]
  - [2.454, 3.015]
  - [2.599, 2.812]
  - [2.678, 2.576]
  - [2.691, 2.326]
  - [2.691, 2.076]
  - [2.691, 1.826]
  - [2.691, 1.576]
  - [2.691, 1.326]
  - [2.676, 1.077]
  - [2.594, 0.842]
  - [2.448, 0.640]
  - [2.254, 0.484]
  - [2.023, 0.390]
  - [1.775, 0.365]
