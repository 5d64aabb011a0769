"""Every failure kind a run, a study or a course can report, each with what it means in one line
and a hint of what to change (issue 18, "failures explained"). The summaries of `pack sim`,
`pack montecarlo`, `pack compare`, `pack courses` and `pack hil` print these lines for the kinds
they report, and docs/FAILURES.md is this table (tests/test_failures.py checks both, and that
every kind the code can report is here)."""

from sim_harness.metrics import (CARRY_GRACE_S, FALL_TILT_DEG, RESIDUAL_BOUND_M, STALL_PROGRESS_M,
                                 STALL_WINDOW_S, TILT_BOUND_DEG)

# kind: (what it means, what to try)
EXPLAIN = {
    "never_below_%gdeg" % TILT_BOUND_DEG: (
        "the load's tilt never got below %g degrees in the run's time" % TILT_BOUND_DEG,
        "a longer [sim] duration_s, a smaller start tilt, or --controller trim (it learns each "
        "node's response); check the gains with --param"),
    "collision": (
        "two agents, or an agent and an obstacle, overlapped (clearance below 0); or the load "
        "and an obstacle overhead (above_m) did",
        "a wider sensor_range_m or a larger obstacle gain (k2) so agents turn away sooner; "
        "route = \"planned\" takes the pack round obstacles too wide for it"),
    "load_would_fall": (
        "an agent crossed the line from its node's floor projection to the load centre's "
        "(the Fig. 10 compression rule), or the tilt went past %g degrees: in the lab the load "
        "falls" % FALL_TILT_DEG,
        "a smaller goal gain (k3) or speed limit, so the balancing term keeps the agents outside "
        "the line; start from a placement further from the rule's line (--placement nominal)"),
    "constraint_violation": (
        "the simulated rig left its constraints by more than %.0e m: a solver failure, not "
        "something the robots did" % RESIDUAL_BOUND_M,
        "a higher [sim] rate_hz (smaller steps); report it with the scenario and seed"),
    "branch_jump": (
        "the load jumped from one assembly of the rig to another between two ticks (a node "
        "angle moved too far at once), which a real rig cannot do",
        "a higher [sim] rate_hz; the pack passed close to a singular posture (Fig. 3): a "
        "placement further from it; with a [[trajectory]], slower waypoints: one faster than the "
        "robots can follow (sim_harness.pace, which a scenario file's trajectory must pass) leaves "
        "the balancing term no speed, a node sinks to full rod reach and the load jumps there"),
    "load_could_not_follow": (
        "the agents moved in a way the rig cannot follow (no assembled posture fits), so they "
        "were held back at the deepest step split; near a singular posture, or rods at full reach",
        "a smaller speed limit or goal gain (k3) so the load keeps up; a start further from "
        "full reach; --controller trim"),
    "stalled": (
        "the pack stopped making progress: its best goal distance improved by less than "
        "%g cm in %g s, short of the goal (a local minimum of the potential field)"
        % (100 * STALL_PROGRESS_M, STALL_WINDOW_S),
        "route = \"planned\" (round obstacles too wide to pass under the load), a smaller "
        "obstacle gain (k2) or sensor range, or --controller trim"),
    "goal_not_reached": (
        "the run ended while the pack was still making progress towards the goal",
        "a longer [sim] duration_s (or courses' --limit-s), or a larger goal gain (k3)"),
    "timeout": (
        "the course's time limit passed before the load centre reached the goal",
        "a larger goal gain (k3) or speed limit; without --limit-s a course gets its own limit"),
    "tilt": (
        "while carrying (from the first time below %g degrees, or %g s in at the latest), the "
        "tilt went past the course's limit" % (TILT_BOUND_DEG, CARRY_GRACE_S),
        "a smaller goal gain (k3) so the balancing term keeps up, or --controller trim"),
    "compression": (
        "an agent crossed the Fig. 10 compression line during a course (the load would fall)",
        "as load_would_fall: a smaller goal gain (k3) or speed limit"),
    "controller_not_finite": (
        "a controller returned a velocity that is not a finite number; the run stopped there "
        "(the note names the agent, the time and the controller)",
        "check the controller's parameters (--param) and its code for a division by a "
        "vanishing distance; tests/algo/test_every_controller*.py runs the generic checks"),
    "tipped": (
        "a rod's horizontal push at its joint tipped a robot over: its overturning moment "
        "exceeded the restoring moment of the robot's weight and the rod's vertical push",
        "a lighter load, rods closer to vertical (a higher node height), or a slower correction"),
    "slid": (
        "a rod's horizontal push exceeded what the wheels' friction and the drive can hold, so "
        "the robot slid",
        "a lighter load, a higher friction coefficient or drive force in the robot model, or "
        "rods closer to vertical"),
}


def explain(kind):
    """'kind: what it means; try: hint' for a failure kind (an unknown kind is said as it is)."""
    what = EXPLAIN.get(kind)
    if what is None:
        return "%s: (no explanation recorded; see docs/FAILURES.md)" % kind
    return "%s: %s; try: %s" % (kind, what[0], what[1])


def explain_all(kinds):
    """The explanation lines of each distinct kind in `kinds`, in first-seen order."""
    seen = []
    for k in kinds:
        if k not in seen:
            seen.append(k)
    return [explain(k) for k in seen]


def markdown():
    """docs/FAILURES.md's table, as `python -m sim_harness.failures` prints it."""
    out = ["# Failure kinds", "",
           "What each failure a run, a study or a course reports means, and what to try. The "
           "summaries print the lines of the kinds they report. Generated by "
           "`python -m sim_harness.failures > docs/FAILURES.md` from `sim_harness/failures.py`; "
           "`tests/test_failures.py` checks that the two agree.", "",
           "| kind | what it means | what to try |", "|---|---|---|"]
    for k, (what, hint) in EXPLAIN.items():
        out.append("| `%s` | %s | %s |" % (k, what, hint.replace("|", "\\|")))
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(markdown(), end="")
