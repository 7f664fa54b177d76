"""Bench: the full 1 kHz control stack in contact, against bare ``mj_step`` of the same scene.

Run from the repository root:

    python bench/control_loop.py [--n 5000] [--repeats 5] [--no-limits] [--json]

(about 50 s). Prints each figure, its target and the ratios, then the peg scene's sectored
collision model against the single mesh before it (cycles/s of each and the ratio, in free space
and in contact); exits non-zero if a target is missed.

Scenes (``SCENES``): the peg-in-hole task's (Panda, F/T sensor, chamfered PLA peg, 24-wall
hole, the sectored collision model), the same with a 12-wall hole (faster, a coarser hole: not
the default) at the task's ``N_SUBSTEPS = 4`` physics steps of 0.25 ms per
cycle; the scene before issue 15 (``peg_in_hole.SINGLE_MESH``: one mesh for the peg, 24 walls)
likewise; the default model at one 1 ms step per cycle; and, for comparison, a light scene (a
ball tool over a box plate, one 1 ms step; this bench's earlier scene). Each is timed twice:

- in free space: the tool 20 mm above where the press starts (the peg 10.5 mm above the hole),
  the reference holding that pose with no force;
- in contact: the tool starts 0.5 mm above the hole bottom (centred) or the plate; a reference
  holds that pose while its ``F_d`` ramps to 10 N downwards in 1 s (a press like the
  demonstration's), so the admittance brings the tool down and presses; everything timed runs
  pressed (checked and printed: contacts, about 10 N, no error).

Loops, each timed ``repeats`` times on ``n`` consecutive cycles (``paired_times``), best run
reported (the machine is shared: the best run is the least disturbed one). All of them run the
same physics states, checked bit for bit:

- ``full``: ``Execution.run(n)`` at the task's stiffness and termination rule: reference lookup,
  F/T low-pass, termination check, gain limiter, admittance (eq. 1, 10), the FCI limit checks
  (``robot.limits.FCILimitChecker``, unless ``--no-limits``), IK + joint impedance, the physics
  sub-steps, pose, twist and F/T measurement. One long execution, timed chunk by chunk.
- ``bare``: ``mujoco.mj_step(m, d, n_substeps)`` per cycle in a plain Python loop from a copy of
  the state at the chunk's start (an own ``MjData``), same model, each cycle's ``ctrl`` the one
  ``full`` sent (logged on a twin robot pressed alike and run alongside, untimed). Its end
  state equals ``full``'s.
- ``arm``: the same replay with contacts disabled: the arm's own physics.
- ``loop``: the same ``Execution.run(n)`` on a stand-in robot that reads one fixed (pressed) state
  and ignores commands: the execution loop alone.

Times are this thread's CPU time (``time.thread_time``): time the shared machine gives other
processes is not counted (what they do to the caches still is).

The cost per cycle is attributed as ``full = bare (physics) + loop + the rest`` (the robot's IK,
impedance, FCI checks and sensor model, and their Python calls), the rest taken run by run (the
loops of one run follow each other, so a busy spell hits them alike) and reported as the median
of the runs with its range. Before, this bench subtracted the best ``bare`` and ``loop`` runs
from the best ``full`` run, and its ``bare`` held one command: on the loaded machine the rest
then swung from -21 to +79 us per cycle between runs of one scene (the best runs of different
loops come from different spells of load), and a held command lets the arm settle, so the
contact solver converges from its warm start in fewer iterations and the physics is cheaper
than the trial's (``bench/profile_cycle.py`` prints both). ``bench/profile_cycle.py`` splits
one cycle part by part.

Targets: (issue 3) the full stack >= 20,000 cycles/s on one core and <= 3x the bare ``mj_step``
cost of the same scene per cycle, pressed; (issue 15) the peg-in-hole scene's full stack
>= 15,000 cycles/s pressed, set when the task ran 4 sub-steps; it runs the task's
``N_SUBSTEPS``, 8 since the timestep convergence study (issue 26), which doubles the physics of
a cycle, so the target is out of reach by about that factor.

Known: in the single-mesh peg scene the physics is collision-bound. The peg's bounding box
overlaps all 24 wall boxes and the plate, so every physics step runs 25 convex mesh-box
narrow-phase tests. The sectored model (``tasks/peg_in_hole.py``) runs, pressed against a wall,
one wedge-box and one disc-plane test per step; what is left of its collision time is MuJoCo's
mid-phase over the wedge-wall bounding boxes. At the task's sub-steps the 20,000 cycles/s
target is out of reach for the peg scene: the arm's own dynamics with contacts disabled cost
about a third of the sectored scene's physics step. The last line prints that ceiling: the
arm's physics with contacts disabled at the same state, and the full stack if contacts cost
nothing (that physics plus the measured loop and robot costs), which no collision model can
exceed at the task's sub-steps.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from functools import partial

import mujoco
import numpy as np

from contact_skills.dmp import Reference
from contact_skills.robot.interface import Robot, RobotState
from contact_skills.robot.limits import FCILimitChecker
from contact_skills.runtime.execution import Execution
from contact_skills.sim import panda
from contact_skills.sim.mujoco_panda import SimulatedPanda
from contact_skills.tasks import peg_in_hole as P

TARGET_RATE = 20_000.0  # cycles/s
TARGET_RATIO = 3.0  # full / bare, per cycle
PRESS_FORCE = 10.0  # N, the F_d the reference presses with
PRESS_RAMP = 1.0  # s, F_d ramp
PRESS_CYCLES = 2000  # ramp, then settle 1 s before anything is timed
START_HEIGHT = 5e-4  # m, tool tip above the surface it presses on at the start
PLATE_TOP = 0.5053 - START_HEIGHT  # the ball tool's TCP is at z = 0.5053 m at the rest posture


FREE_LIFT = 0.02  # m, the free-space timing's tool above the pressed timing's start


def peg_robot(params: P.PegInHoleParams, n_substeps: int, checker: FCILimitChecker | None,
              lift: float = 0.0) -> SimulatedPanda:
    """The task's scene with ``params``; with ``n_substeps = 1`` its model at one 1 ms step (the
    contacts' ``solref`` 2 ms time constant is then MuJoCo's minimum, two steps). The peg starts
    centred ``START_HEIGHT + lift`` above the hole bottom."""
    model = P.build_spec(params).compile()
    model.opt.timestep = 1e-3 / n_substeps
    robot = SimulatedPanda(model, seed=0, n_substeps=n_substeps, limit_checker=checker)
    hx, hy, hz = params.hole_position
    robot.reset_to_pose((hx, hy, hz - params.hole_depth + START_HEIGHT + lift), P.TOOL_DOWN)
    return robot


def plate_robot(n_substeps: int, checker: FCILimitChecker | None,
                lift: float = 0.0) -> SimulatedPanda:
    """A light scene for comparison (this bench's earlier one): a 20 mm ball tool at the rest
    posture ``START_HEIGHT`` (plus ``lift``) above a box plate, stiff contact (``solref`` 2 ms),
    one 1 ms step."""
    tool, tcp = panda.ball_tool(radius=0.01)

    def plate(spec: mujoco.MjSpec) -> None:
        spec.worldbody.add_geom(name="plate", type=mujoco.mjtGeom.mjGEOM_BOX,
                                size=[0.1, 0.1, 0.01], pos=[0.307, 0.0, PLATE_TOP - 0.01])

    spec = panda.build_scene(tool, tcp, environment=plate, solref=(0.002, 1.0),
                             solimp=(0.95, 0.99, 0.0005, 0.5, 2.0), friction=(0.3, 0.005, 1e-4),
                             timestep=1e-3 / n_substeps)
    robot = SimulatedPanda(spec, seed=0, n_substeps=n_substeps, limit_checker=checker)
    if lift:
        state = robot.read_state()
        robot.reset_to_pose(state.p + [0.0, 0.0, lift], state.q.copy())
    return robot


NEW, OLD = f"{P.NAME} x{P.N_SUBSTEPS}", f"{P.NAME} single-mesh x{P.N_SUBSTEPS}"
COARSE = f"{P.NAME} 12 walls x{P.N_SUBSTEPS}"
SCENES = {
    NEW: (partial(peg_robot, P.PegInHoleParams()), P.N_SUBSTEPS),
    OLD: (partial(peg_robot, P.SINGLE_MESH), P.N_SUBSTEPS),
    COARSE: (partial(peg_robot, P.PegInHoleParams(n_walls=12)), P.N_SUBSTEPS),
    f"{P.NAME} x1": (partial(peg_robot, P.PegInHoleParams()), 1),
    "ball on plate x1": (plate_robot, 1),
}
"""Scene name -> (robot factory ``(n_substeps, checker, lift)``, physics steps per cycle)."""
TARGET_PEG_RATE = 15_000.0  # cycles/s, issue 15: the peg scene pressed (set at 4 sub-steps)


def press_reference(p0: np.ndarray, q0: np.ndarray, n: int,
                    force: float = PRESS_FORCE) -> Reference:
    """Hold ``(p0, q0)``; ``F_d`` ramps (minimum jerk, ``PRESS_RAMP``) to ``force`` downwards.

    The TCP z axis points down (``TOOL_DOWN``) and ``F_d`` is the wrench the environment exerts
    on the tool, so pressing is ``F_d,z = -PRESS_FORCE``: with ``F_ext = 0`` the admittance moves
    the tool along TCP +z, down, until the surface pushes back with ``PRESS_FORCE``.
    """
    t = np.arange(n) * 1e-3
    s = np.clip(t / PRESS_RAMP, 0.0, 1.0)
    w = np.zeros((n, 6))
    w[:, 2] = -force * s**3 * (10 - 15 * s + 6 * s * s)
    return Reference(t=t, positions=np.tile(p0, (n, 1)), quaternions=np.tile(q0, (n, 1)),
                     wrenches=w)


class HeldRobot(Robot):
    """A stand-in robot that costs nothing: it reads one fixed state and ignores commands (to time
    the execution loop alone)."""

    def __init__(self, state: RobotState) -> None:
        self.state = state

    def read_state(self) -> RobotState:
        return self.state

    def command(self, p, q) -> None:
        pass

    def reset(self, joint_pos=None) -> RobotState:
        return self.state


def log_controls(robot: SimulatedPanda, ex: Execution, n: int, out: np.ndarray) -> None:
    """``ex.run(n)`` with ``robot.data.ctrl`` logged after every command into ``out`` (n, nu)."""
    command, ctrl, i = robot.command, robot.data.ctrl, 0

    def logged(p, q) -> None:
        nonlocal i
        command(p, q)
        out[i] = ctrl
        i += 1

    robot.command = logged  # the execution looks the method up every cycle
    try:
        ex.run(n)
    finally:
        del robot.command
    if i != n:
        raise RuntimeError(f"the twin ran {i} of {n} cycles")


def replay(m: mujoco.MjModel, d: mujoco.MjData, start: mujoco.MjData, controls: np.ndarray,
           n_substeps: int) -> float:
    """Bare physics: from ``start``, per cycle set the logged control and ``mj_step`` the
    sub-steps in one call; returns the seconds of the stepping."""
    mujoco.mj_copyData(d, m, start)
    ctrl, step = d.ctrl, mujoco.mj_step
    t = time.thread_time()
    for row in controls:
        ctrl[:] = row
        step(m, d, n_substeps)
    return time.thread_time() - t


def paired_times(robot: SimulatedPanda, ex: Execution, twin: SimulatedPanda, twin_ex: Execution,
                 n: int, repeats: int, loop: Execution | None = None) -> dict[str, list[float]]:
    """Seconds per run of ``n`` cycles, ``repeats`` runs, of the loops on the same states:

    - ``full``: ``ex.run(n)``;
    - ``bare``: :func:`replay` of those cycles' physics from ``robot``'s state at the run's
      start, with the controls ``full`` sent (logged on ``twin``, built and pressed like
      ``robot`` and run alongside it untimed: both are checked bit for bit, and so is the
      replay's end state against ``full``'s);
    - ``arm``: the same replay with contacts disabled (the arm's own physics);
    - ``loop`` (with ``loop``, an execution on a stand-in robot): the execution loop alone.

    Within a run the loops follow each other, so a busy spell on the shared machine hits the
    loops of one run alike; the attribution ``full - bare - loop`` is taken within a run."""
    m, d = robot.model, robot.data
    n_sub = robot.n_substeps
    start, d_bare = mujoco.MjData(m), mujoco.MjData(m)
    controls = np.empty((n, m.nu))
    no_contact = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    times: dict[str, list[float]] = {"full": [], "bare": [], "arm": []}
    if loop is not None:
        times["loop"] = []
    for _ in range(repeats):
        mujoco.mj_copyData(start, m, d)
        t = time.thread_time()
        ex.run(n)
        times["full"].append(time.thread_time() - t)
        log_controls(twin, twin_ex, n, controls)
        if not (np.array_equal(twin.data.qpos, d.qpos) and np.array_equal(twin.data.qvel, d.qvel)):
            raise RuntimeError("the twin robot diverged from the timed one")
        times["bare"].append(replay(m, d_bare, start, controls, n_sub))
        if not (np.array_equal(d_bare.qpos, d.qpos) and np.array_equal(d_bare.qvel, d.qvel)):
            raise RuntimeError("the bare replay did not run the full stack's physics states")
        flags = m.opt.disableflags
        m.opt.disableflags = flags | no_contact
        try:
            times["arm"].append(replay(m, d_bare, start, controls, n_sub))
        finally:
            m.opt.disableflags = flags
        if loop is not None:
            t = time.thread_time()
            loop.run(n)
            times["loop"].append(time.thread_time() - t)
    return times


def free_rates(name: str, n: int, repeats: int, limits: bool) -> dict[str, float]:
    """Cycles/s of the full stack and of the bare physics (the same states) with the tool
    ``FREE_LIFT`` above the press's start, held there without force (no contact: checked)."""
    factory, n_substeps = SCENES[name]

    def held() -> tuple[SimulatedPanda, Execution]:
        robot = factory(n_substeps, FCILimitChecker() if limits else None, lift=FREE_LIFT)
        state = robot.read_state()
        ref = press_reference(state.p.copy(), state.q.copy(), (repeats + 2) * n, force=0.0)
        ex = Execution(robot, ref, P.STIFFNESS, termination=P.TERMINATION, wrench_cutoff=50.0)
        ex.run(n)
        return robot, ex

    (robot, ex), (twin, twin_ex) = held(), held()
    times = paired_times(robot, ex, twin, twin_ex, n, repeats)
    state = robot.read_state()
    if ex.done or state.error is not None or robot.data.ncon:
        raise RuntimeError(f"free space was not free: {robot.data.ncon} contacts, {ex.outcome}, "
                           f"{state.error}")
    return {k: n / min(v) for k, v in times.items()}


def pressed(name: str, n: int, repeats: int, limits: bool) -> tuple[SimulatedPanda, Execution]:
    """The scene's robot pressing (the press ramped and settled, and ``n`` cycles more to warm
    the caches) under its execution, which has cycles left for ``repeats + 1`` timed runs."""
    factory, n_substeps = SCENES[name]
    robot = factory(n_substeps, FCILimitChecker() if limits else None)
    state = robot.read_state()
    ref = press_reference(state.p.copy(), state.q.copy(), PRESS_CYCLES + (repeats + 2) * n)
    # a 50 Hz controller low-pass: this bench times a steady press, and without one the press's
    # first touch can already stop the robot (what the sensitivity sweep reports, not timed here)
    ex = Execution(robot, ref, P.STIFFNESS, termination=P.TERMINATION, wrench_cutoff=50.0)
    ex.run(PRESS_CYCLES)
    ex.run(n)
    if ex.done:
        raise RuntimeError(f"the press ended before the timing: {ex.outcome.value}: {ex.reason}")
    return robot, ex


def bench_scene(name: str, n: int, repeats: int, limits: bool) -> dict:
    n_substeps = SCENES[name][1]
    free = free_rates(name, n, repeats, limits)
    robot, ex = pressed(name, n, repeats, limits)
    twin, twin_ex = pressed(name, n, repeats, limits)  # the same press: logs the controls
    state = robot.read_state()
    d = robot.data
    pressed_state = {
        "error": state.error,
        "contacts": int(d.ncon),
        "pressed_mm": round(1e3 * float(ex.reference.positions[0, 2] - state.p[2]), 3),
        "force_N": round(float(-state.wrench[2]), 2),
    }
    ex_alone = Execution(HeldRobot(state.copy()), ex.reference, P.STIFFNESS,
                         termination=P.TERMINATION)
    times = paired_times(robot, ex, twin, twin_ex, n, repeats, loop=ex_alone)
    if ex.done or state.error is not None:
        raise RuntimeError(f"the press ended during the timing: {ex.outcome}: {state.error}")
    pressed_state["force_after_N"] = round(float(-state.wrench[2]), 2)
    rates = {k: n / min(v) for k, v in times.items()}
    rate_full, rate_bare, rate_loop = rates["full"], rates["bare"], rates["loop"]
    # the robot's part, run by run (full, bare and loop of one run saw the same machine)
    rest = 1e6 / n * (np.array(times["full"]) - times["bare"] - np.array(times["loop"]))
    robot_us = float(np.median(rest))
    return {
        "scene": name,
        "n_substeps": n_substeps,
        **pressed_state,
        "full_cycles_per_s": round(rate_full),
        "robot_cycles_per_s": round(1e6 / robot_us) if robot_us > 0 else None,
        "bare_cycles_per_s": round(rate_bare),
        "bare_mj_step_per_s": round(rate_bare * n_substeps),
        "ratio_full_over_bare": round(rate_bare / rate_full, 2),
        "ratio_full_over_bare_by_run": [round(f / b, 3) for f, b in zip(times["full"],
                                                                        times["bare"],
                                                                        strict=True)],
        "loop_alone_cycles_per_s": round(rate_loop),
        "us_per_cycle": {"full": round(1e6 / rate_full, 2),
                         "physics": round(1e6 / rate_bare, 2),
                         "execution_loop": round(1e6 / rate_loop, 2),
                         "robot_rest": round(robot_us, 2),
                         "robot_rest_min": round(float(rest.min()), 2),
                         "robot_rest_max": round(float(rest.max()), 2)},
        "arm_alone_cycles_per_s": round(rates["arm"]),
        # the full stack if contacts cost nothing: the ceiling of any collision model
        "ceiling_full_cycles_per_s": round(1e6 / (1e6 / rates["arm"] + 1e6 / rate_loop
                                                  + robot_us)),
        "free_full_cycles_per_s": round(free["full"]),
        "free_bare_cycles_per_s": round(free["bare"]),
        "meets_rate": rate_full >= TARGET_RATE,
        "meets_ratio": rate_bare / rate_full <= TARGET_RATIO,
    }


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=5000, help="cycles per timed run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-limits", action="store_true", help="without the FCI limit checks")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    scenes = [bench_scene(name, args.n, args.repeats, not args.no_limits) for name in SCENES]
    out = {"limit_checks": not args.no_limits, "n": args.n,
           "repeats": args.repeats, "target_cycles_per_s": TARGET_RATE,
           "target_ratio": TARGET_RATIO, "scenes": scenes,
           "peg_collision_models": compare(scenes)}
    if args.json:
        print(json.dumps(out))
    else:
        lim = "with" if out["limit_checks"] else "without"
        print(f"tool pressed with {PRESS_FORCE:.0f} N, FCI checks {lim}; "
              f"best of {args.repeats} x {args.n} cycles")
        for s in scenes:
            us = s["us_per_cycle"]
            print(f"\n{s['scene']} ({s['n_substeps']} physics step(s) per cycle): "
                  f"{s['contacts']} contacts, moved {s['pressed_mm']:.2f} mm, "
                  f"F = {s['force_N']:.1f} N "
                  f"(after the timing {s['force_after_N']:.1f} N), error: {s['error']}")
            print(f"  full stack (Execution.run):      {s['full_cycles_per_s']:9,} cycles/s  "
                  f"target >= {TARGET_RATE:,.0f}  {'ok' if s['meets_rate'] else 'MISSED'}")
            print(f"  bare mj_step x {s['n_substeps']}:                {s['bare_cycles_per_s']:9,}"
                  f" cycles/s ({s['bare_mj_step_per_s']:,} mj_step/s)")
            print(f"  cost full / bare:                {s['ratio_full_over_bare']:9.2f}x        "
                  f"target <= {TARGET_RATIO:.0f}x    {'ok' if s['meets_ratio'] else 'MISSED'}")
            print(f"  full / bare, run by run:         "
                  f"{', '.join(f'{x:.2f}' for x in s['ratio_full_over_bare_by_run'])}")
            print(f"  execution loop alone (stand-in): {s['loop_alone_cycles_per_s']:9,} cycles/s")
            print(f"  us per cycle: {us['full']:.2f} = physics {us['physics']:.2f} + execution "
                  f"loop {us['execution_loop']:.2f} + robot (IK, impedance, FCI checks, sensor) "
                  f"{us['robot_rest']:.2f} (median of the runs; {us['robot_rest_min']:.2f} to "
                  f"{us['robot_rest_max']:.2f})")
            print(f"  free space: full stack {s['free_full_cycles_per_s']:9,} cycles/s, bare "
                  f"{s['free_bare_cycles_per_s']:,} cycles/s")
        print_comparison(out["peg_collision_models"])
    return out


def compare(scenes: list[dict]) -> dict:
    """The sectored peg scene against the single mesh: cycles/s of each and new / old."""
    new, old, coarse = (next(s for s in scenes if s["scene"] == k) for k in (NEW, OLD, COARSE))
    out = {}
    for where, prefix in (("free space", "free_"), ("in contact", "")):
        for loop in ("full", "bare"):
            key = f"{prefix}{loop}_cycles_per_s"
            out[f"{where}, {loop}"] = {"sectored": new[key], "single-mesh": old[key],
                                       "ratio": round(new[key] / old[key], 2),
                                       "12 walls": coarse[key],
                                       "12 walls ratio": round(coarse[key] / old[key], 2)}
    out["meets_peg_target"] = new["full_cycles_per_s"] >= TARGET_PEG_RATE
    out["arm_alone_cycles_per_s"] = new["arm_alone_cycles_per_s"]
    out["ceiling_full_cycles_per_s"] = new["ceiling_full_cycles_per_s"]
    return out


def print_comparison(c: dict) -> None:
    print(f"\n{P.NAME}, sectored collision model (default) against single-mesh (before issue 15), "
          f"cycles/s, {P.N_SUBSTEPS} sub-steps:")
    for key, v in c.items():
        if isinstance(v, dict):
            print(f"  {key + ':':20s} sectored {v['sectored']:9,}  single-mesh "
                  f"{v['single-mesh']:9,}  ratio {v['ratio']:5.2f}x   (12 walls "
                  f"{v['12 walls']:9,}, {v['12 walls ratio']:5.2f}x)")
    print(f"  target (issue 15): full stack in contact >= {TARGET_PEG_RATE:,.0f}  "
          f"{'ok' if c['meets_peg_target'] else 'MISSED'}")
    print(f"  the arm alone (contacts disabled, same state): bare {c['arm_alone_cycles_per_s']:,} "
          f"cycles/s; the full stack if contacts cost nothing: {c['ceiling_full_cycles_per_s']:,}"
          f" cycles/s, the most any collision model could reach at {P.N_SUBSTEPS} sub-steps here")


if __name__ == "__main__":
    result = main(sys.argv[1:])
    sys.exit(0 if all(s["meets_rate"] and s["meets_ratio"] for s in result["scenes"])
             and result["peg_collision_models"]["meets_peg_target"] else 1)
