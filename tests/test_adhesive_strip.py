"""Adhesive-strip task: scene physics (the channel's edges, the staged press fit, the profiles),
the demonstration, trials at the paper's stiffness settings, the 1 mm offset, and the judge's
per-segment seating."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest

from contact_skills.dmp import ContactDMP
from contact_skills.runtime import EpisodeRecord, Judgement, Outcome, get_task, start_trial
from contact_skills.runtime.trials import shifted
from contact_skills.sim.mujoco_panda import SimulatedPanda
from contact_skills.tasks import adhesive_strip as A
from contact_skills.tasks.teacher import GuidingPlan, record_demonstration

TASK = A.AdhesiveStrip()
PAR = TASK.params


@pytest.fixture(scope="module")
def demo_and_robot():
    robot = SimulatedPanda(A.build_spec(PAR), seed=0, n_substeps=A.N_SUBSTEPS)
    p0, q0 = A.start_pose(PAR)
    robot.reset_to_pose(p0, q0)
    plan = GuidingPlan.from_waypoints(p0, q0, A.demonstration_waypoints(PAR),
                                      np.random.default_rng(0), arm=A.TEACHER_ARM)
    return record_demonstration(robot, plan, task=A.NAME), robot


@pytest.fixture(scope="module")
def dmp(demo_and_robot):
    return ContactDMP.fit(demo_and_robot[0], 500)  # the paper's count for this task


def _execute(dmp, stiffness, *, seed=1, trial=0, offset=(0.0, 0.0, 0.0), nominal=True):
    """One trial as ``runtime.run_trial`` runs it; returns the record and the judgement."""
    t = start_trial(TASK, dmp, stiffness, seed=seed, trial=trial, offset=offset,
                    nominal=nominal)
    t.execution.run()
    record = t.execution.record()
    verdict = TASK.judge(record, t.robot, t.sample)
    assert isinstance(verdict, Judgement)
    assert t.result().success == verdict.success  # the trial's result is this judgement
    return record, verdict


def test_registered_and_geometry():
    task = get_task("adhesive-strip")
    assert isinstance(task, A.AdhesiveStrip) and task == TASK and PAR == A.AdhesiveStripParams()
    assert (task.name, task.n_substeps, task.stiffness, task.limits, task.termination,
            task.teacher_arm) == (A.NAME, A.N_SUBSTEPS, A.STIFFNESS, A.LIMITS, A.TERMINATION,
                                  A.TEACHER_ARM)
    assert PAR.strip_profile == "channel" and PAR.seated_top == pytest.approx(-0.001)
    assert A.AdhesiveStripParams(strip_profile="flat").seated_top == 0.0
    crown = A.AdhesiveStripParams(strip_profile="crown")
    assert crown.crown_radius == pytest.approx(0.013) and crown.seated_top == 0.001
    assert PAR.n_segments == 17 and PAR.press_fit == pytest.approx(4.0)
    (_, y0), _ = A.centreline(PAR, 0.0)
    (_, y1), t1 = A.centreline(PAR, PAR.channel_length)
    assert y0 < 0 < y1 and t1[1] > 0.9  # main run along base +y
    with pytest.raises(ValueError, match="crown_height"):
        A.AdhesiveStripParams(crown_height=0.006)
    with pytest.raises(ValueError, match="strip_profile must be one of channel, flat, crown"):
        A.AdhesiveStripParams(strip_profile="groove")
    with pytest.raises(ValueError, match="press_fit_stages"):
        A.AdhesiveStripParams(press_fit_stages=0)


def test_stage_resistance_is_the_engaged_depth_law():
    """Each stage resists with the mean over its depth of ``min(1, (e_0 + x) / t)``, checked
    against a numerical mean of the law; one stage is the constant press fit."""
    for n in (2, 3, 4, 7):
        par = A.AdhesiveStripParams(press_fit_stages=n)
        edges = np.linspace(0.0, par.seat_travel, n + 1)
        x = [np.linspace(a, b, 20001) for a, b in itertools.pairwise(edges)]
        law = [np.minimum(1.0, (par.lead_in + xi) / par.tape_thickness).mean() for xi in x]
        np.testing.assert_allclose(par.stage_resistance(), law, rtol=1e-4)
    assert np.all(np.diff(PAR.stage_resistance()) >= 0) and PAR.stage_resistance()[-1] == 1.0
    np.testing.assert_array_equal(A.AdhesiveStripParams(press_fit_stages=1).stage_resistance(),
                                  [1.0])


def test_sample_trial_is_seeded_and_bounded():
    a = A.sample_trial(np.random.default_rng(3))
    assert a == A.sample_trial(np.random.default_rng(3))
    assert a == TASK.sample_trial(np.random.default_rng(3))
    assert 0.10 <= a.friction <= 0.15 and len(a.press_fit) == PAR.n_segments
    assert all(3.2 <= f <= 4.8 for f in a.press_fit)
    n = A.sample_trial(np.random.default_rng(3), nominal=True)
    assert n.fixture_offset == (0.0, 0.0) and set(n.press_fit) == {PAR.press_fit}


def _strip_only(sample=None):
    spec = mujoco.MjSpec()
    spec.option.timestep = 1e-3 / A.N_SUBSTEPS
    A.add_fixture(spec, PAR, sample)
    return spec.compile()


def _depth(m, d, segment):
    """How far ``segment`` is pressed in (m): the sum of its stages."""
    return -sum(d.qpos[m.jnt_qposadr[m.joint(f"strip_seg{segment}_{k}").id]]
                for k in range(PAR.press_fit_stages))


def test_press_fit_gives_stage_by_stage_and_stays_seated():
    """A push moves the stages it exceeds and no further, and a press fit does not spring back:
    below the first stage's resistance nothing moves, between two stages' the segment stops at
    the end of the weaker ones, above ``F_fit`` it seats and stays seated when released."""
    m = _strip_only()
    d = mujoco.MjData(m)
    body = m.body(f"seg3_{PAR.press_fit_stages - 1}").id
    share, step = PAR.stage_resistance(), PAR.seat_travel / PAR.press_fit_stages
    pushes = [(0.9 * share[0], 0.0), (0.5 * (share[0] + share[1]), step),
              (0.5 * (share[1] + share[2]), 2 * step), (1.5, PAR.seat_travel), (0.0, None)]
    for fraction, depth in pushes:
        d.xfrc_applied[body, 2] = -fraction * PAR.press_fit
        mujoco.mj_step(m, d, 2000)
        if depth is not None:
            # the stages' ends are stiff; the channel bottom is a contact, soft over 0.1 mm
            tol = PAR.seat_tolerance if depth == PAR.seat_travel else 2e-5
            assert _depth(m, d, 3) == pytest.approx(depth, abs=tol)
    assert PAR.seat_travel - PAR.seat_tolerance < _depth(m, d, 3) < PAR.seat_travel + 1e-4
    assert all(_depth(m, d, i) == 0.0 for i in range(PAR.n_segments) if i != 3)  # neighbours


def test_strip_touches_only_the_ball():
    for profile in A.PROFILES:
        spec = mujoco.MjSpec()
        A.add_fixture(spec, A.AdhesiveStripParams(strip_profile=profile))
        m = spec.compile()
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        assert d.ncon == 0  # the tape's shapes overlap each other without contacts


def test_tape_shapes_stay_inside_the_channel():
    """No segment's shape reaches past the channel's edges anywhere along the arc (the chord's
    sag is taken off): every corner of every box and ramp lies within half the tape's width of
    the centreline."""
    m = _strip_only()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    worst = 0.0
    for g in range(m.ngeom):
        if not m.geom(g).name.startswith("seg"):
            continue
        size, R = m.geom_size[g], d.geom_xmat[g].reshape(3, 3)
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            half = size
        else:  # a ramp cylinder across the strip: its local z is its axis
            half = np.array([size[0], size[0], size[1]])
        for corner in np.array(np.meshgrid(*[[-1, 1]] * 3)).T.reshape(-1, 3) * half:
            p = d.geom_xpos[g] + R @ corner
            worst = max(worst, abs(A.lateral_deviation(p[None], PAR)[0]))
    assert worst <= PAR.strip_width / 2 + 1e-9


def _ball_on_seated(lateral: float, push_out: float, par=PAR, friction: float = 0.0):
    """A free 10 mm ball on the seated tape at ``lateral`` (m) from the centreline at the middle
    of the arc, pressed down with 10 N and pushed outward (-x) with ``push_out`` (N) for 0.5 s;
    returns its final lateral position (m)."""
    spec = mujoco.MjSpec()
    spec.option.timestep = 1e-3 / A.N_SUBSTEPS
    spec.option.gravity = [0, 0, 0]
    A.add_fixture(spec, par)
    (x, y), _ = A.centreline(par, par.channel_length / 2)
    r = par.ball_diameter / 2
    z = par.surface_height + par.seated_top + r + 1e-4
    ball = spec.worldbody.add_body(name="ball", pos=[x - lateral, y, z])  # -x: toward the edge
    ball.add_freejoint()
    g = ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0], mass=0.05,
                      contype=1, conaffinity=2 | 4, friction=[friction, 0.005, 1e-4])
    g.condim = 3
    m = spec.compile()
    m.geom_friction[:, 0] = friction
    d = mujoco.MjData(m)
    for name in A.segment_joint_names(par):  # the strip pressed home
        d.qpos[m.jnt_qposadr[m.joint(name).id]] = -par.seat_travel / par.press_fit_stages
    b = m.body("ball").id
    d.xfrc_applied[b, :3] = [-push_out, 0.0, -10.0]
    ball_damping = 2.0  # N s/m, to settle the free ball
    for _ in range(2000):
        d.xfrc_applied[b, :3] = [-push_out, 0.0, -10.0] - ball_damping * d.qvel[-6:-3]
        mujoco.mj_step(m, d)
    return x - d.xpos[b][0]


def test_channel_edges_hold_the_ball_until_pushed_past_their_slope():
    """On the seated channel the ball is free within 2 mm of the centreline; at the edge, with
    10 N down and no friction, it stays in below ``tan(asin(3/5))`` = 0.75 of its load sideways
    and climbs out above it: the edge's slope, the geometry of the module docstring."""
    r, recess = PAR.ball_diameter / 2, PAR.channel_recess
    free = PAR.strip_width / 2 - np.sqrt(r * r - (r - recess) ** 2)
    assert free == pytest.approx(0.002)
    assert _ball_on_seated(0.0, 0.0) == pytest.approx(0.0, abs=1e-5)
    assert _ball_on_seated(0.001, 0.0) == pytest.approx(0.001, abs=1e-5)  # no lateral force
    held = _ball_on_seated(free, 0.6 * 10.0)
    assert free - 1e-4 < held < free + 2e-4  # against the edge, still in the channel
    assert _ball_on_seated(free, 0.9 * 10.0) > PAR.strip_width / 2  # out over the land


def test_crown_pushes_the_ball_off_sideways():
    """The earlier crowned profile has a negative lateral stiffness: a ball pressed at 1 mm from
    the apex, with no lateral push and no friction, runs off the strip."""
    crown = A.AdhesiveStripParams(strip_profile="crown")
    assert abs(_ball_on_seated(0.001, 0.0, crown)) > crown.strip_width / 2


def test_demonstration_seats_the_whole_strip(demo_and_robot):
    demo, robot = demo_and_robot
    assert np.all(A.seating(robot, PAR) > 0.99)
    low = demo.positions[:, 2] < PAR.surface_height + 0.004
    assert np.abs(A.lateral_deviation(demo.positions[low], PAR)).max() < PAR.strip_width / 4
    assert demo.wrenches[low, 2].mean() < -PAR.press_fit  # pressed harder than the press fit


def test_termination_force_admits_the_demonstration(demo_and_robot, dmp):
    dev = A.demonstration_force_deviation(demo_and_robot[0], dmp)
    assert 3.0 < dev.max() <= A.TERMINATION.force  # the paper's 3 N would stop the demo itself


def test_judge_reports_seating_per_segment():
    sample = A.sample_trial(np.random.default_rng(0), nominal=True)
    robot = SimulatedPanda(A.build_spec(PAR, sample), seed=0, n_substeps=A.N_SUBSTEPS)
    for k in range(PAR.press_fit_stages):  # segment 2 pressed home, every stage to its end
        j = robot.model.jnt_qposadr[robot.model.joint(f"strip_seg2_{k}").id]
        robot.data.qpos[j] = -PAR.seat_travel / PAR.press_fit_stages
    rec = _record_at([0.5, 0.0, 0.2])
    v = TASK.judge(rec, robot, sample)
    assert v.measurements["seated"] == [i == 2 for i in range(PAR.n_segments)]
    assert v.measurements["seated_fraction"] == pytest.approx(1 / PAR.n_segments)
    assert not v.success and v.reason == "not all segments seated"


def _record_at(p, outcome=Outcome.FINISHED) -> EpisodeRecord:
    p = np.atleast_2d(np.asarray(p, float))
    n = len(p)
    q = np.tile([0, 1.0, 0, 0], (n, 1))
    return EpisodeRecord(t=np.arange(n) * 1e-3, p=p, q=q, wrench=np.zeros((n, 6)),
                         K=np.zeros((n, 6)), p_c=p, q_c=q, outcome=outcome)


class _Scene:
    """A scene view whose segments sit at the given joint positions; remembers what was read."""

    def __init__(self, positions) -> None:
        self.positions, self.asked = np.asarray(positions, float), []

    def joint_positions(self, names):
        self.asked.append(list(names))
        return self.positions.copy()


def test_judge_reads_the_seating_from_the_scene():
    """The record carries only the TCP's motion: the segments' seating comes from the scene
    (any :class:`~contact_skills.runtime.task.SceneView`), joint by joint."""
    sample = A.sample_trial(np.random.default_rng(0), nominal=True)
    stages = PAR.n_segments * PAR.press_fit_stages
    seated = _Scene(np.full(stages, -PAR.seat_travel / PAR.press_fit_stages))
    (x, y), _ = A.centreline(PAR, PAR.channel_length / 2)
    on_strip = _record_at([[x, y, PAR.surface_height + 0.001]] * 3)
    v = TASK.judge(on_strip, seated, sample)
    assert seated.asked == [A.segment_joint_names(PAR)]
    assert v.success and v.reason is None and v.measurements["task_done"]
    assert v.measurements["seated_fraction"] == 1.0 and not v.measurements["off_strip"]
    np.testing.assert_allclose(v.measurements["seating"], 1.0)
    # the same scene after a terminated episode fails, whatever the scene says; the task itself
    # was done
    stopped = TASK.judge(_record_at(on_strip.p, Outcome.TERMINATED), seated, sample)
    assert not stopped.success and stopped.measurements["task_done"]
    # half pressed: not seated
    half = TASK.judge(on_strip,
                      _Scene(np.full(stages, -PAR.seat_travel / 2 / PAR.press_fit_stages)),
                      sample)
    assert not half.success and half.reason == "not all segments seated"
    np.testing.assert_allclose(half.measurements["seating"], 0.5)
    # low beside the strip: off it, and both reasons given
    beside = _record_at([[x + PAR.strip_width, y, PAR.surface_height + 0.001]])
    off = TASK.judge(beside, _Scene(np.zeros(stages)), sample)
    assert off.measurements["off_strip"] and not off.success
    assert off.reason == "off strip, not all segments seated"
    assert off.measurements["max_lateral"] == pytest.approx(PAR.strip_width, rel=1e-3)


def test_offset_moves_the_reference_toward_the_end_clamp(dmp):
    ref = dmp.rollout()
    moved = shifted(ref, (0.0, 1e-3, 0.0))
    np.testing.assert_allclose(moved.positions - ref.positions,
                               np.tile([0, 1e-3, 0], (len(ref), 1)), atol=1e-15)
    (cx, cy), t = A.centreline(PAR, PAR.channel_length - PAR.clamp_length)  # end clamp face
    end = np.argmax(ref.positions[:, 1])
    gap = [np.dot([cx - p[0], cy - p[1]], t) for p in (ref.positions[end], moved.positions[end])]
    assert gap[1] == pytest.approx(gap[0] - 1e-3 * t[1]) and t[1] > 0.9


def test_nominal_trial_at_high_stiffness_succeeds(dmp):
    record, v = _execute(dmp, A.HIGH)
    assert record.outcome is Outcome.FINISHED, record.reason
    assert v.success and v.reason is None and v.measurements["seated_fraction"] == 1.0


@pytest.mark.slow
def test_termination_force_is_its_rule_on_teachers_0_to_4():
    """:data:`~contact_skills.tasks.adhesive_strip.TERMINATION`'s force is the largest deviation
    of teachers 0-4's delivered wrench from their own 500-basis DMPs' F_d, rounded up to the next
    newton (about 40 s)."""
    import math

    from contact_skills.tasks.demos import make_demonstration

    worst = 0.0
    for seed in range(5):
        demo = make_demonstration(TASK, seed)
        worst = max(worst, float(A.demonstration_force_deviation(demo,
                                                                  ContactDMP.fit(demo, 500)).max()))
    assert math.ceil(worst) == A.TERMINATION.force
