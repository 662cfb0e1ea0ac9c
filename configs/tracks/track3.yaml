# Track 3 (held out: never used for training or RL exploration): a "B" shape, driven counter-clockwise: a long
# straight spine on the west side, four left-hand corners (R 0.7 m) and a right-hand dent between the two bulges
# on the east side (left 26, right 52, left 26 deg at R 0.78 m). Built like track 1.
name: track3
lane_width: 0.70      # m, between the inner edges of the two tape lines
line_width: 0.05      # m, width of each white tape line
tarp: [3.05, 3.66]    # m, the 10' x 12' blue tarp (x right, y up)
start: 0              # laps start at centerline[0]; the car faces centerline[1]
centerline:           # m, closed loop in travel order (the last point joins the first)
  - [1.357, 0.427]  # start line, bottom side
  - [1.605, 0.438]
  - [1.853, 0.454]
  - [2.093, 0.514]
  - [2.298, 0.651]
  - [2.443, 0.851]
  - [2.510, 1.089]
  - [2.492, 1.335]
  - [2.405, 1.567]
  - [2.332, 1.804]
  - [2.336, 2.051]
  - [2.401, 2.290]
  - [2.438, 2.534]
  - [2.393, 2.777]
  - [2.267, 2.990]
  - [2.076, 3.145]
  - [1.842, 3.225]
  - [1.594, 3.231]
  - [1.346, 3.217]
  - [1.100, 3.191]
  - [0.870, 3.100]
  - [0.687, 2.935]
  - [0.571, 2.717]
  - [0.537, 2.472]
  - [0.548, 2.224]
  - [0.562, 1.976]
  - [0.576, 1.729]
  - [0.590, 1.481]
  - [0.604, 1.233]
  - [0.630, 0.987]
  - [0.722, 0.757]
  - [0.887, 0.574]
  - [1.106, 0.460]
