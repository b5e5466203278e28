# flight_state_estimator: the paper's inertial-platform mode (fse simulate --scenario platform).
# A local-level inertial platform: /imu linear_acceleration is the specific force in platform axes, the
# platform's rates are not measured (angular_velocity ignored); its drift rates are estimated as the
# paper's gamma_p, gamma_q, gamma_r (platform_drift_x/y/z) and the attitude states are the platform's
# angles, the velocities in platform axes. Radar x, y, z (0.6 m) on /pose; no attitude measured.
# A level platform cannot tell a horizontal accelerometer bias from its own tilt (both read g x angle):
# the x, y accelerometer biases are held at 0 (give a prior instead if they are known).
#
# One file for both front ends:
#   ros2 run flight_state_estimator estimator --ros-args --params-file config/platform.yaml \
#       -p input_bag:=IN -p output_bag:=OUT
#   fse estimate IN -o OUT -c platform
# Units: m, s, rad, m/s; body base_link FLU, world map ENU; attitude = ROS roll, pitch, yaw.
# Write floats with a decimal point where a list mixes values (ROS refuses [0, 0.5]; [0, 0, 0] is fine).
# With a node namespace, use '/**:' instead of 'estimator:' (a plain node name no longer matches).
estimator:
  ros__parameters:
    input_bag: ''             # Recorded bag to estimate from (rosbag2 folder, .mcap, .db3, or ROS 1 .bag).
                              # Required in bag mode. Default ''.
    output_bag: ''            # Output bag to write (all output topics + /tf); '' = none. Default ''.
    output_storage: mcap      # Storage of the output bag (an output_bag ending in .mcap or .db3 is written as
                              # that one file, of that storage). Default mcap.
    output_compression: zstd  # Chunk compression of an mcap output bag: zstd (about 2x smaller; every rosbag2
                              # reader opens it) or none; sqlite3 bags are not compressed. Default zstd.
    overwrite: false          # Replace an existing output bag or report (otherwise it is an error). Default
                              # false.
    report: ''                # Flight-test report written after the estimate: a .html file (figures embedded;
                              # also as PNGs beside it, report.html: report_files/) or a .pdf; '' = none.
                              # Default ''.
    keep_alive: false         # Node only: after publishing the results of a bag keep spinning (latched
                              # topics) until shutdown; false = exit after `linger`. Default false.
    linger: 1.0               # Node only: time to keep serving the published batch before exiting when
                              # keep_alive is false. Unit s; default 1.0.
    # use_sim_time: false     # Node only, the standard ROS parameter (declared by rclpy): take time from
                              # /clock; the live estimate period follows it. Default false.

    live:                     # Live mode (no input_bag): subscribe, buffer a window of the latest data,
                              # estimate, publish.
      window: 30.0         # Live mode: length of the estimated window, the latest IMU stamps (without
                           # input_bag). Unit s; default 30.0.
      period: 5.0          # Live mode: estimate every period on the node clock (/clock with use_sim_time); 0
                           # = only on request (service ~/estimate) and at shutdown. Unit s; default 5.0.
      min_window: 5.0      # Live mode: periodic estimates wait until the buffer spans this much IMU data (on
                           # request: any 10 samples). Unit s; default 5.0.
      max_rate: 2000.0     # Live mode: highest input rate the ring buffers hold a full window of: each topic
                           # keeps at most window x max_rate samples (bounded memory); faster input shortens
                           # the window (counted as overruns). Unit Hz; default 2000.0.
      queue_depth: 10000   # Live mode: history depth of each input subscription: holds what arrives while the
                           # node publishes an estimate or the machine is busy. Unit messages; default 10000.
      jump_threshold: 1.0  # Live mode: a stamp this far behind the newest of its topic (or an IMU stamp this
                           # far ahead) is a jump in time: the buffers restart from it. Unit s; default 1.0.
      qos:                 # QoS of the input subscriptions.
        imu: sensor_data    # Live mode: QoS of the IMU subscription: sensor_data (best effort, as sensor
                            # drivers publish; also receives from reliable publishers) or reliable. Default
                            # sensor_data.
        pose: reliable      # Live mode: QoS of the pose subscription: sensor_data (best effort, as sensor
                            # drivers publish; also receives from reliable publishers) or reliable. Default
                            # reliable.
        air_data: reliable  # Live mode: QoS of the air-data subscription: sensor_data (best effort, as sensor
                            # drivers publish; also receives from reliable publishers) or reliable. Default
                            # reliable.

    topics:                   # Topic names, in and out.
      imu: /imu                             # Input sensor_msgs/msg/Imu: body rates and specific force, body
                                            # FLU. Default /imu.
      pose: /pose                           # Input geometry_msgs/msg/PoseStamped, frame map: position ENU
                                            # and/or attitude. Default /pose.
      air_data: /air_data                   # Input geometry_msgs/msg/Vector3Stamped: air-relative velocity,
                                            # FLU. Default /air_data.
      odometry: /fse/odometry               # Output nav_msgs/msg/Odometry: smoothed states at IMU times.
                                            # Default /fse/odometry.
      wind: /fse/wind                       # Output geometry_msgs/msg/Vector3Stamped: air-mass velocity over
                                            # ground, ENU, at air-data times. Default /fse/wind.
      bias_accel: /fse/bias/accel           # Output Vector3Stamped: accelerometer bias, body FLU. Default
                                            # /fse/bias/accel.
      bias_gyro: /fse/bias/gyro             # Output Vector3Stamped: rate-gyro bias, body FLU. Default
                                            # /fse/bias/gyro.
      bias_attitude: /fse/bias/attitude     # Output Vector3Stamped: attitude bias (roll, pitch, yaw;
                                            # misalignment model: FLU rotation vector). Default
                                            # /fse/bias/attitude.
      parameters: /fse/parameters           # Output diagnostic_msgs/msg/DiagnosticArray: every parameter with
                                            # value and standard error. Default /fse/parameters.
      tf: /tf                               # Output tf2_msgs/msg/TFMessage (tf.parent -> tf.child) in the
                                            # output bag. Default /tf.
      wind_covariance: /fse/wind_with_covariance  # Output geometry_msgs/msg/TwistWithCovarianceStamped: the
                                                  # wind (twist.linear, ENU, frame map) with its covariance,
                                                  # at air-data times. Default /fse/wind_with_covariance.
      bias_imu: /fse/bias/imu               # Output sensor_msgs/msg/Imu, once per estimate: accelerometer,
                                            # rate-gyro and attitude biases with their covariances, body FLU.
                                            # Default /fse/bias/imu.
      fix: /fse/fix                         # Output sensor_msgs/msg/NavSatFix: the smoothed trajectory in
                                            # WGS-84 with its covariance (only when the map has a geodetic
                                            # origin). Default /fse/fix.
      path: /fse/path                       # Output nav_msgs/msg/Path, once per estimate: the whole smoothed
                                            # trajectory (frame map). Default /fse/path.

    frames:                   # Frame ids.
      map: map              # World frame id (local ENU) of poses, odometry and wind. Default map.
      base_link: base_link  # Body frame id (FLU) of IMU, air data and the odometry child. Default base_link.

    tf:                       # The /tf transforms of the smoothed trajectory.
      parent: ''  # Parent frame of the smoothed trajectory's /tf transforms; '' = frames.map. Default ''.
      child: ''   # Child frame of the /tf transforms; '' = automatic: frames.base_link when the input bag has
                  # no /tf or /tf_static, else frames.base_link + _smoothed (always so in live mode), so they
                  # never collide with a recorded tree. The odometry child stays frames.base_link. Default ''.

    window:                   # The estimated part of the record.
      start: 0.0  # Start of the estimated window, from the first IMU sample. Unit s; default 0.0.
      end: 0.0    # End of the estimated window, from the first IMU sample; 0 = to the end of the record. Unit
                  # s; default 0.0.

    imu:                      # The IMU: what is estimated, its noise, the checks of its samples.
      estimate_accel_bias: [false, false, true]  # Estimate the accelerometer bias x, y, z (body FLU); false =
                                                 # hold it at 0 (or at initial_guess). Default [true, true,
                                                 # true]. Here: x, y are one unknown with the platform tilt:
                                                 # held at 0.
      estimate_gyro_bias: [true, true, true]  # Estimate the rate-gyro bias x, y, z (body FLU). Default [true,
                                              # true, true]. Here: platform mode: the drift rates
                                              # platform_drift_x/y/z.
      estimate_accel_scale: [false, false, false]  # Estimate the accelerometer scale factor x, y, z (body
                                                   # FLU; measured = (1 + accel_scale) true + bias). Default
                                                   # [false, false, false].
      estimate_gyro_scale: [false, false, false]  # Estimate the rate-gyro scale factor x, y, z (body FLU;
                                                  # measured = (1 + gyro_scale) true + bias). Default [false,
                                                  # false, false].
      estimate_accel_misalignment: []       # Estimate accelerometer cross-coupling (axis misalignment): 3
                                            # flags for yx, zx, zy (non-orthogonality) or 6 for xy, xz, yx,
                                            # yz, zx, zy; ij = the fraction of true body axis j that measured
                                            # axis i reads (FLU); [] = none. Default [].
      estimate_gyro_misalignment: []        # Estimate rate-gyro cross-coupling: 3 flags (yx, zx, zy) or 6
                                            # (xy, xz, yx, yz, zx, zy), as for the accelerometer; [] = none.
                                            # Default [].
      mode: platform                        # strapdown (body rate gyros drive the attitude) or platform (the
                                            # paper's inertial platform: /imu accelerations in platform axes,
                                            # rates not measured; the gyro-bias flags then estimate the
                                            # platform drift rates platform_drift_x/y/z). Default strapdown.
      rotation: [0.0, 0.0, 0.0]             # Orientation of the IMU frame in frames.base_link, ROS roll,
                                            # pitch, yaw (as tf2 setRPY), for a bag without a TF tree: body
                                            # rates and specific force are rotated by it into base_link. A
                                            # /tf_static transform of the Imu's frame_id comes first. Unit
                                            # rad; default [0.0, 0.0, 0.0].
      accel_noise_density: 0.002            # Accelerometer white noise (velocity random walk): weights the
                                            # continuity defects and gives honest error bars; 0 = estimated
                                            # from the data (the samples' second differences, then the
                                            # continuity defects of the fit; in the summary's imu_noise). Unit
                                            # m/s^2/sqrt(Hz); default 0.0.
      gyro_noise_density: 0.0               # Rate-gyro white noise (angle random walk); 0 = estimated from
                                            # the data, as imu.accel_noise_density. Unit rad/s/sqrt(Hz);
                                            # default 0.0. Here: no rates measured, none.
      accel_range: 0.0                      # Accelerometer measuring range (full scale, per axis): a sample
                                            # at or beyond it is saturated and dropped, its interval left to
                                            # imu.gap_policy; 0 = the full scale of common MEMS IMUs, 16 g
                                            # (156.9 m/s^2): a sample beyond it is implausible and dropped.
                                            # Unit m/s^2; default 0.0.
      gyro_range: 0.0                       # Rate-gyro measuring range (full scale, per axis), as
                                            # imu.accel_range; 0 = 2000 deg/s (34.9 rad/s), the full scale of
                                            # common MEMS gyros. Unit rad/s; default 0.0.
      max_rotation_step: 0.05               # Most the body may turn between two IMU samples (99th percentile
                                            # of |rate| x interval over the flight): beyond it the IMU is too
                                            # slow for the dynamics (the strapdown integration cannot follow
                                            # the body) and the flight is refused, naming the rate it needs;
                                            # beyond 0.015 rad a warning (the integration error may reach the
                                            # error bars); 0 = not checked. Unit rad; default 0.05.
      gap_factor: 5.0                       # An IMU interval longer than this many times the local sample
                                            # interval (median of the neighbouring intervals) is a gap; a
                                            # change of rate is not. Default 5.0.
      gap_policy: bridge                    # IMU gaps: bridge (interpolate across gaps up to imu.max_bridge,
                                            # with a warning naming each), error (stop, naming the gap), split
                                            # (estimate the longest gap-free part, with a warning) or segment
                                            # (estimate every part: each gap starts a new, unlinked segment
                                            # sharing the biases; for long flights with dropouts). Gaps
                                            # outside segments.windows do not count. Default bridge.
      max_bridge: 0.5                       # Longest IMU gap the bridge policy interpolates across; a longer
                                            # one is an error naming it. Unit s; default 0.5.
      accel_bias_random_walk: 0.0           # Accelerometer bias drift (datasheet bias random walk): links the
                                            # segments' biases when they walk (segments.bias_model); 0 =
                                            # unknown (auto keeps the biases shared). Unit m/s^2/sqrt(s);
                                            # default 0.0.
      gyro_bias_random_walk: 0.0            # Rate-gyro bias drift (rate random walk), as
                                            # imu.accel_bias_random_walk. Unit rad/s/sqrt(s); default 0.0.

    input:                    # Repairs of recorded data (docs/bad-input.md).
      max_bad_fraction: 0.01   # Most samples of a topic that may be repaired (non-finite ones dropped,
                               # backwards stamps sorted, repeated stamps dropped) before the topic is
                               # refused; 0 = refuse any. Default 0.01.
      clock_jump: 1.0          # A header stamp this far behind its predecessor is a clock jump, not a
                               # reordered message: an error, or with imu.gap_policy split the longest part.
                               # Unit s; default 1.0.
      outlier_distance: 100.0  # A position (/pose, position sources) farther than this and 10 robust scales
                               # from the median of the 5 samples on either side is off the track (a wild
                               # point, a GNSS jump): dropped and counted; 0 = not checked. Unit m; default
                               # 100.0.
      stamp_offset_limit: 1.0  # Warn when the header stamps of a topic differ from its record (log) times by
                               # more than this (median). Unit s; default 1.0.
      use_record_times: false  # Use the record (log) times of the bag instead of the header stamps (for
                               # sensors stamped on another clock). Default false.

    pose:                     # The /pose source.
      position_sigma: [0.6, 0.6, 0.6]       # Position noise of /pose, ENU x, y, z; 0 = component not
                                            # measured. Unit m; default [0.0, 0.0, 0.0].
      estimate_position_bias: [false, false, false]  # Estimate a constant position bias x, y, z (ENU) of
                                                     # /pose (measured components only). Default [false,
                                                     # false, false].
      attitude_sigma: [0.0, 0.0, 0.0]       # Attitude noise of /pose, ROS roll, pitch, yaw; 0 = not measured
                                            # (its part of the quaternion is ignored). Unit rad; default [0.0,
                                            # 0.0, 0.0]. Here: no attitude measured.
      attitude_model: euler                 # Attitude bias model: euler (vertical gyro, offsets on roll,
                                            # pitch, yaw) or misalignment (AHRS, small constant sensor
                                            # rotation). Default euler.
      estimate_attitude_bias: [false, false, false]  # Estimate the attitude bias roll, pitch, yaw
                                                     # (misalignment: x, y, z) of /pose (measured components
                                                     # only). Default [true, true, true]. Here: nothing
                                                     # measured.
      zero_weight_windows: []               # Time windows where /pose is ignored: flat list start, end,
                                            # start, end, ... from the first IMU sample; [] = none. Unit s;
                                            # default [].
      robust_position: true                 # The /pose positions take part in the robust weighting
                                            # (solver.robust); false = always their configured weight. Default
                                            # true.
      robust_attitude: true                 # The /pose attitudes take part in the robust weighting
                                            # (solver.robust). Default true.
      estimate_delay: false                 # Estimate a constant time shift of /pose, parameter pose_delay
                                            # (s, stamp minus true time: > 0 = the source lags; radar / GNSS
                                            # latency). Samples within 0.5 s of the window ends then get no
                                            # weight. Default false.

    air_data:                 # The /air_data source.
      encoding: velocity                    # What the /air_data Vector3 holds: velocity (body FLU velocity
                                            # relative to the air, m/s), airspeed_angles (x = true airspeed
                                            # m/s, y = angle of attack alpha = atan2(w, u) rad, z = sideslip
                                            # beta = asin(v / V) rad, u v w body FRD: alpha > 0 nose above the
                                            # airflow, beta > 0 airflow from the right) or airspeed (x = true
                                            # airspeed m/s; y, z ignored). Default velocity.
      sigma: [0.0, 0.0, 0.0]                # Air-data noise per component of the encoding (velocity: FLU x,
                                            # y, z m/s; airspeed_angles: m/s, rad, rad; airspeed: m/s, -, -);
                                            # 0 = not fitted (the air data still give the wind output). Unit
                                            # m/s, rad; default [0.0, 0.0, 0.0].
      estimate_bias: [false, false, false]  # Estimate a constant air-data bias per component (velocity:
                                            # air_data_bias_x/y/z, body FLU; airspeed_angles:
                                            # air_data_airspeed_bias and the vane offsets air_data_alpha_bias,
                                            # air_data_beta_bias; fitted components only). Default [false,
                                            # false, false].
      estimate_scale: [false, false, false]  # Estimate a scale factor per component, measured = (1 + scale)
                                             # true + bias (velocity: air_data_scale_x/y/z; airspeed_angles:
                                             # air_data_airspeed_scale and the upwash / sidewash factors
                                             # air_data_alpha_scale, air_data_beta_scale; fitted components
                                             # only). Default [false, false, false].
      estimate_wind: [false, false, false]  # Estimate a constant wind wind_x/y/z (m/s, ENU air-mass velocity;
                                            # air-relative velocity = R^T (v - wind)); needs fitted air data.
                                            # Default [false, false, false].
      max_speed: 1000.0                     # Fastest plausible air-data speed (Mach 3 at altitude): a sample
                                            # faster (or with an angle of attack beyond +-pi, a sideslip
                                            # beyond +-pi/2 rad) is implausible, dropped and counted. Unit
                                            # m/s; default 1000.0.
      zero_weight_windows: []               # Time windows where the air data are not fitted (e.g. inside a
                                            # wake vortex): flat start, end pairs from the first IMU sample.
                                            # Unit s; default [].
      robust: true                          # The air data take part in the robust weighting (solver.robust).
                                            # Default true.
      estimate_delay: false                 # Estimate a constant time shift of the air data, parameter
                                            # air_data_delay (s, > 0 = lags: pneumatic lag, vane ahead of the
                                            # aerodynamic centre; fitted air data only). Default false.

    sources:                  # Additional measurement sources, each configured under sources.<name>.
      names: []       # Additional measurement sources (radars, GNSS, altimeters, trackers, AHRS), each
                      # configured under sources.<name>.* (keys below); [] = none. Default [].
      map_origin: []  # WGS-84 point of the map frame origin [latitude, longitude, ellipsoidal height] for
                      # navsatfix sources and geodetic radar sites; [] = the first fix of the first navsatfix
                      # source. Unit deg, deg, m; default [].

    parameters:               # Which parameters are estimated.
      fixed: []  # Parameters held at their initial guess instead of estimated, e.g. [x0, y0, z0] when no
                 # position is measured. Default [].

    # initial_guess:          # Initial guess of one parameter, replacing the one derived from the data (also
                              # the value of a fixed parameter). Commented out while empty: ROS cannot parse
                              # an empty map.
      # yaw0: 0.5  # yaw0 in rad.

    # prior:                  # Prior information on one parameter: [value, sigma] (the paper's gamma_0 and Q
                              # = 1/sigma^2). Commented out while empty: ROS cannot parse an empty map.
      # gyro_bias_z: [0.0, 0.01]  # gyro_bias_z in rad/s.

    solver:                   # The Gauss-Newton (quasi-linearization) solver.
      max_iterations: 30          # Most quasi-linearization (Gauss-Newton) iterations. Default 30.
      cost_tolerance: 1.0e-9      # Converged when an iteration lowers the cost by less than this fraction of
                                  # it, or when no step is predicted to lower it by more; either this or
                                  # solver.step_tolerance suffices. Default 1.0e-9.
      step_tolerance: 1.0e-6      # Converged when every parameter step is below this many of its standard
                                  # errors; either this or solver.cost_tolerance suffices. Unit std errors;
                                  # default 1.0e-6.
      initial_damping: 0.001      # Initial Levenberg-Marquardt damping, relative to the diagonal of the
                                  # information matrix; 0 = plain Gauss-Newton. Default 0.001.
      condition_limit: 1.0e+12    # Information-matrix condition number above which the estimate is refused
                                  # and the unidentifiable parameters are named. Default 1.0e+12.
      uncertainty: process_noise  # Standard errors reported: process_noise (honest, accounts for integrated
                                  # IMU noise), cramer_rao (the paper's bound), coloured (the bound corrected
                                  # for residual autocorrelation, Morelli & Klein) or process_noise_coloured
                                  # (both corrections). Default process_noise.
      robust: none                # Robust weighting (iteratively reweighted least squares) that down-weights
                                  # outliers and disturbed samples: none, huber or tukey (biweight; rejects
                                  # beyond c). Default none.
      robust_tuning: 0.0          # Tuning constant c of the robust function, in units of the robust scale; 0
                                  # = 1.345 (huber) or 4.685 (tukey). Unit robust scales; default 0.0.
      robust_window: 0.0          # Robust weighting also of sustained deviations: a sample is judged by the
                                  # larger of its own residual and the mean residual over this window around
                                  # it (each against its robust scale); 0 = per sample only. Unit s; default
                                  # 0.0.
      robust_scale: mad           # Scale of the robust weighting per source component: mad (median absolute
                                  # deviation of the residuals) or sigma (the sigma in use). Default mad.
      noise: config               # Noise levels: config (the sigmas given) or estimated (maximum likelihood:
                                  # each fitted sigma set to the rms residual, iterated with the fit). Default
                                  # config.
      weight_tolerance: 0.001     # With robust weighting or estimated noise: converged when no robust factor
                                  # and no noise variance (relative) changes more than this. Default 0.001.
      holdout_check: auto         # Fit-quality gate: also refit without the position fixes of 5 windows and
                                  # judge the predictions there against the error bars (core.holdout); an
                                  # estimate whose error bars do not hold between fixes is poor_fit. It costs
                                  # one more fit: auto = on for records up to 30 min (on an hour of 100-Hz
                                  # data it adds about 60 % to the run), on, off. Default auto.

    segments:                 # Multiple shooting for long records (core/segments).
      length: 0.0         # Multiple shooting: length of each segment (own initial conditions, continuity
                          # defects weighted by the IMU noise); 0 = automatic: one segment (the paper's
                          # method) up to segments.auto_single s of data, else segments.auto_length s, then
                          # halved (from the coarser solution) while the residuals show that the trajectory
                          # cannot follow the IMU drift, down to segments.min_length. Unit s; default 0.0.
      min_length: 2.5     # Automatic segmenting: the shortest segments tried. Unit s; default 2.5.
      auto_single: 90.0   # Automatic segmenting: records (or manoeuvres) up to this long are one segment.
                          # Unit s; default 90.0.
      auto_length: 20.0   # Automatic segmenting: segment length for longer records. Unit s; default 20.0.
      bias_model: shared  # IMU biases across segments: shared (constant), random_walk (each segment its own,
                          # linked by imu.*_bias_random_walk) or auto (random_walk for long records, from 10
                          # linked segments on, where both bias random walks are given; else shared). Default
                          # auto.
      windows: []         # Manoeuvres estimated jointly (shared biases, own initial conditions): flat start,
                          # end pairs from the first IMU sample; [] = the whole record. Unit s; default [].

    gravity: 9.80665          # Gravity magnitude. Unit m/s^2; default 9.80665.
