"""The parameter schema: every config key with its type, default, unit, meaning and rule in words.

A configuration is a ROS 2 parameters file flattened to dotted keys (``pose.position_sigma``). ``SCHEMA``
lists every key; ``DYNAMIC`` the per-parameter groups ``initial_guess.<name>`` and ``prior.<name>``
(names from ``core.options.PARAMETER_NAMES``); ``SOURCE_FIELDS`` the keys ``sources.<name>.<field>`` of
one additional measurement source. It is the one source of every key's text: the node's parameter
descriptors, the docs key table (``fse config --keys``) and the comments of the shipped config files
(``params.render``) come from it. Units and frames are ROS ones: metres, seconds, radians, body FLU,
world ENU, attitude as ROS roll, pitch, yaw.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from ..core.options import GAP_POLICIES, PARAMETER_UNITS, SOURCE_KINDS, STANDARD_PRESSURE

__all__ = [
    'DYNAMIC',
    'SCHEMA',
    'SECTIONS',
    'SOURCE_FIELDS',
    'DynamicEntry',
    'Entry',
    'SourceField',
    'entry_by_key',
    'is_source_parameter',
]

ATTITUDE_MODELS = ('euler', 'misalignment')
STORAGES = ('mcap', 'sqlite3')
COMPRESSIONS = ('zstd', 'none')
UNCERTAINTIES = ('process_noise', 'cramer_rao', 'coloured', 'process_noise_coloured')
ROBUST_FUNCTIONS = ('none', 'huber', 'tukey')
ROBUST_SCALES = ('mad', 'sigma')
NOISE_MODES = ('config', 'estimated')
HOLDOUT_CHECKS = ('auto', 'on', 'off')
BIAS_MODELS = ('auto', 'shared', 'random_walk')
QOS_CHOICES = ('sensor_data', 'reliable')
IMU_MODES = ('strapdown', 'platform')
AIR_DATA_ENCODINGS = ('velocity', 'airspeed_angles', 'airspeed')


@dataclass(frozen=True)
class Entry:
    """One configuration key.

    kind: str | path | report | topic | frame | choice | bool | int | float | vec3 | flags3 | windows |
    names.
    minimum: lower bound of numbers (inclusive unless ``exclusive``). ``node_only`` keys are read by the
    ROS node only (the CLI accepts and ignores them, so one file serves both). ``ros_own`` keys are
    standard ROS parameters that rclpy declares itself (``use_sim_time``): validated here, never
    declared by the node.
    """

    key: str
    kind: str
    default: Any
    unit: str
    description: str
    minimum: float | None = None
    exclusive: bool = False
    choices: tuple[str, ...] = ()
    node_only: bool = False
    ros_own: bool = False

    def rule(self) -> str:
        """The validation rule in words, as used in error messages and ROS descriptors."""
        return _rule(self)


@dataclass(frozen=True)
class DynamicEntry:
    """A key group ``<prefix>.<parameter name>`` with one value per public parameter name."""

    prefix: str
    kind: str  # 'float' (a value) or 'prior' ([value, sigma > 0])
    unit: str  # 'parameter' = the unit of that parameter (PARAMETER_UNITS)
    description: str
    example: tuple[str, Any] = ('', None)  # (parameter name, value), shown where the group is empty

    def rule(self) -> str:
        """The validation rule in words."""
        return 'a number' if self.kind == 'float' else '[value, sigma] with sigma > 0'


def _topic(name: str, default: str, what: str) -> Entry:
    return Entry(f'topics.{name}', 'topic', default, '', what)


def _live(name: str, kind: str, default: Any, unit: str, what: str, **rule: Any) -> Entry:
    return Entry(f'live.{name}', kind, default, unit, f'Live mode: {what}', node_only=True, **rule)


def _qos(name: str, default: str, what: str) -> Entry:
    return _live(f'qos.{name}', 'choice', default, '', f'QoS of the {what} subscription: sensor_data (best '
                 'effort, as sensor drivers publish; also receives from reliable publishers) or reliable.',
                 choices=QOS_CHOICES)


SCHEMA: tuple[Entry, ...] = (
    Entry('input_bag', 'path', '', '', 'Recorded bag to estimate from (rosbag2 folder, .mcap, .db3, or '
          'ROS 1 .bag). Required in bag mode.'),
    Entry('output_bag', 'path', '', '', "Output bag to write (all output topics + /tf); '' = none."),
    Entry('output_storage', 'choice', 'mcap', '', 'Storage of the output bag (an output_bag ending in .mcap '
          'or .db3 is written as that one file, of that storage).', choices=STORAGES),
    Entry('output_compression', 'choice', 'zstd', '', 'Chunk compression of an mcap output bag: zstd (about '
          '2x smaller; every rosbag2 reader opens it) or none; sqlite3 bags are not compressed.',
          choices=COMPRESSIONS),
    Entry('overwrite', 'bool', False, '', 'Replace an existing output bag or report (otherwise it is an '
          'error).'),
    Entry('report', 'report', '', '', 'Flight-test report written after the estimate: a .html file (figures '
          'embedded; also as PNGs beside it, report.html: report_files/) or a .pdf; \'\' = none.'),
    Entry('keep_alive', 'bool', False, '', 'Node only: after publishing the results of a bag keep '
          'spinning (latched topics) until shutdown; false = exit after `linger`.', node_only=True),
    Entry('linger', 'float', 1.0, 's', 'Node only: time to keep serving the published batch before '
          'exiting when keep_alive is false.', minimum=0.0, node_only=True),
    Entry('use_sim_time', 'bool', False, '', 'Node only, the standard ROS parameter (declared by rclpy): '
          'take time from /clock; the live estimate period follows it.', node_only=True, ros_own=True),
    _live('window', 'float', 30.0, 's', 'length of the estimated window, the latest IMU stamps '
          '(without input_bag).', minimum=0.0, exclusive=True),
    _live('period', 'float', 5.0, 's', 'estimate every period on the node clock (/clock with '
          'use_sim_time); 0 = only on request (service ~/estimate) and at shutdown.', minimum=0.0),
    _live('min_window', 'float', 5.0, 's', 'periodic estimates wait until the buffer spans this much '
          'IMU data (on request: any 10 samples).', minimum=0.0),
    _live('max_rate', 'float', 2000.0, 'Hz', 'highest input rate the ring buffers hold a full window '
          'of: each topic keeps at most window x max_rate samples (bounded memory); faster input '
          'shortens the window (counted as overruns).', minimum=0.0, exclusive=True),
    _live('queue_depth', 'int', 10000, 'messages', 'history depth of each input subscription: holds '
          'what arrives while the node publishes an estimate or the machine is busy.', minimum=1),
    _live('jump_threshold', 'float', 1.0, 's', 'a stamp this far behind the newest of its topic (or an '
          'IMU stamp this far ahead) is a jump in time: the buffers restart from it.', minimum=0.0,
          exclusive=True),
    _qos('imu', 'sensor_data', 'IMU'),
    _qos('pose', 'reliable', 'pose'),
    _qos('air_data', 'reliable', 'air-data'),
    _topic('imu', '/imu', 'Input sensor_msgs/msg/Imu: body rates and specific force, body FLU.'),
    _topic('pose', '/pose', 'Input geometry_msgs/msg/PoseStamped, frame map: position ENU and/or attitude.'),
    _topic('air_data', '/air_data', 'Input geometry_msgs/msg/Vector3Stamped: air-relative velocity, FLU.'),
    _topic('odometry', '/fse/odometry', 'Output nav_msgs/msg/Odometry: smoothed states at IMU times.'),
    _topic('wind', '/fse/wind', 'Output geometry_msgs/msg/Vector3Stamped: air-mass velocity over ground, '
           'ENU, at air-data times.'),
    _topic('bias_accel', '/fse/bias/accel', 'Output Vector3Stamped: accelerometer bias, body FLU.'),
    _topic('bias_gyro', '/fse/bias/gyro', 'Output Vector3Stamped: rate-gyro bias, body FLU.'),
    _topic('bias_attitude', '/fse/bias/attitude', 'Output Vector3Stamped: attitude bias (roll, pitch, yaw; '
           'misalignment model: FLU rotation vector).'),
    _topic('parameters', '/fse/parameters', 'Output diagnostic_msgs/msg/DiagnosticArray: every parameter '
           'with value and standard error.'),
    _topic('tf', '/tf', 'Output tf2_msgs/msg/TFMessage (tf.parent -> tf.child) in the output bag.'),
    _topic('wind_covariance', '/fse/wind_with_covariance', 'Output '
           'geometry_msgs/msg/TwistWithCovarianceStamped: the wind (twist.linear, ENU, frame map) with its '
           'covariance, at air-data times.'),
    _topic('bias_imu', '/fse/bias/imu', 'Output sensor_msgs/msg/Imu, once per estimate: accelerometer, '
           'rate-gyro and attitude biases with their covariances, body FLU.'),
    _topic('fix', '/fse/fix', 'Output sensor_msgs/msg/NavSatFix: the smoothed trajectory in WGS-84 with its '
           'covariance (only when the map has a geodetic origin).'),
    _topic('path', '/fse/path', 'Output nav_msgs/msg/Path, once per estimate: the whole smoothed trajectory '
           '(frame map).'),
    Entry('frames.map', 'frame', 'map', '', 'World frame id (local ENU) of poses, odometry and wind.'),
    Entry('frames.base_link', 'frame', 'base_link', '', 'Body frame id (FLU) of IMU, air data and the '
          'odometry child.'),
    Entry('tf.parent', 'optional_frame', '', '', "Parent frame of the smoothed trajectory's /tf transforms; "
          "'' = frames.map."),
    Entry('tf.child', 'optional_frame', '', '', "Child frame of the /tf transforms; '' = automatic: "
          'frames.base_link when the input bag has no /tf or /tf_static, else frames.base_link + _smoothed '
          '(always so in live mode), so they never collide with a recorded tree. The odometry child stays '
          'frames.base_link.'),
    Entry('window.start', 'float', 0.0, 's', 'Start of the estimated window, from the first IMU sample.',
          minimum=0.0),
    Entry('window.end', 'float', 0.0, 's', 'End of the estimated window, from the first IMU sample; '
          '0 = to the end of the record.', minimum=0.0),
    Entry('imu.estimate_accel_bias', 'flags3', [True, True, True], '', 'Estimate the accelerometer '
          'bias x, y, z (body FLU); false = hold it at 0 (or at initial_guess).'),
    Entry('imu.estimate_gyro_bias', 'flags3', [True, True, True], '', 'Estimate the rate-gyro bias '
          'x, y, z (body FLU).'),
    Entry('imu.estimate_accel_scale', 'flags3', [False, False, False], '', 'Estimate the accelerometer '
          'scale factor x, y, z (body FLU; measured = (1 + accel_scale) true + bias).'),
    Entry('imu.estimate_gyro_scale', 'flags3', [False, False, False], '', 'Estimate the rate-gyro scale '
          'factor x, y, z (body FLU; measured = (1 + gyro_scale) true + bias).'),
    Entry('imu.estimate_accel_misalignment', 'misalignment', [], '', 'Estimate accelerometer cross-coupling '
          '(axis misalignment): 3 flags for yx, zx, zy (non-orthogonality) or 6 for xy, xz, yx, yz, zx, zy; '
          'ij = the fraction of true body axis j that measured axis i reads (FLU); [] = none.'),
    Entry('imu.estimate_gyro_misalignment', 'misalignment', [], '', 'Estimate rate-gyro cross-coupling: '
          '3 flags (yx, zx, zy) or 6 (xy, xz, yx, yz, zx, zy), as for the accelerometer; [] = none.'),
    Entry('imu.mode', 'choice', 'strapdown', '', 'strapdown (body rate gyros drive the attitude) or '
          'platform (the paper\'s inertial platform: /imu accelerations in platform axes, rates not '
          'measured; the gyro-bias flags then estimate the platform drift rates platform_drift_x/y/z).',
          choices=IMU_MODES),
    Entry('imu.rotation', 'vec3', [0.0, 0.0, 0.0], 'rad', 'Orientation of the IMU frame in frames.base_link, '
          'ROS roll, pitch, yaw (as tf2 setRPY), for a bag without a TF tree: body rates and specific force '
          'are rotated by it into base_link. A /tf_static transform of the Imu\'s frame_id comes first.'),
    Entry('imu.accel_noise_density', 'float', 0.0, 'm/s^2/sqrt(Hz)', 'Accelerometer white noise '
          '(velocity random walk): weights the continuity defects and gives honest error bars; 0 = '
          'estimated from the data (the samples\' second differences, then the continuity defects of the '
          'fit; in the summary\'s imu_noise).', minimum=0.0),
    Entry('imu.gyro_noise_density', 'float', 0.0, 'rad/s/sqrt(Hz)', 'Rate-gyro white noise (angle '
          'random walk); 0 = estimated from the data, as imu.accel_noise_density.', minimum=0.0),
    Entry('imu.accel_range', 'float', 0.0, 'm/s^2', 'Accelerometer measuring range (full scale, per '
          'axis): a sample at or beyond it is saturated and dropped, its interval left to imu.gap_policy; '
          '0 = the full scale of common MEMS IMUs, 16 g (156.9 m/s^2): a sample beyond it is implausible '
          'and dropped.', minimum=0.0),
    Entry('imu.gyro_range', 'float', 0.0, 'rad/s', 'Rate-gyro measuring range (full scale, per axis), as '
          'imu.accel_range; 0 = 2000 deg/s (34.9 rad/s), the full scale of common MEMS gyros.', minimum=0.0),
    Entry('imu.max_rotation_step', 'float', 0.05, 'rad', 'Most the body may turn between two IMU samples '
          '(99th percentile of |rate| x interval over the flight): beyond it the IMU is too slow for the '
          'dynamics (the strapdown integration cannot follow the body) and the flight is refused, naming '
          'the rate it needs; beyond 0.015 rad a warning (the integration error may reach the error bars); '
          '0 = not checked.', minimum=0.0),
    Entry('imu.gap_factor', 'float', 5.0, '', 'An IMU interval longer than this many times the local '
          'sample interval (median of the neighbouring intervals) is a gap; a change of rate is not.',
          minimum=1.0, exclusive=True),
    Entry('imu.gap_policy', 'choice', 'bridge', '', 'IMU gaps: bridge (interpolate across gaps up to '
          'imu.max_bridge, with a warning naming each), error (stop, naming the gap), split (estimate '
          'the longest gap-free part, with a warning) or segment (estimate every part: each gap starts '
          'a new, unlinked segment sharing the biases; for long flights with dropouts). Gaps outside '
          'segments.windows do not count.', choices=GAP_POLICIES),
    Entry('imu.max_bridge', 'float', 0.5, 's', 'Longest IMU gap the bridge policy interpolates across; a '
          'longer one is an error naming it.', minimum=0.0),
    Entry('input.max_bad_fraction', 'float', 0.01, '', 'Most samples of a topic that may be repaired '
          '(non-finite ones dropped, backwards stamps sorted, repeated stamps dropped) before the topic '
          'is refused; 0 = refuse any.', minimum=0.0),
    Entry('input.clock_jump', 'float', 1.0, 's', 'A header stamp this far behind its predecessor is a '
          'clock jump, not a reordered message: an error, or with imu.gap_policy split the longest part.',
          minimum=0.0, exclusive=True),
    Entry('input.outlier_distance', 'float', 100.0, 'm', 'A position (/pose, position sources) farther '
          'than this and 10 robust scales from the median of the 5 samples on either side is off the track '
          '(a wild point, a GNSS jump): dropped and counted; 0 = not checked.', minimum=0.0),
    Entry('input.stamp_offset_limit', 'float', 1.0, 's', 'Warn when the header stamps of a topic differ '
          'from its record (log) times by more than this (median).', minimum=0.0),
    Entry('input.use_record_times', 'bool', False, '', 'Use the record (log) times of the bag instead of '
          'the header stamps (for sensors stamped on another clock).'),
    Entry('imu.accel_bias_random_walk', 'float', 0.0, 'm/s^2/sqrt(s)', 'Accelerometer bias drift '
          '(datasheet bias random walk): links the segments\' biases when they walk (segments.bias_model); '
          '0 = unknown (auto keeps the biases shared).', minimum=0.0),
    Entry('imu.gyro_bias_random_walk', 'float', 0.0, 'rad/s/sqrt(s)', 'Rate-gyro bias drift (rate '
          'random walk), as imu.accel_bias_random_walk.', minimum=0.0),
    Entry('pose.position_sigma', 'vec3', [0.0, 0.0, 0.0], 'm', 'Position noise of /pose, ENU x, y, z; '
          '0 = component not measured.', minimum=0.0),
    Entry('pose.estimate_position_bias', 'flags3', [False, False, False], '', 'Estimate a constant '
          'position bias x, y, z (ENU) of /pose (measured components only).'),
    Entry('pose.attitude_sigma', 'vec3', [0.0, 0.0, 0.0], 'rad', 'Attitude noise of /pose, ROS roll, '
          'pitch, yaw; 0 = not measured (its part of the quaternion is ignored).', minimum=0.0),
    Entry('pose.attitude_model', 'choice', 'euler', '', 'Attitude bias model: euler (vertical gyro, '
          'offsets on roll, pitch, yaw) or misalignment (AHRS, small constant sensor rotation).',
          choices=ATTITUDE_MODELS),
    Entry('pose.estimate_attitude_bias', 'flags3', [True, True, True], '', 'Estimate the attitude bias '
          'roll, pitch, yaw (misalignment: x, y, z) of /pose (measured components only).'),
    Entry('pose.zero_weight_windows', 'windows', [], 's', 'Time windows where /pose is ignored: flat list '
          'start, end, start, end, ... from the first IMU sample; [] = none.', minimum=0.0),
    Entry('pose.robust_position', 'bool', True, '', 'The /pose positions take part in the robust '
          'weighting (solver.robust); false = always their configured weight.'),
    Entry('pose.robust_attitude', 'bool', True, '', 'The /pose attitudes take part in the robust '
          'weighting (solver.robust).'),
    Entry('pose.estimate_delay', 'bool', False, '', 'Estimate a constant time shift of /pose, parameter '
          'pose_delay (s, stamp minus true time: > 0 = the source lags; radar / GNSS latency). Samples '
          'within 0.5 s of the window ends then get no weight.'),
    Entry('air_data.encoding', 'choice', 'velocity', '', 'What the /air_data Vector3 holds: velocity (body '
          'FLU velocity relative to the air, m/s), airspeed_angles (x = true airspeed m/s, y = angle of '
          'attack alpha = atan2(w, u) rad, z = sideslip beta = asin(v / V) rad, u v w body FRD: alpha > 0 '
          'nose above the airflow, beta > 0 airflow from the right) or airspeed (x = true airspeed m/s; '
          'y, z ignored).', choices=AIR_DATA_ENCODINGS),
    Entry('air_data.sigma', 'vec3', [0.0, 0.0, 0.0], 'm/s, rad', 'Air-data noise per component of the '
          'encoding (velocity: FLU x, y, z m/s; airspeed_angles: m/s, rad, rad; airspeed: m/s, -, -); '
          '0 = not fitted (the air data still give the wind output).', minimum=0.0),
    Entry('air_data.estimate_bias', 'flags3', [False, False, False], '', 'Estimate a constant air-data '
          'bias per component (velocity: air_data_bias_x/y/z, body FLU; airspeed_angles: '
          'air_data_airspeed_bias and the vane offsets air_data_alpha_bias, air_data_beta_bias; fitted '
          'components only).'),
    Entry('air_data.estimate_scale', 'flags3', [False, False, False], '', 'Estimate a scale factor per '
          'component, measured = (1 + scale) true + bias (velocity: air_data_scale_x/y/z; airspeed_angles: '
          'air_data_airspeed_scale and the upwash / sidewash factors air_data_alpha_scale, '
          'air_data_beta_scale; fitted components only).'),
    Entry('air_data.estimate_wind', 'flags3', [False, False, False], '', 'Estimate a constant wind '
          'wind_x/y/z (m/s, ENU air-mass velocity; air-relative velocity = R^T (v - wind)); needs fitted '
          'air data.'),
    Entry('air_data.max_speed', 'float', 1000.0, 'm/s', 'Fastest plausible air-data speed (Mach 3 at '
          'altitude): a sample faster (or with an angle of attack beyond +-pi, a sideslip beyond +-pi/2 '
          'rad) is implausible, dropped and counted.', minimum=0.0, exclusive=True),
    Entry('air_data.zero_weight_windows', 'windows', [], 's', 'Time windows where the air data are not '
          'fitted (e.g. inside a wake vortex): flat start, end pairs from the first IMU sample.',
          minimum=0.0),
    Entry('air_data.robust', 'bool', True, '', 'The air data take part in the robust weighting '
          '(solver.robust).'),
    Entry('air_data.estimate_delay', 'bool', False, '', 'Estimate a constant time shift of the air data, '
          'parameter air_data_delay (s, > 0 = lags: pneumatic lag, vane ahead of the aerodynamic centre; '
          'fitted air data only).'),
    Entry('sources.names', 'source_names', [], '', 'Additional measurement sources (radars, GNSS, '
          'altimeters, trackers, AHRS), each configured under sources.<name>.* (keys below); [] = none.'),
    Entry('sources.map_origin', 'geodetic', [], 'deg, deg, m', 'WGS-84 point of the map frame origin '
          '[latitude, longitude, ellipsoidal height] for navsatfix sources and geodetic radar sites; '
          '[] = the first fix of the first navsatfix source.'),
    Entry('parameters.fixed', 'names', [], '', 'Parameters held at their initial guess instead of '
          'estimated, e.g. [x0, y0, z0] when no position is measured.'),
    Entry('solver.max_iterations', 'int', 30, '', 'Most quasi-linearization (Gauss-Newton) iterations.',
          minimum=1),
    Entry('solver.cost_tolerance', 'float', 1e-9, '', 'Converged when an iteration lowers the cost by less '
          'than this fraction of it, or when no step is predicted to lower it by more; either this or '
          'solver.step_tolerance suffices.', minimum=0.0, exclusive=True),
    Entry('solver.step_tolerance', 'float', 1e-6, 'std errors', 'Converged when every parameter step is '
          'below this many of its standard errors; either this or solver.cost_tolerance suffices.',
          minimum=0.0, exclusive=True),
    Entry('solver.initial_damping', 'float', 1e-3, '', 'Initial Levenberg-Marquardt damping, relative '
          'to the diagonal of the information matrix; 0 = plain Gauss-Newton.', minimum=0.0),
    Entry('solver.condition_limit', 'float', 1e12, '', 'Information-matrix condition number above which '
          'the estimate is refused and the unidentifiable parameters are named.', minimum=1.0,
          exclusive=True),
    Entry('solver.uncertainty', 'choice', 'process_noise', '', 'Standard errors reported: process_noise '
          '(honest, accounts for integrated IMU noise), cramer_rao (the paper\'s bound), coloured (the '
          'bound corrected for residual autocorrelation, Morelli & Klein) or process_noise_coloured (both '
          'corrections).', choices=UNCERTAINTIES),
    Entry('solver.robust', 'choice', 'none', '', 'Robust weighting (iteratively reweighted least squares) '
          'that down-weights outliers and disturbed samples: none, huber or tukey (biweight; rejects '
          'beyond c).', choices=ROBUST_FUNCTIONS),
    Entry('solver.robust_tuning', 'float', 0.0, 'robust scales', 'Tuning constant c of the robust '
          'function, in units of the robust scale; 0 = 1.345 (huber) or 4.685 (tukey).', minimum=0.0),
    Entry('solver.robust_window', 'float', 0.0, 's', 'Robust weighting also of sustained deviations: a '
          'sample is judged by the larger of its own residual and the mean residual over this window '
          'around it (each against its robust scale); 0 = per sample only.', minimum=0.0),
    Entry('solver.robust_scale', 'choice', 'mad', '', 'Scale of the robust weighting per source '
          'component: mad (median absolute deviation of the residuals) or sigma (the sigma in use).',
          choices=ROBUST_SCALES),
    Entry('solver.noise', 'choice', 'config', '', 'Noise levels: config (the sigmas given) or estimated '
          '(maximum likelihood: each fitted sigma set to the rms residual, iterated with the fit).',
          choices=NOISE_MODES),
    Entry('solver.weight_tolerance', 'float', 1e-3, '', 'With robust weighting or estimated noise: '
          'converged when no robust factor and no noise variance (relative) changes more than this.',
          minimum=0.0, exclusive=True),
    Entry('solver.holdout_check', 'choice', 'auto', '', 'Fit-quality gate: also refit without the position '
          'fixes of 5 windows and judge the predictions there against the error bars (core.holdout); an '
          'estimate whose error bars do not hold between fixes is poor_fit. It costs one more fit: auto = '
          'on for records up to 30 min (on an hour of 100-Hz data it adds about 60 % to the run), on, off.',
          choices=HOLDOUT_CHECKS),
    Entry('segments.length', 'float', 0.0, 's', 'Multiple shooting: length of each segment (own '
          'initial conditions, continuity defects weighted by the IMU noise); 0 = automatic: one segment '
          '(the paper\'s method) up to segments.auto_single s of data, else segments.auto_length s, then '
          'halved (from the coarser solution) while the residuals show that the trajectory cannot follow '
          'the IMU drift, down to segments.min_length.', minimum=0.0),
    Entry('segments.min_length', 'float', 2.5, 's', 'Automatic segmenting: the shortest segments tried.',
          minimum=0.0, exclusive=True),
    Entry('segments.auto_single', 'float', 90.0, 's', 'Automatic segmenting: records (or manoeuvres) up to '
          'this long are one segment.', minimum=0.0),
    Entry('segments.auto_length', 'float', 20.0, 's', 'Automatic segmenting: segment length for longer '
          'records.', minimum=0.0, exclusive=True),
    Entry('segments.bias_model', 'choice', 'auto', '', 'IMU biases across segments: shared (constant), '
          'random_walk (each segment its own, linked by imu.*_bias_random_walk) or auto (random_walk for '
          'long records, from 10 linked segments on, where both bias random walks are given; else '
          'shared).', choices=BIAS_MODELS),
    Entry('segments.windows', 'windows', [], 's', 'Manoeuvres estimated jointly (shared biases, own '
          'initial conditions): flat start, end pairs from the first IMU sample; [] = the whole record.',
          minimum=0.0),
    Entry('gravity', 'float', 9.80665, 'm/s^2', 'Gravity magnitude.', minimum=0.0, exclusive=True),
)

DYNAMIC: tuple[DynamicEntry, ...] = (
    DynamicEntry('initial_guess', 'float', 'parameter', 'Initial guess of one parameter, replacing the '
                 'one derived from the data (also the value of a fixed parameter).', example=('yaw0', 0.5)),
    DynamicEntry('prior', 'prior', 'parameter', 'Prior information on one parameter: [value, sigma] '
                 '(the paper\'s gamma_0 and Q = 1/sigma^2).', example=('gyro_bias_z', [0.0, 0.01])),
)

#: What each group of keys is about (the comment of its map in a parameters file).
SECTIONS: dict[str, str] = {
    'live': 'Live mode (no input_bag): subscribe, buffer a window of the latest data, estimate, publish.',
    'live.qos': 'QoS of the input subscriptions.',
    'topics': 'Topic names, in and out.',
    'frames': 'Frame ids.',
    'tf': 'The /tf transforms of the smoothed trajectory.',
    'window': 'The estimated part of the record.',
    'imu': 'The IMU: what is estimated, its noise, the checks of its samples.',
    'input': 'Repairs of recorded data (docs/bad-input.md).',
    'pose': 'The /pose source.',
    'air_data': 'The /air_data source.',
    'sources': 'Additional measurement sources, each configured under sources.<name>.',
    'parameters': 'Which parameters are estimated.',
    'solver': 'The Gauss-Newton (quasi-linearization) solver.',
    'segments': 'Multiple shooting for long records (core/segments).',
    **{d.prefix: d.description for d in DYNAMIC},
}

ENTRIES_BY_KEY: dict[str, Entry] = {e.key: e for e in SCHEMA}
DYNAMIC_BY_PREFIX: dict[str, DynamicEntry] = {d.prefix: d for d in DYNAMIC}


@dataclass(frozen=True)
class SourceField(DynamicEntry):
    """A key ``sources.<name>.<field>`` of one additional measurement source.

    field: the last key part; types: the source types it applies to; default: its value when not given
    ('' for topic = ``/<name>``, None = required or unset); kind as ``Entry.kind`` plus 'vecd' / 'flagsd'
    (one number / boolean per measured component of the type) and 'site' (3 numbers or []).
    """

    field: str = ''
    types: tuple[str, ...] = ()
    default: Any = None

    def rule(self) -> str:
        return _SOURCE_RULES[self.kind]


SOURCE_TYPES = tuple(SOURCE_KINDS)
_GEOMETRIC = tuple(k for k, spec in SOURCE_KINDS.items() if spec.lever_arm)
_COVARIANCE_TYPES = ('pose_covariance', 'navsatfix', 'gnss_velocity', 'magnetometer')
_SOURCE_RULES = {
    'type': 'one of ' + ', '.join(SOURCE_TYPES),
    'topic': 'a ROS topic name',
    'vecd': 'one number >= 0 per component of the type',
    'flagsd': 'one boolean per component of the type',
    'bool': 'true or false',
    'windows': 'a flat list of start, end pairs in s (0 <= start < end)',
    'vec3': '3 numbers',
    'site': '3 numbers, or [] when site_geodetic is given',
    'geodetic': '[latitude deg in -90..90, longitude deg in -180..180, height m], or []',
    'pressure': 'a number > 0',
    'float': 'a number',
}


def _source_field(field: str, kind: str, default: Any, unit: str, types: tuple[str, ...],
                  description: str) -> SourceField:
    return SourceField(prefix='sources', kind=kind, unit=unit, description=description, field=field,
                       types=types, default=default)


#: The keys of one source, ``sources.<name>.<field>``.
SOURCE_FIELDS: tuple[SourceField, ...] = (
    _source_field('type', 'type', None, '', SOURCE_TYPES, 'Required. What the source is: pose '
                  '(PoseStamped), pose_covariance (PoseWithCovarianceStamped), point (PointStamped), '
                  'navsatfix (GNSS NavSatFix), radar (tracking radar: range, azimuth, elevation), baro '
                  '(FluidPressure), altitude (Range: radio altimeter), imu_orientation (the IMU\'s own '
                  'orientation: AHRS), gnss_velocity (TwistWithCovarianceStamped or TwistStamped: GNSS '
                  'velocity over ground, ENU), magnetometer (MagneticField, body FLU, T).'),
    _source_field('topic', 'topic', '', '', SOURCE_TYPES, "Its topic; default /<name> (imu_orientation: "
                  'topics.imu).'),
    _source_field('sigma', 'vecd', None, 'per component', SOURCE_TYPES, 'Required. Noise per component: '
                  'position types x, y, z m ENU; radar range m, azimuth rad, elevation rad; baro altitude m; '
                  'altitude height m; imu_orientation rad about body x, y, z; gnss_velocity x, y, z m/s ENU; '
                  'magnetometer x, y, z T body FLU. 0 = component not measured.'),
    _source_field('estimate_bias', 'flagsd', None, '', SOURCE_TYPES, 'Estimate a constant bias per component '
                  '(measured components only); default all false.'),
    _source_field('zero_weight_windows', 'windows', [], 's', SOURCE_TYPES, 'Time windows where the source is '
                  'ignored: flat start, end pairs from the first IMU sample.'),
    _source_field('lever_arm', 'vec3', [0.0, 0.0, 0.0], 'm', _GEOMETRIC, 'Offset of the antenna / '
                  'reflector / sensor from the IMU, body FLU; the source measures p + R lever_arm.'),
    _source_field('sigma_from_covariance', 'bool', False, '', _COVARIANCE_TYPES, 'Take each sample\'s '
                  'sigma from the message covariance diagonal where it gives one (NavSatFix: covariance '
                  'type known; Twist / MagneticField: a diagonal > 0), else sigma; components with sigma 0 '
                  'stay unmeasured.'),
    _source_field('site', 'site', [], 'm', ('radar',), 'Radar antenna position, map ENU; give this or '
                  'site_geodetic.'),
    _source_field('site_geodetic', 'geodetic', [], 'deg, deg, m', ('radar',), 'Radar antenna position, '
                  'WGS-84 [latitude, longitude, ellipsoidal height]; converted about sources.map_origin.'),
    _source_field('reference_pressure', 'pressure', STANDARD_PRESSURE, 'Pa', ('baro',), 'Pressure at zero '
                  'altitude of the standard atmosphere: QNH for altitude above mean sea level; 101325 = '
                  'pressure altitude.'),
    _source_field('origin_altitude', 'float', 0.0, 'm', ('baro',), 'Altitude of the map origin in the '
                  'same reference (above mean sea level with QNH): altitude = ENU z + origin_altitude.'),
    _source_field('ground_height', 'float', 0.0, 'm', ('altitude',), 'ENU z of the ground plane (runway) '
                  'the radio altimeter measures its height above.'),
    _source_field('estimate_delay', 'bool', False, '', SOURCE_TYPES, 'Estimate a constant time shift of the '
                  'source, parameter <name>_delay (s, stamp minus true time: > 0 = it lags; radar or GNSS '
                  'latency). Its samples within 0.5 s of the window ends then get no weight.'),
    _source_field('delay', 'float', 0.0, 's', SOURCE_TYPES, 'A known constant time shift of the source '
                  '(stamp minus true time, e.g. EKF2_GPS_DELAY / GPS_DELAY_MS of an autopilot log), taken '
                  'off its stamps before the fit; with estimate_delay the estimated <name>_delay comes on '
                  'top.'),
    _source_field('declination', 'float', 0.0, 'rad', ('magnetometer',), 'Magnetic declination: magnetic '
                  'north east of true north (> 0 east). The earth field\'s horizontal and vertical strength '
                  'are estimated (<name>_field_horizontal, <name>_field_up), its direction is this.'),
)
SOURCE_FIELD_BY_NAME: dict[str, SourceField] = {f.field: f for f in SOURCE_FIELDS}
RESERVED_SOURCE_NAMES = ('names', 'map_origin', 'pose', 'air_data', 'imu', 'accel', 'gyro')
SOURCE_NAME_RE = re.compile(r'^[a-z][a-z0-9_]*$')
_SOURCE_BIAS_SUFFIXES = sorted({b for spec in SOURCE_KINDS.values() for b in spec.parameter_suffixes}
                               | {'delay'})
_SOURCE_PARAMETER_RE = re.compile(r'^([a-z][a-z0-9_]*)_(' + '|'.join(_SOURCE_BIAS_SUFFIXES) + r')$')


def is_source_parameter(name: str) -> bool:
    """A name of the form of a source bias (``radar_a_range_bias``), whether that source exists or not."""
    match = _SOURCE_PARAMETER_RE.match(name)
    return match is not None and name not in PARAMETER_UNITS and match.group(1) not in RESERVED_SOURCE_NAMES


def entry_by_key(key: str) -> Entry | DynamicEntry | None:
    """The schema entry of a dotted key (a ``DynamicEntry`` for ``prior.yaw0``, a ``SourceField`` for
    ``sources.gnss.sigma``), or None if unknown. Source keys and source parameter names are known by
    their form here; ``validate`` checks them against ``sources.names``."""
    if key in ENTRIES_BY_KEY:
        return ENTRIES_BY_KEY[key]
    prefix, _, name = key.partition('.')
    if prefix in DYNAMIC_BY_PREFIX and (name in PARAMETER_UNITS or is_source_parameter(name)):
        return DYNAMIC_BY_PREFIX[prefix]
    if prefix == 'sources':
        source, _, field_name = name.partition('.')
        if source and field_name in SOURCE_FIELD_BY_NAME:
            return SOURCE_FIELD_BY_NAME[field_name]
    return None


def _bound_text(entry: Entry) -> str:
    if entry.minimum is None:
        return ''
    minimum = int(entry.minimum) if float(entry.minimum).is_integer() else entry.minimum
    return f' {">" if entry.exclusive else ">="} {minimum}'


def _rule(entry: Entry) -> str:
    bound = _bound_text(entry)
    return {
        'str': 'a string',
        'path': "a path (a string; '' = none)",
        'report': "a path ending in .html or .pdf ('' = none)",
        'topic': 'a ROS topic name',
        'frame': 'a frame id (no leading /)',
        'optional_frame': "a frame id (no leading /), or '' (see the meaning)",
        'choice': 'one of ' + ', '.join(entry.choices),
        'bool': 'true or false',
        'int': f'an integer{bound}',
        'float': f'a number{bound}',
        'vec3': f'3 numbers{bound}',
        'flags3': '3 booleans (true/false)',
        'misalignment': '[], 3 or 6 booleans',
        'windows': 'a flat list of start, end pairs in s (0 <= start < end)',
        'names': 'a list of parameter names',
        'source_names': 'a list of source names (lower-case identifiers)',
        'geodetic': '[latitude deg, longitude deg, ellipsoidal height m], or [] (first fix)',
    }[entry.kind]

