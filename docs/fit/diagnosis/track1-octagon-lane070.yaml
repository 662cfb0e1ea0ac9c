# Track 1 as measured on the real DeepNNCar (scope-lab-vu/deep-nn-car): photo data/real-car/tracks.png, left panel,
# rectified by scripts/measure_track1_photo.py (measurements: docs/fit/diagnosis/track1-octagon-measure.json).
# An octagon: a 2.21 x 2.82 m rectangle (centerline) with 45-deg chamfers of 0.73 m, driven clockwise;
# each kink rounded by an arc of R 0.85 m (cuts 7 cm inside the kink); long straights 0.47 and 1.08 m.
# Sampled every 0.25 m; the simulator's periodic spline passes through these points.
# What-if, not a measurement: the lane set to 0.70 m as on the kidney track1.yaml, to separate shape from width.
name: track1-octagon-lane070
lane_width: 0.70      # m, between the inner edges of the two tape lines (photo: left 0.75, right 0.56, top 0.54, bottom 0.49)
line_width: 0.05      # m, width of each white tape line
tarp: [3.05, 3.66]    # m, the 10' x 12' blue tarp (x right, y up)
start: 0              # laps start at centerline[0] (middle of the bottom side); the car faces centerline[1]
centerline:
  - [1.525, 0.420]
  - [1.273, 0.420]
  - [1.026, 0.465]
  - [0.803, 0.580]
  - [0.621, 0.753]
  - [0.493, 0.968]
  - [0.432, 1.212]
  - [0.429, 1.464]
  - [0.429, 1.715]
  - [0.429, 1.967]
  - [0.429, 2.219]
  - [0.435, 2.470]
  - [0.500, 2.713]
  - [0.634, 2.925]
  - [0.820, 3.094]
  - [1.045, 3.203]
  - [1.293, 3.242]
  - [1.545, 3.242]
  - [1.797, 3.242]
  - [2.044, 3.197]
  - [2.267, 3.082]
  - [2.449, 2.910]
  - [2.577, 2.694]
  - [2.637, 2.451]
  - [2.641, 2.199]
  - [2.641, 1.947]
  - [2.641, 1.695]
  - [2.641, 1.444]
  - [2.635, 1.192]
  - [2.570, 0.950]
  - [2.436, 0.738]
  - [2.250, 0.569]
  - [2.025, 0.459]
  - [1.777, 0.420]
