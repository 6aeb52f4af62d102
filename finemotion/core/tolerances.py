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

The per-direction complex (:mod:`finemotion.core.projection`), the synthesis
cells (:mod:`finemotion.core.synthesis`) and F's convex pieces
(:mod:`finemotion.core.geometry`) take the following ones as their ``tol=``
keyword parameters.  *Relative* means a fraction of the quantity named.

==========================  =========  ==========================================
name                        unit       why this value
==========================  =========  ==========================================
EDGE_PARAM_TOL              relative   of a boundary edge's length: a cut this
                                       close to another cut or to the edge's ends
                                       is that point (3e-11 on a 32-unit edge:
                                       below the snap grid, above the rounding of
                                       a + u·(b − a))
POINT_KEY_DIGITS            frame      decimal digits of :func:`projection.point_key`
                                       (1e-9, the snap grid): a vertex of F and the
                                       same point computed again get one key
RAY_ANGLE_TOL               rad        a ray leaves its source only this far inside
                                       the free wedge; a ray along an incident edge
                                       is that edge, which is already a cut
RAY_MIN_T_REL               relative   of the workspace size: a hit this close to
                                       the ray's source is the source itself
RAY_PARALLEL_TOL            frame      |unit ray × edge vector| at most this: the
                                       ray is parallel to the edge and its hit
                                       parameters are not computed (it meets the
                                       edges at that edge's ends)
PROGRESS_TOL                relative   cosine of a slide's angle to θ: a cycle of
                                       slides is transient only if each gains more
                                       than this along θ (rounding of a slide
                                       square to θ never counts as progress)
LOCATE_TOL                  frame      10 × GEOM_TOL: a point rounded just off every
                                       cell, or a rest cell's midpoint, is looked
                                       up this far; ten times the distance at which
                                       edges are classified, so a point the complex
                                       puts on a cell's boundary is always found
CONVEX_AREA_TOL_REL         relative   of max(1, area): a polygon whose hull is no
                                       larger than this is convex (a convex ring's
                                       hull area differs only by rounding)
INTERVAL_COUNT_SLACK        relative   of the interval length h: a stretch whose
                                       length is a whole number of h up to rounding
                                       gets that number of intervals, not one more
BALL_MARGIN_REL             relative   the planner's sensing ball is this much larger
                                       than the circumscribed polygon, 10 × the
                                       checker's 1e-6, so policy regions cover
                                       every ball the checker tests
BALL_MARGIN_ABS             frame      and this much on top: at MIN_BALL_RADIUS the
                                       relative margin is 1e-14, about the doubles'
                                       resolution at 16-32 units (ulp 3.6e-15 to
                                       7.1e-15); this keeps it far above
MIN_BALL_RADIUS             frame      the dilation radius at ε_c = 0: dilated cells
                                       stay polygons with area (the snap grid)
OBSERVATION_HAIR            frame      × max(1, radius): an arrangement face is
                                       consistent with every dilation this close to
                                       its interior point (a superset: the safe side)
HALO_WIDTH_REL              relative   of ε_c + δ: each level's policy regions also
                                       take observations this much beyond R ⊕ B,
                                       which the model rules out (slack that costs
                                       nothing; the robustness radius says what it
                                       buys)
HALO_OVERLAP_REL            relative   of ε_c + δ: the halo starts this far inside
                                       R ⊕ B, so rounding leaves no gap; 100 times
                                       below the planner's ball margin over the
                                       checker's, which recognition keeps
CRITICAL_ANGLE_DIGITS       rad        decimal digits of critical angles (1e-12):
                                       equal angles from different C-surfaces merge
DIRECTION_RESOLUTION        rad        candidate directions closer than this are one,
                                       and a critical interval narrower than this
                                       gets no representative of its own
POSITION_BALL_REL           relative   of the sensing bound ε = ε_c + δ: a POSITION
                                       predicate's ball radius is ρ = ε (1 + this);
                                       the checker wants ρ ≥ ε (1 + 1e-6), and 1e-3
                                       keeps that through decimal output and the
                                       frame's scaling while shrinking the core
                                       by only 0.1 % of ε
POSITION_BALL_MAG_REL       relative   of the goal's largest coordinate magnitude,
                                       added to ρ: the executor's float test of
                                       "ball inside the goal" errs by ULPs of the
                                       coordinates, which the checker requires ρ to
                                       cover (4 × 2^-44 × that magnitude); 1e-12 is
                                       four times that
ABSORB_EROSION_REL          relative   the absorbing core is the goal eroded by this
                                       much more than the checker's test needs
                                       (r_K (1 + 1e-6) / cos(π/16) with r_K = ε +
                                       ρ + the control period's travel): far above
                                       that 1e-6 and float rounding, so every
                                       piece the planner calls absorbing passes
MIN_CELL_SIZE               frame      floor on the terminal interval length and the
                                       start piece side when ε_c is tiny (a
                                       resolution, not a slack): 1/16000 to 1/32000
                                       of the workspace; the synthesis then bounds
                                       the counts (MAX_TERMINAL_CELLS, coarsening to
                                       MAX_START_PIECES)
==========================  =========  ==========================================
The simulator (:mod:`finemotion.core.simulate`) and the replayer
(:mod:`finemotion.core.replay`) take these as ``tol=`` keywords; the
comments at the constants say more.

==========================  =========  ==========================================
name                        unit       why this value
==========================  =========  ==========================================
SIM_START_TOL               frame      a motion may start this far outside F (a
                                       start or stop point rounded by shapely)
SIM_STEP_ROUNDING           relative   of one integration step: a whole number of
                                       steps up to rounding is that number
SIM_SETTLE_TOL              time       the settle time's pieces sum to it only up
                                       to rounding
SIM_STALL_REL               relative   of the integrated interval: a contact event
                                       this short consumes no time
SIM_IN_GOAL_TOL             frame      a motion stopped this close to the goal
                                       stopped in it
REPLAY_ERROR_TOL_REL        relative   of ε_v: a counterexample's errors are JSON
                                       text, rounded when written
REPLAY_ERROR_TOL            rad        the recorded first error equals its history's
                                       first value up to that rounding
REPLAY_DIRECTION_TOL        rad        two commands this close are one when the
                                       search orders its branches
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

EDGE_PARAM_TOL = 1e-12
POINT_KEY_DIGITS = 9
RAY_ANGLE_TOL = 1e-9
RAY_MIN_T_REL = 1e-12
RAY_PARALLEL_TOL = 1e-15
PROGRESS_TOL = 1e-9
LOCATE_TOL = 10 * GEOM_TOL
CONVEX_AREA_TOL_REL = 1e-12
INTERVAL_COUNT_SLACK = 1e-9
BALL_MARGIN_REL = 1e-5
BALL_MARGIN_ABS = 1e-12
MIN_BALL_RADIUS = 1e-9
OBSERVATION_HAIR = 1e-9
HALO_WIDTH_REL = 1.0
HALO_OVERLAP_REL = 1e-7
CRITICAL_ANGLE_DIGITS = 12
DIRECTION_RESOLUTION = 1e-6
MIN_CELL_SIZE = 1e-3
POSITION_BALL_REL = 1e-3
POSITION_BALL_MAG_REL = 1e-12
ABSORB_EROSION_REL = 1e-3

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
