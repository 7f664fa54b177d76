"""Bench: one control cycle of a pressed peg-in-hole trial, part by part, beside bare ``mj_step``.

Run from the repository root:  python bench/profile_cycle.py [--n 3000] [--repeats 5] [--json]
(about 40 s). The scene is ``bench/control_loop.py``'s default peg scene (sectored collision
model, 24 walls, 4 sub-steps of 0.25 ms, FCI limit checks on), pressed with 10 N as there.

Two identical robots (built and pressed alike: their states are compared bit for bit) run the
same cycles, chunk by chunk (``repeats`` chunks of ``n`` cycles each):

- ``full``: ``Execution.run(n)`` on robot A, untouched, timed as a whole.
- ``profiled``: robot B runs the same cycles through the same compiled kernels in the same order
  as ``Execution.run`` and ``SimulatedPanda.command`` do, with ``time.perf_counter`` between the
  parts (execution kernel, command path, IK + joint impedance, FCI checks, physics, sensor model),
  and MuJoCo's own timers (``MjData.timer``) splitting the physics. Its controls are logged.
  After each chunk A and B must be bit-identical (else the bench stops): the profile is of the
  cycles ``full`` ran.
- ``bare``: ``mj_step(m, d, 4)`` per cycle from a copy of A's state at the chunk's start, with
  the logged controls set each cycle: the same physics states as ``full`` (checked bit for bit
  at the chunk's end), nothing else.
- ``bare held``: the same from the same start with the chunk's first control held (what
  ``bench/control_loop.py`` timed as ``bare`` before: the arm then settles and the contact solver
  converges from its warm start in fewer iterations, so its physics is cheaper than the
  trial's).
- ``full, sensors in every sub-step``: robot C, a third twin, as the simulated Panda was before
  its sensors ran in the last sub-step only (:class:`EverySubstep`): what that cut gained.
- ``full, facing wedge-wall pairs only``: robot D, a fourth twin, with the collision pairs that
  cannot touch filtered out (:func:`facing_pairs_only`): measured, not part of the scene.
- ``loop``: ``Execution.run`` on a stand-in robot that costs nothing (the execution loop alone).

Each figure is the best chunk (the machine is shared); the loops take turns within a chunk. The
loops are timed in this thread's CPU time (``time.thread_time``), the parts of the profiled
cycle with ``time.perf_counter`` (each part is short; the best chunk is the least disturbed).

Last, the sensor cut in the adhesive-strip scene (80 bodies, where MuJoCo's post-constraint
force pass that the F/T sensor needs costs more): its sub-steps as the simulated Panda runs
them, against the sensors in every sub-step, from the same state at rest (no contact).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import control_loop as CL  # the bench's scenes, press and stand-in robot

from contact_skills.runtime import execution as EX
from contact_skills.sim import arm_kernels as AK
from contact_skills.sim import mujoco_panda as MP

PARTS = ("execution kernel", "command path", "IK + joint impedance", "FCI checks",
         "physics", "sensor model", "profiler's own logging (not in full)")
T = mujoco.mjtTimer
MJ_PARTS = {  # MuJoCo's timers, in the order of a step
    "kinematics": T.mjTIMER_POS_KINEMATICS, "inertia": T.mjTIMER_POS_INERTIA,
    "collision broad-phase": T.mjTIMER_COL_BROAD, "collision narrow-phase": T.mjTIMER_COL_NARROW,
    "make constraints": T.mjTIMER_POS_MAKE, "project constraints": T.mjTIMER_POS_PROJECT,
    "velocity": T.mjTIMER_VELOCITY, "actuation": T.mjTIMER_ACTUATION,
    "constraint solve": T.mjTIMER_CONSTRAINT, "integration": T.mjTIMER_ADVANCE,
}
MJ_STAGES = (T.mjTIMER_POSITION, T.mjTIMER_VELOCITY, T.mjTIMER_ACTUATION, T.mjTIMER_CONSTRAINT,
             T.mjTIMER_ADVANCE)
"""Top-level stages: the physics time not in them is "other" (acceleration, sensors, checks)."""


def _clear_timers(d: mujoco.MjData) -> None:
    for i in range(int(T.mjNTIMER)):
        d.timer[i].duration = 0.0
        d.timer[i].number = 0


_TIMER_IDS = [int(t) for t in (*MJ_PARTS.values(), *MJ_STAGES)]


def profiled_run(robot: MP.SimulatedPanda, ex: EX.Execution, n: int, ctrl_log: np.ndarray,
                 parts: np.ndarray, timers: np.ndarray) -> dict:
    """``ex.run(n)`` for ``ex``'s ``robot``, part by part: writes the seconds of each of
    :data:`PARTS` per cycle into ``parts`` (n, len(PARTS)) and MuJoCo's timers (:data:`MJ_PARTS`
    then :data:`MJ_STAGES`, cumulative) after each cycle into ``timers``, logs ``data.ctrl`` per
    cycle into ``ctrl_log``, and returns per-cycle means of the contacts, constraint rows and
    solver iterations (last sub-step).

    Mirrors ``Execution.run`` (no stiffness source, the robot never behind) and
    ``SimulatedPanda.command`` / ``_cycle`` (mode 0, no error); the caller checks the result
    against the real ones bit for bit."""
    m, d = robot.model, robot.data
    b, c = robot._b, robot._c
    qpos, qvel, mpos, mvel, bias, ctrl = (robot._qpos, robot._qvel, robot._mpos, robot._mvel,
                                          robot._bias, robot._ctrl)
    path, check = robot._path, robot._check
    p_c_r, q_c_r, q_d, wrench = robot._p_c, robot._q_c, robot.q_d, robot._wrench
    ref, rec, v = ex._ref, ex._rec, ex._v
    ctrl_state, gains = ex.controller.buffers
    limiter, wrench_filter = ex.limiter.buffer, ex.wrench_filter.state
    p_c, q_c = v[EX._V_PC:EX._V_QC], v[EX._V_QC:EX._V_ZETA]
    state = robot.read_state()
    cycle, pre, step1, substeps = EX._cycle, AK.joint_impedance, mujoco.mj_step1, robot._substeps
    clock = time.perf_counter
    ncon = nefc = niter = 0
    k = ex.k
    for i in range(n):
        t0 = clock()
        code = cycle(k, state.p, state.q, state.wrench, ref, rec, v, ctrl_state, gains, limiter,
                     wrench_filter)
        t1 = clock()
        if code != 0:
            raise RuntimeError("the press ended during the profile")
        k += 1
        path(p_c, q_c)
        t2 = clock()
        pre(b, c, qpos, qvel, mpos, mvel, bias, ctrl, 0)
        t3 = clock()
        if check is not None and check(p_c_r, q_c_r, q_d, wrench) is not None:
            raise RuntimeError("an FCI limit stopped the press during the profile")
        t4 = clock()
        substeps()
        step1(m, d)
        t5 = clock()
        robot._measure()
        t6 = clock()
        robot._k += 1
        state.time = robot._k * MP.DT
        ctrl_log[i] = d.ctrl
        timer = d.timer
        timers[i] = [timer[j].duration for j in _TIMER_IDS]
        ncon += d.ncon
        nefc += d.nefc
        niter += int(d.solver_niter[: max(1, d.nisland)].sum())
        t7 = clock()
        parts[i] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5, t7 - t6)
    ex.k, ex._t_last = k, state.time
    return {"contacts": ncon / n, "constraint_rows": nefc / n, "solver_iterations": niter / n}


class EverySubstep(MP.SimulatedPanda):
    """The simulated Panda as before this profile's cut: MuJoCo's sensors computed in every
    sub-step (four ``mj_step`` calls' worth), not only in the last one, whose reading is used."""

    def _substeps(self) -> None:
        mujoco.mj_step2(self.model, self.data)
        for _ in range(self.n_substeps - 1):
            mujoco.mj_step(self.model, self.data)


def facing_pairs_only(m: mujoco.MjModel, n_walls: int = 24) -> None:
    """A cut this bench measures but the scene does not make (``tasks/peg_in_hole.py``'s to
    decide): each peg wedge collides only with the wall it faces and that wall's two neighbours
    (the wedge index runs the other way round from the wall index: the tool points down), by
    one collision bit per wedge; the disc and plate keep their bit. In the hole, with the peg
    within about 2.5 mm of its axis, no other wedge-wall pair can touch; ``--json`` tells whether
    this run's states stayed bit-identical."""
    wedges = {m.geom(f"peg_wedge{i}").id: i for i in range(n_walls)}
    walls = {m.geom(f"wall{j}").id: j for j in range(n_walls)}
    used = int(np.bitwise_or.reduce(m.geom_contype | m.geom_conaffinity))
    shift = used.bit_length()
    if shift + n_walls > 31:
        raise RuntimeError("not enough collision bits")
    for g, i in wedges.items():
        m.geom_contype[g] = 1 << (i + shift)
    for g, j in walls.items():
        m.geom_conaffinity[g] = sum(1 << ((-j + k) % n_walls + shift) for k in (-1, 0, 1))
    for body in range(m.nbody):  # the broad-phase filters bodies on the union of their geoms'
        geoms = np.flatnonzero(m.geom_bodyid == body)
        m.body_contype[body] = int(np.bitwise_or.reduce(m.geom_contype[geoms], initial=0))
        m.body_conaffinity[body] = int(np.bitwise_or.reduce(m.geom_conaffinity[geoms],
                                                            initial=0))


def _keep(best: dict, runs: dict, key: str, seconds: float) -> None:
    best[key] = min(best[key], seconds)
    runs[key].append(seconds)


def _paired_us(runs: dict, slower: str, faster: str, n: int) -> float:
    """Median over the chunks of ``slower - faster`` (us per cycle): the two ran back to back
    on the same cycles, so a busy spell hits both."""
    return round(1e6 / n * float(np.median(np.subtract(runs[slower], runs[faster]))), 2)


def _same(a: MP.SimulatedPanda, b: MP.SimulatedPanda) -> bool:
    return (all(np.array_equal(getattr(a.data, f), getattr(b.data, f))
                for f in ("qpos", "qvel", "qacc_warmstart", "ctrl", "sensordata"))
            and np.array_equal(a._b, b._b))


def bench(n: int, repeats: int, scene: str = CL.NEW) -> dict:
    n_sub = CL.SCENES[scene][1]
    robot_a, ex_a = CL.pressed(scene, n, repeats, True)
    robot_b, ex_b = CL.pressed(scene, n, repeats, True)
    robot_c, ex_c = CL.pressed(scene, n, repeats, True)
    robot_c.__class__ = EverySubstep
    robot_d, ex_d = CL.pressed(scene, n, repeats, True)
    facing_pairs_only(robot_d.model)
    facing_same = True
    if not (_same(robot_a, robot_b) and _same(robot_a, robot_c)):
        raise RuntimeError("the robots differ before the profile")
    m, da = robot_a.model, robot_a.data
    db = robot_b.data
    start, d_bare = mujoco.MjData(m), mujoco.MjData(m)
    ex_loop = EX.Execution(CL.HeldRobot(robot_a.read_state().copy()), ex_a.reference,
                           CL.P.STIFFNESS, termination=CL.P.TERMINATION)
    ctrl_log = np.empty((n, m.nu))
    best = dict.fromkeys(("full", "full, sensors in every sub-step",
                          "full, facing wedge-wall pairs only (not committed)", "profiled",
                          "bare", "bare held", "bare held, no contacts",
                          "loop"), np.inf)
    runs: dict[str, list[float]] = {k: [] for k in best}
    parts = np.zeros((repeats, n, len(PARTS)))
    timers = np.zeros((repeats, n, len(_TIMER_IDS)))
    stats: dict = {}
    no_contact = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    clock = time.thread_time  # CPU time: not the time the shared machine gives to others
    for rep in range(repeats):
        mujoco.mj_copyData(start, m, da)
        t = clock()
        ex_a.run(n)
        _keep(best, runs, "full", clock() - t)
        t = clock()
        ex_c.run(n)
        _keep(best, runs, "full, sensors in every sub-step", clock() - t)
        t = clock()
        ex_d.run(n)
        key = "full, facing wedge-wall pairs only (not committed)"
        _keep(best, runs, key, clock() - t)
        facing_same = facing_same and _same(robot_a, robot_d)

        _clear_timers(db)
        t = clock()
        stats = profiled_run(robot_b, ex_b, n, ctrl_log, parts[rep], timers[rep])
        _keep(best, runs, "profiled", clock() - t)
        if not (_same(robot_a, robot_b) and _same(robot_a, robot_c)) or ex_a.done or ex_b.done:
            raise RuntimeError("the profiled cycles are not the full stack's")

        def bare(held: bool, contacts: bool = True) -> float:
            mujoco.mj_copyData(d_bare, m, start)
            flags = m.opt.disableflags
            if not contacts:
                m.opt.disableflags = flags | no_contact
            ctrl, step = d_bare.ctrl, mujoco.mj_step
            t = clock()
            if held:
                ctrl[:] = ctrl_log[0]
                for _ in range(n):
                    step(m, d_bare, n_sub)
            else:
                for row in ctrl_log:
                    ctrl[:] = row
                    step(m, d_bare, n_sub)
            t = clock() - t
            m.opt.disableflags = flags
            return t

        _keep(best, runs, "bare", bare(False))
        if not (np.array_equal(d_bare.qpos, da.qpos) and np.array_equal(d_bare.qvel, da.qvel)):
            raise RuntimeError("the bare replay did not run the full stack's physics states")
        _keep(best, runs, "bare held", bare(True))
        _keep(best, runs, "bare held, no contacts", bare(True, False))
        mujoco.mj_copyData(d_bare, m, start)
        d_bare.ctrl[:] = ctrl_log[0]
        held_iter = 0
        for _ in range(n):
            mujoco.mj_step(m, d_bare, n_sub)
            held_iter += int(d_bare.solver_niter[: max(1, d_bare.nisland)].sum())
        stats["held_solver_iterations"] = held_iter / n
        t = clock()
        ex_loop.run(n)
        _keep(best, runs, "loop", clock() - t)
    us = {k: 1e6 * v / n for k, v in best.items()}
    # per cycle: the parts' and MuJoCo's timers' medians over all profiled cycles (a cycle that
    # the shared machine interrupted is an outlier, not a sum)
    part_us = 1e6 * np.median(parts.reshape(-1, len(PARTS)), axis=0)
    per_cycle = np.diff(timers, axis=1, prepend=0.0)[:, 1:].reshape(-1, len(_TIMER_IDS))
    mj = 1e6 * per_cycle[:, :len(MJ_PARTS)]
    other = 1e6 * parts[:, 1:, PARTS.index("physics")].ravel() - 1e6 * per_cycle[
        :, len(MJ_PARTS):].sum(axis=1)
    return {
        "scene": scene, "n_substeps": n_sub, "n": n, "repeats": repeats,
        **{k: round(v, 2) for k, v in stats.items()},
        "force_N": round(float(-robot_a.read_state().wrench[2]), 2),
        "cycles_per_s": {k: round(1e6 / v) for k, v in us.items()},
        "us_per_cycle": {k: round(v, 2) for k, v in us.items()},
        "full_over_bare": round(us["full"] / us["bare"], 3),
        "cut_gain_us": _paired_us(runs, "full, sensors in every sub-step", "full", n),
        "facing_pairs_gain_us": _paired_us(
            runs, "full", "full, facing wedge-wall pairs only (not committed)", n),
        "facing_pairs_bit_identical": facing_same,
        "full_minus_bare_us": round(us["full"] - us["bare"], 2),
        "full_minus_bare_paired_us": _paired_us(runs, "full", "bare", n),
        "bare_held_over_bare": round(us["bare held"] / us["bare"], 3),
        "parts_us": {p: round(float(t), 2) for p, t in zip(PARTS, part_us, strict=True)},
        "physics_parts_us": {**{p: round(float(t), 2) for p, t in zip(MJ_PARTS, np.median(
                                 mj, axis=0), strict=True)},
                             "other (acceleration, sensors, checks, calls)":
                                 round(float(np.median(other)), 2)},
    }


def strip_sensor_cut(n: int, repeats: int) -> dict:
    """CPU us per cycle of the strip scene's four sub-steps (at rest, the arm held by its
    actuators' last command): sensors in the last sub-step only, as the simulated Panda runs
    them, against every sub-step; bit-identical (checked)."""
    from contact_skills.runtime import get_task

    task = get_task("adhesive-strip")
    model = type(task).spec_fn(task.params, None, (0.0, 0.0, 0.0)).compile()
    robot = MP.SimulatedPanda(model, n_substeps=task.n_substeps)
    m, d = robot.model, robot.data
    start = mujoco.MjData(m)
    mujoco.mj_copyData(start, m, d)
    every = EverySubstep.__new__(EverySubstep)
    every.model, every.data, every.n_substeps = m, d, robot.n_substeps
    best = {"last sub-step only": np.inf, "every sub-step": np.inf}
    runs: dict[str, list[float]] = {k: [] for k in best}
    ends = {}
    for _ in range(repeats):
        for name, r in (("last sub-step only", robot), ("every sub-step", every)):
            mujoco.mj_copyData(d, m, start)
            t = time.thread_time()
            for _ in range(n):
                r._substeps()
                mujoco.mj_step1(m, d)
            _keep(best, runs, name, time.thread_time() - t)
            ends[name] = (d.qpos.copy(), d.sensordata.copy())
    same = all(np.array_equal(a, b) for a, b in zip(*ends.values(), strict=True))
    us = {k: round(1e6 * v / n, 2) for k, v in best.items()}
    return {"nbody": int(m.nbody), "us_per_cycle": us, "bit_identical": same,
            "gain_us": _paired_us(runs, "every sub-step", "last sub-step only", n)}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3000, help="cycles per chunk")
    ap.add_argument("--repeats", type=int, default=5, help="chunks (best one reported)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    r = bench(args.n, args.repeats)
    r["strip_sensor_cut"] = strip_sensor_cut(200, 10 * args.repeats)
    if args.json:
        print(json.dumps(r))
        return r
    us, cps = r["us_per_cycle"], r["cycles_per_s"]
    print(f"{r['scene']} pressed ({r['force_N']:.1f} N), {r['n_substeps']} sub-steps, FCI checks "
          f"on; best of {r['repeats']} chunks x {r['n']} cycles; per cycle: {r['contacts']:.2f} "
          f"contacts, {r['constraint_rows']:.1f} constraint rows, {r['solver_iterations']:.2f} "
          f"solver iterations (last sub-step; {r['held_solver_iterations']:.2f} with the command "
          "held)")
    print("\n| loop | cycles/s | us/cycle | / bare |\n| --- | ---: | ---: | ---: |")
    for k in us:
        print(f"| {k} | {cps[k]:,} | {us[k]:.2f} | {us[k] / us['bare']:.2f} |")
    print(f"\nfull - bare (same states): {r['full_minus_bare_us']:.2f} us/cycle (best runs), "
          f"{r['full_minus_bare_paired_us']:.2f} (median of the chunks' differences); the cut "
          f"(sensors in the last sub-step only) gained {r['cut_gain_us']:.2f} us/cycle; facing "
          f"wedge-wall pairs only would gain {r['facing_pairs_gain_us']:.2f} us/cycle (medians of "
          f"the chunks' differences), states "
          f"bit-identical: {r['facing_pairs_bit_identical']}")
    print("\n| part of the profiled cycle (median cycle) | us |\n| --- | ---: |")
    for k, v in r["parts_us"].items():
        print(f"| {k} | {v:.2f} |")
    print(f"| sum | {sum(r['parts_us'].values()):.2f} |")
    print("\n| physics part (MuJoCo's timers, median cycle) | us |\n| --- | ---: |")
    for k, v in r["physics_parts_us"].items():
        print(f"| {k} | {v:.2f} |")
    c = r["strip_sensor_cut"]
    print(f"\nadhesive-strip scene ({c['nbody']} bodies), its sub-steps per cycle at rest, CPU us: "
          + ", ".join(f"{k} {v:.2f}" for k, v in c["us_per_cycle"].items())
          + f" (best of {10 * r['repeats']} runs x 200 cycles); gain {c['gain_us']:.2f} us/cycle "
          f"(median of the runs' differences), bit-identical: {c['bit_identical']}")
    return r


if __name__ == "__main__":
    main(sys.argv[1:])
