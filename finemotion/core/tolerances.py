"""The planner's and the simulator's named tolerances, in one place.

Lengths are in *frame units*: the planner, the simulator and the replayer
work on the task scaled into its planning frame (:mod:`finemotion.core.frame`,
docs/DESIGN.md §2.1), whose workspace's larger side lies in [16, 32), so
every length below is relative to the task's size (about 1/16 to 1/32 of the
workspace per unit).  Angles are in radians.  Each tolerance is chosen so
that rounding can only *add* behaviours (over-approximate what the robot may
do) or make a test stricter, never hide one.

The checker (:mod:`finemotion.core.certify`) and the robot-side executor
(:mod:`finemotion.executor`) keep their own few bounds next to the code that
needs them, so that they can be read, and trusted, without this module:
``certify.MIN_WIDENING``, ``certify.EXECUTOR_BOUNDARY_TOL_REL/_ULP`` and
``executor.BOUNDARY_TOL_REL/_ULP`` (which must agree with them).

==========================  =========  ==========================================
name                        unit       why this value
==========================  =========  ==========================================
SNAP_GRID                   frame      F's coordinates are rounded to it: far below
                                       any feature (1e-9 of a 16-32 unit task), far
                                       above the doubles' resolution there (2^20
                                       units at most from the origin: ulp 2.3e-10)
GEOM_TOL                    frame      points this close are one when edges are
                                       classified: 100 grid steps, so snapping never
                                       splits a vertex
MECHANICS_ANGLE_TOL         rad        slack of every closed-arc test of the contact
                                       rules: rounding adds behaviours only
DEFAULT_ETA                 rad        the control cone is widened by it (rays cast
                                       along the widened edges keep ray faces
                                       one-way; docs/DESIGN.md §4.7)
START_CONTACT_TOL           frame      a start piece touches contact cells this close
                                       (the complexes are built on the rounded F)
WITNESS_SNAP_TOL            frame      the untrusted witness builder snaps points this
                                       close onto the exact C-surfaces
CONTACT_TOL                 frame      the simulator's contact distance (contact points
                                       are then snapped exactly onto the wall)
SIMULATOR_ANGLE_TOL         rad        the simulator's friction-cone tests; within it
                                       the boundary case, sticking, is taken
GOAL_TOL                    frame      a simulated run that stops this close to the goal
                                       polygon is in it (rounding of the stop point)
REPLAY_OBS_SHRINK           relative   replayed observations stay this much inside the
                                       ε_c disc, so a counterexample is legitimate
REPLAY_START_TOL            frame      a replayed start may lie this far outside
                                       start ∩ F (rounding of exact points)
==========================  =========  ==========================================
"""

SNAP_GRID = 1e-9
GEOM_TOL = 1e-7
MECHANICS_ANGLE_TOL = 1e-9
DEFAULT_ETA = 1e-4
START_CONTACT_TOL = 1e-8
WITNESS_SNAP_TOL = 1e-8
CONTACT_TOL = 1e-9
SIMULATOR_ANGLE_TOL = 1e-9
GOAL_TOL = 1e-6
REPLAY_OBS_SHRINK = 1.0 - 1e-9
REPLAY_START_TOL = 1e-9

# ---------------------------------------------------------------------------
# The simulator's step and time tolerances and the replayer's bounds
# (finemotion/core/simulate.py, finemotion/core/replay.py).  Each is the
# default of a ``tol=`` keyword of the function that applies it.
# ---------------------------------------------------------------------------

#: frame units.  A simulated motion may start this far from F: a start drawn
#: from start ∩ F, or the stop point of the previous motion, may lie a
#: rounding outside the shapely polygon of F (``simulate.simulate_motion``).
SIM_START_TOL = 1e-6
#: integration steps.  A time is turned into a whole number of steps after
#: moving it this fraction of a step toward that number, so that a timeout
#: or a constant interval that is a whole number of steps up to rounding
#: gives exactly that number (no extra step, none lost).
SIM_STEP_ROUNDING = 1e-9
#: time units (frame units / nominal speed).  The stop rule fires once the
#: speed has stayed below its threshold for the settle time less this: the
#: pieces that make up the settle time sum to it only up to rounding.
SIM_SETTLE_TOL = 1e-12
#: relative, to the length of the integrated interval.  A contact event that
#: advances time by no more than this consumes no time; after
#: ``simulate.MAX_STALLED_EVENTS`` of them in a row the robot is held.
SIM_STALL_REL = 1e-13
#: frame units.  ``simulate.in_goal``'s default: a motion that stopped this
#: close to the goal polygon stopped in it.
SIM_IN_GOAL_TOL = 1e-9
#: relative, to ε_v.  A replayed counterexample's constant or switching error
#: may exceed ε_v by this share of it: a counterexample is proto3 JSON text,
#: and a value written with fewer digits than it was computed with rounds.
REPLAY_ERROR_TOL_REL = 1e-12
#: radians.  A counterexample's recorded first error must equal the first
#: value of its history to within this (the same rounding of JSON text).
REPLAY_ERROR_TOL = 1e-12
#: radians.  Two commands this close are the same command when the search
#: orders its branches (the obligation's own command right after the faults).
REPLAY_DIRECTION_TOL = 1e-12
