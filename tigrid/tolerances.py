"""Every numerical tolerance of tigrid, in one place, each with what it absorbs.

They are floating-point slack, never slack in the model: a cell, a limit or a distance
is never enlarged by one of them beyond rounding. Absolute ones are in the units named;
``*_RTOL`` are relative to the scale given where they are used.
"""

# Points closer than this (length units) are the same point: zero-length lines and
# zero-radius arcs in a scenario, a subtask end that coincides with the path's end.
SAME_POINT = 1e-9

# Unit direction vectors whose components differ by less than this are parallel
# (``Route.is_straight``); as a cross product of unit vectors, the paper's crossing
# angle below which two paths count as parallel (sin a, no unit).
PARALLEL = 1e-9

# Rounding slack when counting how many whole steps fit into a float span (grid cells in
# a length or a horizon, control cycles in a duration, samples per cycle, lattice
# indices of a traced point): 3.0000000001 steps are 3, not 4.
COUNT = 1e-9

# Two times closer than this (seconds) are the same instant: a sample that would fall on
# the arrival, an empty frame span.
SAME_TIME = 1e-9

# A lattice step's slope is inside the velocity cone when within this of its edges
# (normalised dt'/ds; the cone edges are ratios of speeds, computed in floating point);
# a unit direction with a smaller component does not move along that axis (a traced step
# along s, a straight motion along x or y).
SLOPE = 1e-12

# A speed reference that would stand still past its end goes on at this fraction of v_max
# instead, so that a preview of it still leads to the goal (planning.profile).
CREEP_RTOL = 1e-9

# A desired arrival within this many seconds of the nominal one is the nominal one: the
# planner then keeps the nominal motion when it is safe (arrive times are typed decimals,
# nominal ones are length / speed).
NOMINAL_TIME = 1e-6

# Touching is not a collision ("closer than R_i + R_j"): a clearance down to -CONTACT
# (length units) is contact; the verifier's interval bounds stop refining at it.
CONTACT = 1e-9

# Speed and acceleration limits hold up to this relative excess (the profile's v and a
# are computed from each other in floating point).
LIMIT_RTOL = 1e-9

# The optimal profile's re-integrated end meets its leg's end within this, relative to
# the leg's length (planning.optimal: the QP's own accuracy; the verifier's check of the
# samples is SAMPLE_EPS below).
SAMPLE_RTOL = 1e-6

# A plan file's samples match the scenario (start, goal, path, s and v consistent with
# constant acceleration or jerk from one sample to the next) within this much relative
# rounding of the step itself, 64 units of double rounding: SAMPLE_EPS * (the sum of the
# magnitudes of the step's terms, and of its times times the rates they multiply); see
# check.verify.step_tolerance. Plan files carry full double precision (tigrid writes it);
# what a step's own arithmetic cannot explain is a jump, never noise. The planner's own
# samples stay within one unit.
SAMPLE_EPS = 64 * 2.220446049250313e-16

# A route's bounding box is grown by this, relative to its coordinates and length, so that
# the broad phase never drops a pair that rounding puts on the box's edge.
BOX_RTOL = 1e-9

# The exact distance of two polylines, computed in floating point, decides whether their
# objects can come near (planning.stg.relevant_many) only when it is further than this,
# relative to their coordinates and lengths, from a threshold; closer, sampling decides.
ROUTE_RTOL = 1e-9

# The optimal profile's bounds are tightened by this fraction of their scale, so that a QP
# solution accurate to the solver's tolerance (~1e-8 relative) still meets the exact
# bounds after its accelerations are re-integrated.
QP_TIGHTEN_RTOL = 1e-6

# The re-integrated optimal profile stays inside its corridor within this, relative to
# the leg's length (the corridor's bounds are floats computed from cell edges).
QP_BOUND_RTOL = 1e-9

# A reach LP's motion (planning.optimal) that ends within this of its leg's end, relative
# to the leg's length, arrives there: ten times the solver's accuracy (~1e-8 relative).
QP_REACH_RTOL = 1e-7

# A bound takes part in a QP's infeasibility certificate (planning.optimal, to name the
# binding constraint) when its weight exceeds this fraction of the certificate's largest:
# far above the interior-point solver's rounding (~1e-8), far below any real share.
QP_CERTIFICATE_RTOL = 1e-6

# Added to the QP's Hessian on the s variables to keep it positive definite (s is fixed
# by the dynamics, so the optimum does not move measurably).
QP_REGULARISATION = 1e-9

# OSQP's absolute and relative stopping tolerances (Clarabel keeps its defaults).
QP_SOLVER_EPS = 1e-9

# Two plans are the same when samples, arrivals and speeds agree within this, relative
# to their scale (the report's comparison of a plan file with a fresh plan).
SAME_PLAN_RTOL = 1e-6
