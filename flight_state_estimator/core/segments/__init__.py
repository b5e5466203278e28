"""Multiple shooting: long records as a chain of segments in one Gauss-Newton problem (paper Eq. 17).

``plan`` splits the record and builds each segment's problem, ``shooting`` evaluates and solves the
stacked problem, ``uncertainty`` gives its error bars.

Over minutes to hours a single trajectory from one initial condition cannot follow the data: the IMU's
white noise integrates into a random walk that no constant parameter can absorb. The record is split
into segments, each with its own initial conditions (position, velocity, attitude at its first sample);
the instrument biases are shared by all segments (``bias_model: shared``) or each segment has its own,
linked to the previous one by a random-walk prior (``random_walk``). Consecutive segments are linked by
their continuity defects, the state at the end of segment s-1 minus the initial state of segment s,

    d_s = (Log(R_end R0_s^T), v_end - R0_s u0_s, p_end - p0_s)        (nav rotation vector, NED)

which is exactly the IMU noise integrated over segment s-1, so each defect is weighted by the inverse of
that noise covariance (``kinematics.noise_covariance``, from the IMU noise densities). Every segment is
evaluated by the single-shooting ``evaluation.evaluate`` on its own slice of the data; the normal matrix
is block-banded (each segment touches its own and its neighbour's initial conditions) plus the dense
global columns (biases and source parameters) and is factorised sparsely (``scipy.sparse.linalg.splu``),
so the cost per iteration grows linearly with the record's length. One segment is the paper's method.

Error bars are the sandwich N^-1 K N^-1, K the information the IMU noise inside every segment really
leaves (``uncertainty.segmented_uncertainty``); only the blocks of N^-1 and of the sandwich near each
segment are formed, as selected blocks of one sparse inverse (``linalg.selected_inverse``), so they too
are linear in the length.
Manoeuvres (``windows``) are groups of segments with no defect between groups: several manoeuvres of one
flight share the instrument biases in one joint estimate (multiple-manoeuvre analysis).
"""

from .plan import ImuNoise, SegmentPlan, plan_segments
from .shooting import Start, solve_segmented

__all__ = ['ImuNoise', 'SegmentPlan', 'Start', 'plan_segments', 'solve_segmented']
