# Track 2: a bottle shape with an S-bend, driven counter-clockwise: four left-hand corners (R ~0.72 m) and, on the
# west side, a chicane (left 35 deg, 0.2 m straight, right 35 deg at R 0.75 m) that narrows the bottom half.
# LEC training data only. Built like track 1 (smoothed straights and arcs sampled every 0.25 m).
name: track2
lane_width: 0.70      # m, between the inner edges of the two tape lines
line_width: 0.05      # m, width of each white tape line
tarp: [3.05, 3.66]    # m, the 10' x 12' blue tarp (x right, y up)
start: 0              # laps start at centerline[0]; the car faces centerline[1]
centerline:           # m, closed loop in travel order (the last point joins the first)
  - [1.697, 0.541]  # start line, bottom side
  - [1.949, 0.561]
  - [2.187, 0.645]
  - [2.381, 0.805]
  - [2.509, 1.022]
  - [2.554, 1.270]
  - [2.547, 1.524]
  - [2.534, 1.777]
  - [2.520, 2.030]
  - [2.507, 2.283]
  - [2.482, 2.534]
  - [2.393, 2.770]
  - [2.227, 2.960]
  - [2.006, 3.082]
  - [1.757, 3.121]
  - [1.504, 3.112]
  - [1.251, 3.099]
  - [1.002, 3.059]
  - [0.778, 2.943]
  - [0.608, 2.757]
  - [0.512, 2.524]
  - [0.499, 2.272]
  - [0.560, 2.027]
  - [0.691, 1.811]
  - [0.835, 1.603]
  - [0.919, 1.365]
  - [0.956, 1.115]
  - [1.050, 0.880]
  - [1.218, 0.693]
  - [1.441, 0.575]
