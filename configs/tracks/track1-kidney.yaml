# Track 1: a kidney (bean), driven clockwise: four right-hand corners (R ~0.72 m) and a gentle left-hand
# S-dent on the east side (right 20 deg, left 40 deg, right 20 deg at R 0.8 m). Mostly right turns, as the paper
# says of its tracks ("did not have steep left turns"). The first two calibration passes used it as track 1 (their
# fits, diagnosis runs and the Q-table re-learned in the second pass ran on it); the real track 1 is an octagon,
# configs/tracks/track1.yaml (docs/simulator.md, "Third pass"). Kept so those runs reproduce.
# Built by smoothing a turtle path of straights and arcs (curvature averaged over 0.3 m) and sampling it every
# 0.25 m; the simulator's periodic spline passes through these points.
name: track1-kidney
lane_width: 0.70      # m, between the inner edges of the two tape lines
line_width: 0.05      # m, width of each white tape line
tarp: [3.05, 3.66]    # m, the 10' x 12' blue tarp (x right, y up)
start: 0              # laps start at centerline[0]; the car faces centerline[1]
centerline:           # m, closed loop in travel order (the last point joins the first)
  - [1.611, 0.502]  # start line, bottom side
  - [1.360, 0.513]
  - [1.113, 0.558]
  - [0.894, 0.678]
  - [0.729, 0.867]
  - [0.639, 1.100]
  - [0.624, 1.350]
  - [0.637, 1.601]
  - [0.650, 1.852]
  - [0.663, 2.103]
  - [0.676, 2.354]
  - [0.706, 2.603]
  - [0.805, 2.833]
  - [0.976, 3.015]
  - [1.199, 3.127]
  - [1.448, 3.160]
  - [1.699, 3.148]
  - [1.945, 3.102]
  - [2.163, 2.979]
  - [2.326, 2.789]
  - [2.413, 2.555]
  - [2.422, 2.305]
  - [2.364, 2.061]
  - [2.310, 1.816]
  - [2.328, 1.566]
  - [2.369, 1.318]
  - [2.350, 1.069]
  - [2.255, 0.837]
  - [2.087, 0.652]
  - [1.866, 0.536]
