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
