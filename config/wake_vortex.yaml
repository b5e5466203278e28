# flight_state_estimator: the paper's wake-vortex probe (Learjet).
# No positions are measured; roll, pitch and yaw come from the attitude source and the air data
# (body-axis u, v, w) are fitted, except within or near the wake (zero weight from 9 s to 21 s) where
# the vortex swirl is the wanted output: vortex velocity = air data - estimated inertial velocity.
# Positions are not observable without a position source: x0, y0, z0 are fixed (relative positions).
# 15 parameters: 6 initial conditions (velocities, attitude), 3 + 3 IMU biases, roll, pitch and yaw
# biases. With no position, heading enters nothing but the yaw measurement, so the yaw bias and yaw0 are
# one unknown: the paper's remedy, prior information, settles it (prior.pose_yaw_bias below: the yaw
# gyro's offset is known to about 1 deg), and yaw0's standard error then carries that 1 deg honestly.
#
# One file for both front ends:
#   ros2 run flight_state_estimator estimator --ros-args --params-file config/wake_vortex.yaml \
#       -p input_bag:=IN -p output_bag:=OUT
#   fse estimate IN -o OUT -c wake_vortex
# Units: m, s, rad, m/s; body base_link FLU, world map ENU; attitude = ROS roll, pitch, yaw.
# Write floats with a decimal point where a list mixes values (ROS refuses [0, 0.5]; [0, 0, 0] is fine).
# With a node namespace, use '/**:' instead of 'estimator:' (a plain node name no longer matches).
estimator:
  ros__parameters:
    input_bag: ''          # recorded bag to estimate from (rosbag2 folder, .mcap, .db3, ROS 1 .bag); default ''
    output_bag: ''         # output bag, '' = none; default ''
    output_storage: mcap   # mcap | sqlite3 (OUT *.mcap / *.db3: one file of it); default mcap
    output_compression: zstd  # mcap chunks: zstd | none (sqlite3: never compressed); default zstd
    overwrite: false       # replace an existing output bag or report; default false
    report: ''             # flight-test report after the estimate: .html (+ PNGs in NAME_files/) or .pdf,
                           # '' = none; default ''
    keep_alive: false      # node only: keep spinning after publishing the results; default false
    linger: 1.0            # node only: s to keep serving the results before exiting; default 1.0
    # use_sim_time: false  # standard ROS parameter, declared by rclpy: true = time from /clock; default false
    live:                  # live mode (no input_bag): subscribe, buffer a window, estimate, publish
      window: 30.0         # s, the latest IMU stamps estimated each time; default 30.0
      period: 5.0          # s on the node clock (/clock with use_sim_time); 0 = on request only; default 5.0
      min_window: 5.0      # s of data before the periodic estimates start; default 5.0
      max_rate: 2000.0     # Hz: each topic's ring buffer holds window x max_rate samples; default 2000.0
      queue_depth: 10000   # messages, history depth of each input subscription; default 10000
      jump_threshold: 1.0  # s: a stamp jump this large restarts the buffers; default 1.0
      qos:                 # input subscriptions: sensor_data (best effort) | reliable
        imu: sensor_data   # default sensor_data
        pose: reliable     # default reliable
        air_data: reliable # default reliable

    topics:                # topic names (defaults shown)
      imu: /imu                        # in: sensor_msgs/Imu, body FLU rates rad/s, specific force m/s^2
      pose: /pose                      # in: geometry_msgs/PoseStamped, frame map (ENU)
      air_data: /air_data              # in: geometry_msgs/Vector3Stamped, air-relative velocity m/s, FLU
      odometry: /fse/odometry          # out: nav_msgs/Odometry, smoothed states at IMU times
      wind: /fse/wind                  # out: Vector3Stamped, wind m/s ENU at air-data times
      bias_accel: /fse/bias/accel      # out: Vector3Stamped, accelerometer bias m/s^2 FLU
      bias_gyro: /fse/bias/gyro        # out: Vector3Stamped, rate-gyro bias rad/s FLU
      bias_attitude: /fse/bias/attitude  # out: Vector3Stamped, attitude bias rad (roll, pitch, yaw)
      parameters: /fse/parameters      # out: diagnostic_msgs/DiagnosticArray, every parameter + std error
      tf: /tf                          # out (bag): tf2_msgs/TFMessage tf.parent -> tf.child
      wind_covariance: /fse/wind_with_covariance  # out: TwistWithCovarianceStamped, wind + covariance
      bias_imu: /fse/bias/imu          # out: sensor_msgs/Imu, the three biases + covariances
      fix: /fse/fix                    # out: sensor_msgs/NavSatFix, trajectory (geodetic map only)
      path: /fse/path                  # out: nav_msgs/Path, the whole trajectory, once
    frames:
      map: map             # world frame id (local ENU); default map
      base_link: base_link # body frame id (FLU); default base_link
    tf:                  # the /tf transforms of the smoothed trajectory
      parent: ''           # '' = frames.map; default ''
      child: ''            # '' = base_link, or base_link_smoothed beside a recorded tree; default ''

    window:
      start: 0.0           # s from the first IMU sample; default 0.0
      end: 0.0             # s from the first IMU sample, 0 = to the end of the record; default 0.0

    imu:
      estimate_accel_bias: [true, true, true]  # estimate accelerometer bias x, y, z (FLU); default all true
      estimate_gyro_bias: [true, true, true]   # estimate rate-gyro bias x, y, z (FLU); default all true
      accel_noise_density: 0.003   # m/s^2/sqrt(Hz), accelerometer white noise (honest error bars); 0 = estimated from the data; default 0.0
      gyro_noise_density: 0.0005   # rad/s/sqrt(Hz), rate-gyro white noise; 0 = estimated from the data; default 0.0
      rotation: [0.0, 0.0, 0.0]  # rad roll, pitch, yaw of the IMU frame in base_link (no TF tree); default 0
      accel_range: 0.0             # m/s^2 full scale: samples at or beyond it are saturated, dropped; 0 = 16 g (beyond: implausible); default 0.0
      gyro_range: 0.0              # rad/s full scale, as accel_range; 0 = 2000 deg/s; default 0.0
      max_rotation_step: 0.05      # rad the body may turn between IMU samples (p99), else too slow (a warning beyond 0.015); 0 = off; default 0.05
      gap_factor: 5.0              # an interval this many times the local one is a gap; default 5.0
      gap_policy: bridge           # bridge (interpolate, up to max_bridge) | error | split (longest part) | segment (a new segment per gap); default bridge
      max_bridge: 0.5              # s, longest gap bridged; longer is an error; default 0.5
      estimate_accel_scale: [false, false, false]  # accelerometer scale factors x, y, z (FLU):
                                                   # measured = (1 + scale) true + bias; default all false
      estimate_gyro_scale: [false, false, false]   # rate-gyro scale factors x, y, z; default all false
      estimate_accel_misalignment: []  # accel cross-coupling: 3 flags (yx, zx, zy) or 6 (xy, xz, yx, yz,
                                       # zx, zy); ij = share of true axis j read by axis i; default []
      estimate_gyro_misalignment: []   # rate-gyro cross-coupling, as above; default []
      mode: strapdown      # strapdown (rate gyros drive the attitude) | platform (paper's inertial platform:
                           # accelerations in platform axes, rates not measured; gyro-bias flags estimate
                           # the drift rates platform_drift_x/y/z); default strapdown
      accel_bias_random_walk: 0.0  # m/s^2/sqrt(s), bias drift linking segments (random_walk); default 0.0
      gyro_bias_random_walk: 0.0   # rad/s/sqrt(s), rate-gyro bias drift (random_walk); default 0.0

    pose:
      position_sigma: [0.0, 0.0, 0.0]      # m, ENU x, y, z; 0 = not measured (no positions here);
                                     # default [0, 0, 0]
      estimate_position_bias: [false, false, false]  # constant radar bias ENU x, y, z; default all false
      attitude_sigma: [0.0035, 0.0035, 0.0035]  # rad, roll, pitch, yaw (0.2 deg each); 0 = not measured;
                                             # default [0, 0, 0]
      attitude_model: euler                # euler (vertical gyro offsets) | misalignment (AHRS); default euler
      estimate_attitude_bias: [true, true, true]  # roll, pitch, yaw bias (measured components only); the
                                                  # yaw bias needs the prior below; default all true
      zero_weight_windows: []              # s from first IMU sample: [start, end, start, end, ...] where /pose
                                           # is ignored; [] = none; default []
      robust_position: true                # positions take part in solver.robust weighting; default true
      robust_attitude: true                # attitudes take part in solver.robust weighting; default true
      estimate_delay: false                # estimate pose_delay, s (stamp - true time; latency); default false

    air_data:
      sigma: [0.3, 0.3, 0.3]               # m/s, FLU x, y, z; 0 = not fitted (still gives the wind); default 0
      estimate_bias: [false, false, false] # constant air-data bias x, y, z (fitted components); default all false
      max_speed: 1000.0                    # m/s: faster air data (or |alpha| > pi, |beta| > pi/2) are implausible, dropped; default 1000.0
      zero_weight_windows: [9.0, 21.0]     # s, [start, end, ...] where air data are not fitted (within or
                                         # near the wake); default []
                                         # (without a hand-set window: [] with solver.robust: tukey,
                                         # robust_window: 1.0, robust_scale: sigma; docs/accuracy.md)
      robust: true                         # air data take part in solver.robust weighting; default true
      encoding: velocity                   # /air_data holds: velocity (FLU m/s) | airspeed_angles (x = TAS m/s,
                                           # y = alpha rad, z = beta rad) | airspeed (x = TAS); default velocity
      estimate_scale: [false, false, false]  # scale per component (airspeed, upwash, sidewash); default false
      estimate_wind: [false, false, false]   # constant wind ENU x, y, z (m/s), fitted air data; default false
      estimate_delay: false                # estimate air_data_delay, s (> 0 = lags); default false

    sources:               # additional sources (radars, GNSS, altimeters): see config/multi_source.yaml
      names: []            # source names, each configured under sources.<name>.*; default [] (none)
      map_origin: []       # WGS-84 [lat deg, lon deg, height m] of the map origin; [] = first GNSS fix; default []

    parameters:
      fixed: [x0, y0, z0]  # parameter names held at their initial guess (positions: not observable); default []
    # initial_guess:       # <name>: value, replaces the guess derived from the data (unit of the parameter)
    #   yaw0: 0.5          #   e.g. rad; names: fse config --keys, docs/configuration.md "Parameter names"
    prior:                 # <name>: [value, sigma], prior information (paper's gamma_0, Q = 1/sigma^2)
      pose_yaw_bias: [0.0, 0.0175]   # rad: the yaw gyro's offset is within about 1 deg

    solver:
      max_iterations: 30         # most Gauss-Newton iterations; default 30
      cost_tolerance: 1.0e-9     # converged when the relative cost decrease is below this (or step_tolerance); default 1e-9
      step_tolerance: 1.0e-6     # or: every step is below this many standard errors; default 1e-6
      initial_damping: 1.0e-3    # Levenberg-Marquardt damping relative to diag(information); default 1e-3
      condition_limit: 1.0e+12   # refuse above this information-matrix condition number; default 1e12
      uncertainty: process_noise # standard errors: process_noise (honest) | cramer_rao (paper's bound) |
                                 # coloured (bound corrected for residual autocorrelation) |
                                 # process_noise_coloured; default process_noise
      robust: none               # robust weighting of outliers / disturbed samples: none | huber | tukey;
                                 # default none
      robust_tuning: 0.0         # c in robust scales, 0 = 1.345 (huber) / 4.685 (tukey); default 0.0
      robust_window: 0.0         # s: also judge the mean residual over this window (sustained
                                 # disturbances); 0 = per sample only; default 0.0
      robust_scale: mad          # robust scale per component: mad (of the residuals) | sigma (in use);
                                 # default mad
      noise: config              # sigmas: config (as given) | estimated (maximum likelihood); default config
      weight_tolerance: 1.0e-3   # robust / estimated weights converged below this change; default 1e-3

    input:                 # repairs of recorded data (docs/bad-input.md)
      max_bad_fraction: 0.01   # most samples of a topic dropped / re-sorted before refusing it; default 0.01
      clock_jump: 1.0          # s, a stamp this far back is a clock jump, not a reordering; default 1.0
      outlier_distance: 100.0  # m: a position this far (and 10 robust scales) off the track is dropped; 0 = off; default 100.0
      stamp_offset_limit: 1.0  # s, warn when header stamps are this far from record times; default 1.0
      use_record_times: false  # use the bag's record times instead of header stamps; default false
    segments:              # multiple shooting for long records (core/segments.py)
      length: 0.0          # s per segment; 0 = automatic (one segment up to auto_single s); default 0.0
      auto_single: 90.0    # s: records up to this long are one segment (the paper's method); default 90.0
      auto_length: 20.0    # s per segment for longer records; default 20.0
      min_length: 2.5      # s: the shortest segments tried while the fit cannot follow the IMU drift; default 2.5
      bias_model: shared   # IMU biases: shared (constant) | random_walk (linked per segment) | auto; default auto
      windows: []          # manoeuvres estimated jointly, [start, end, ...] s; [] = whole record; default []

    gravity: 9.80665       # m/s^2; default 9.80665
