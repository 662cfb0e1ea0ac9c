# DeepNNCar runtime configuration: the simulated car.
# Every key is validated on load (types, ranges; unknown keys are rejected). Any key can be overridden on the command
# line with --set KEY=VALUE, e.g. --set run.seed=3; named flags (--speed, --strategy, ...) override both.
# Values on the wire and here are duty-cycle percent, as in the paper (steering 10-20 %, throttle 15.58-15.70 %).
# "paper" below = Ramakrishna et al., Dynamic-Weighted Simplex Strategy for LE-CPS; sections named in quotes.
# Every value here is the config models' default (their Field descriptions are the reference): this file documents
# them, tests/test_config.py checks that it sets nothing else. Change a default in the model, then here.

hal: sim                       # sim: the simulated car (world process + stand-ins); car: the real DeepNNCar

run:
  mode: autonomous             # paper 'Operating Modes': autonomous driving
  strategy: cv                 # cv | lec | simplex | fw (theta_F, 'Fixed-Weighted Simplex Strategy') | dw (theta_D)
  track: track1                # configs/tracks/<name>.yaml, or a path
  speed_mps: 0.30              # nu, set speed chosen by the human supervisor, m/s (paper 'Vehicle Control')
  duration_s: 60               # stop after this long (or give --laps, --cycles)
  seed: 0

actuation:
  steering_duty_range: [10.0, 20.0]   # theta duty %, full left .. full right = -30 .. +30 deg (paper 'DeepNNCar')
  max_steering_deg: 30.0              # paper 'DeepNNCar': [-30 deg, 30 deg]
  neutral_steering_duty: 15.0         # original code: 15 %
  neutral_throttle_duty: 15.0         # original code: 15 % (ESC neutral)
  throttle_max_duty: 15.70            # paper 'DeepNNCar': 15.70 % = 1 m/s
  # nu duty % -> m/s. Paper 'DeepNNCar': 15.58-15.70 % <-> 0-1 m/s; paper 'The Learning Approach':
  # [15.58, 15.62] % <-> [0, 0.65] m/s. A piecewise-linear curve through both statements:
  throttle_curve: [[15.58, 0.0], [15.62, 0.65], [15.70, 1.0]]
  pwm_frequency_hz: 100               # paper 'DeepNNCar': 10 ms period
  watchdog_s: 0.20                    # neutral when no command arrives within this time: 200 ms, so a lost
                                      # command path is neutral within 250 ms of the fault (commands come every 33 ms)

lane_detection:                       # paper 'OpenCV Controller' / 'Lane Detection (LD) algorithm'
  frame_size: [200, 66]               # the frame is squashed to 200x66 (paper)
  blur_kernel: 3                      # paper: 3x3 Gaussian (the original code used 5x5)
  white_low: 215                      # paper: white mask [215, 255]
  white_high: 255
  canny_low: 50                       # original code: Canny(50, 125)
  canny_high: 125
  roi_rows: [30, 60]                  # original code: rows 30-60 of the 200x66 frame
  left_roi_cols: [0, 60]              # original code: left lane ROI
  right_roi_cols: [139, 199]          # original code: right lane ROI
  hough_rho: 3.0                      # original code: HoughLines(rho=3, theta=pi/180, threshold=23)
  hough_theta_deg: 1.0
  hough_threshold: 23
  steer_straight: 15.0                # theta_C with both lanes: 0 deg = 15 % (paper)
  steer_right: 20.0                   # theta_C with the left lane only: +30 deg = 20 % (paper)
  steer_left: 10.0                    # theta_C with the right lane only: -30 deg = 10 % (paper)

lockstep:
  frame_rate_hz: 30.0                 # camera 30 FPS (paper 'Sensors')
  # T_R charged as actuation delay in lockstep runs (paper 'Inference Times'). measured: each cycle's T_R is
  # replayed from the per-cycle log of the real car's RPi3 (docs/simulator.md "Latency"); constant: the means below.
  pipeline_time: measured
  pipeline_time_file: data/real-car/pipeline.csv   # measured on the real DeepNNCar (scope-lab-vu/deep-nn-car)
  pipeline_time_columns: {cv: SS, lec: CNN, simplex: AMSimplex, fw: AMSimplex, dw: RLSimplex}
  # the paper's RPi3 figures: CV ~80-84, LEC ~87, FW ~120-126, DW ~130 (logged means: 84, 87, 126, 130)
  pipeline_time_ms: {cv: 84.0, lec: 87.0, simplex: 126.0, fw: 126.0, dw: 130.0}
  hold_pipeline_time: false           # deepnncar up --hal sim --hold-pipeline-time: act at the Pi's T_R in real time

opto:                                 # IR opto-coupler speed sensor (paper 'Sensors'; original code)
  wheel_diameter_m: 0.080             # 80 mm wheel: 0.251 m per pulse
  pulses_per_rev: 1
  debounce_us: 2000
  timeout_s: 1.0                      # speed reads 0 after 1 s without a pulse (original code)
  window: 1
  publish_rate_hz: 20.0

lec:
  model: models/lec.onnx              # speed-aware DAVE-II, theta_L (paper 'LEC Controller')
  backend: auto

rl:
  qtable: qtables/dw-track1.npz       # the learned Q-table exploited by the dw strategy (paper 'Exploitation')
  learning: false
  agent:
    alpha: 0.1                        # alpha, learning rate (paper 'Exploration'), decayed per update
    gamma: 0.4                        # gamma, discount factor (paper 'Exploration')
    w_lec_initial: 0.5                # W_L = W_C = 0.5 at the start of each exploration run (paper 'Exploration')

fw:                                   # paper 'Fixed-Weighted Simplex Strategy'
  tau_sw: 2.5                         # tau_SW, duty %: not given in the paper (see docs/strategies.md)
  w_lec: 0.8                          # theta_F = 0.8 theta_L + 0.2 theta_C (paper)
  delta_nu: 0.001                     # delta nu, duty % per cycle (paper eq. speed variation)

rm:                                   # resource manager (paper 'Resource Management'); docs/resource-manager.md
  enabled: false                      # off by default; needs fog devices and keys (deepnncar keys, deepnncar fog)
  monitor_period_s: 30.0              # resource monitoring period (paper: every 30 s)
  forecast_horizon_s: 30.0            # the forecaster predicts the temperature 30 s ahead (paper)
  safe_distance_m: 0.09               # d_S: nu_MAX = d_S / T_R (paper 'Vehicle Speed Adjustment': 0.09 m)
  fog_ping_period_s: 10.0             # latency ping to every fog device every 10 s (paper 'Fog Device Selection')
  offload:
    trigger_c: 70.0                   # offload when the forecast exceeds 70 °C (paper)

link:                                 # the desk client's link (paper 'Operating Modes'); docs/client.md
  enabled: false                      # also on in data-collection and livestream modes

# The simulated world, frozen by issue 11's calibration (docs/simulator.md "Calibration"): the parameters the
# reference data cannot pin down, at the values the committed fit (docs/fit/fit.json) evaluated. Every other world
# parameter keeps its default in deepnncar/sim/ (each with its measurement in docs/simulator.md);
# tests/test_fit_world.py checks that this config's whole `sim` section, and models/lec.onnx, are the ones
# docs/fit/fit.json ran on, so the world cannot drift under issue 12's comparison without a new fit.
sim:
  world:
    frame_age_model: capture_queue  # the authors' camera path per cycle (docs/simulator.md "Latency")
    capture_path: direct     # fitted (fifth pass): the pipeline's loop reads the camera itself, no thread/queue/buffer actor
    capture_buffers: 5       # fitted (fifth pass): OpenCV 3's copy-and-requeue of the 4 V4L2 buffers it asks for
    frame_age_s: 0.30        # used only with frame_age_model: constant (the third pass's fitted value)
  render:
    glare_gain: 1.0          # set by frame0's bright-pixel fraction (deepnncar camera-compare)
  vehicle:
    grip_mu: 0.45            # argued: rubber on a dusty tarp; never binds at the paper's speeds
    cornering_drag: 0.4      # read off speed.csv's per-revolution dips (measured on the real DeepNNCar)
    wrinkle_steer_deg: 0.0   # off: at 2 deg rms it changed nothing measurable
