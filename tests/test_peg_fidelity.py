"""The sectored peg-in-hole scene (the default) against the single-mesh scene before it
(:data:`~contact_skills.tasks.peg_in_hole.SINGLE_MESH`): the same clearance, chamfer and contact
stiffness, measured in MuJoCo, not read from the parameters.

Geometry is probed with the real scene: the arm is put (by its own inverse kinematics) so that
the peg tip is at a chosen point, MuJoCo's collision detection runs, and a bisection finds where
contact starts. Penetration is read from MuJoCo's contact ``dist`` with the peg pressed by a hand
at the demonstration's force (15-17 N) and half of it.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from contact_skills.core.spatial import quat_conj, quat_mul, quat_to_rotvec
from contact_skills.sim import panda
from contact_skills.sim.mujoco_panda import SimulatedPanda
from contact_skills.tasks import peg_in_hole as P

SCENES = {"sectored": P.PegInHoleParams(), "single-mesh": P.SINGLE_MESH}
DOWN = np.array(P.TOOL_DOWN)
CLEARANCE = 0.25e-3  # m, a side: (20.5 mm - 20 mm) / 2
TOL = 2e-6  # m, the probe's resolution (bisection to 1e-9 m) plus MuJoCo's collision tolerance


class Probe:
    """The scene with the arm placed kinematically (no dynamics): does the peg touch anything?"""

    def __init__(self, params: P.PegInHoleParams) -> None:
        self.params = params
        self.robot = SimulatedPanda(P.build_spec(params), seed=0, n_substeps=P.N_SUBSTEPS)
        m = self.robot.model
        self.qadr = [int(m.joint(n).qposadr[0]) for n in panda.JOINT_NAMES]
        self.data = mujoco.MjData(m)
        self.q: np.ndarray | None = None

    def touches(self, tip: np.ndarray) -> bool:
        m, d = self.robot.model, self.data
        self.q = self.robot.solve_ik(tip, DOWN, self.q)
        d.qpos[self.qadr] = self.q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        return d.ncon > 0

    def first_contact(self, start, direction, reach: float) -> float:
        """How far (m) the tip moves from ``start`` along ``direction`` before it touches."""
        start, direction = np.asarray(start, float), np.asarray(direction, float)
        assert not self.touches(start) and self.touches(start + reach * direction)
        lo, hi = 0.0, reach
        while hi - lo > 1e-9:
            mid = (lo + hi) / 2
            lo, hi = (lo, mid) if self.touches(start + mid * direction) else (mid, hi)
        return (lo + hi) / 2

    def hole_top(self) -> np.ndarray:
        return np.array(self.params.hole_position, float)


@pytest.fixture(scope="module", params=sorted(SCENES))
def probe(request):
    return Probe(SCENES[request.param])


def horizontal(phi: float) -> np.ndarray:
    return np.array([math.cos(phi), math.sin(phi), 0.0])


def off_wall(phi: float, n_walls: int) -> float:
    """Angle from ``phi`` to the nearest wall normal (walls at multiples of 2 pi / n_walls)."""
    step = 2 * math.pi / n_walls
    return abs((phi + step / 2) % step - step / 2)


PROBE_ANGLES = np.deg2rad([0.0, 7.5, 15.0, 22.5, 30.0, 45.0, 100.0])


def test_clearance_is_a_quarter_millimetre_along_every_wall_normal(probe):
    """The peg's centre moves 0.25 mm towards a wall normal before it touches, and
    ``0.25 / cos(angle to the nearest normal)`` between (module docstring of the task)."""
    n = probe.params.n_walls
    for phi in PROBE_ANGLES:
        got = probe.first_contact(probe.hole_top() + [0, 0, -0.005], horizontal(phi), 5e-4)
        assert got == pytest.approx(CLEARANCE / math.cos(off_wall(phi, n)), abs=TOL), phi
        assert CLEARANCE - TOL < got < CLEARANCE / math.cos(math.pi / 12) + TOL


def test_the_chamfer_is_1_mm_at_45_degrees(probe):
    """Lowered beside the axis by ``delta`` towards a wall, the peg first touches the rim with
    its chamfer when the tip is ``chamfer + clearance - delta`` below the rim (1 mm x 45 deg):
    then, beyond chamfer + clearance, it lands on the rim with its tip face."""
    top = probe.hole_top()
    for phi in np.deg2rad([0.0, 30.0, 210.0]):  # wall normals in both scenes
        for delta in (0.5e-3, 1.0e-3):
            start = top + [0, 0, 0.002] + delta * horizontal(phi)
            depth = probe.first_contact(start, [0, 0, -1], 0.004) - 0.002
            assert depth == pytest.approx(1e-3 + CLEARANCE - delta, abs=TOL), (phi, delta)
        beyond = top + [0, 0, 0.002] + 2e-3 * horizontal(phi)
        on_rim = probe.first_contact(beyond, [0, 0, -1], 0.004)
        assert on_rim == pytest.approx(0.002, abs=TOL)


def test_the_tip_meets_the_hole_bottom_and_the_plate_at_their_height(probe):
    top, d = probe.hole_top(), probe.params.hole_depth
    for beside in (0.0, 0.04):  # in the hole, and on the plate 40 mm away
        got = probe.first_contact(top + [beside, 0, 0.001], [0, 0, -1], d + 0.002)
        assert got == pytest.approx(d + 0.001, abs=TOL)


def test_sectored_and_single_mesh_probe_alike_between_walls():
    """Off the wall normals the two polygons differ: at most 0.009 mm of clearance and, at 1 mm
    off the axis, 0.035 mm of first-touch depth (12 against 24 walls)."""
    new, old = Probe(SCENES["sectored"]), Probe(SCENES["single-mesh"])
    for phi in PROBE_ANGLES:
        a, b = (p.first_contact(p.hole_top() + [0, 0, -0.005], horizontal(phi), 5e-4)
                for p in (new, old))
        assert abs(a - b) < 0.009e-3, phi
        a, b = (p.first_contact(p.hole_top() + [0, 0, 0.002] + 1e-3 * horizontal(phi),
                                [0, 0, -1], 0.004) for p in (new, old))
        assert abs(a - b) < 0.035e-3, phi


def press(params: P.PegInHoleParams, down: float, lateral: float = 0.0,
          depth: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Hold the peg upright by hand (gravity-compensated robot) and push it ``down`` (N) onto
    the hole bottom, or at ``depth`` (m) in the hole ``lateral`` (N) along +x into the wall
    there; after 1.5 s, the contacts' ``dist`` (m, negative: penetration) and the TCP."""
    robot = SimulatedPanda(P.build_spec(params), seed=0, n_substeps=P.N_SUBSTEPS)
    top = np.array(params.hole_position, float)
    hold = top - [0, 0, params.hole_depth - 5e-4 if depth is None else depth]
    state = robot.reset_to_pose(hold, DOWN)
    for _ in range(1500):
        push = np.array([lateral, 0.0]) if lateral else 600.0 * (hold[:2] - state.p[:2])
        f = push - 60.0 * state.twist[:2]
        m = 6.0 * quat_to_rotvec(quat_mul(DOWN, quat_conj(state.q))) - 1.0 * state.twist[3:]
        state = robot.hand_guide_step(np.concatenate([f, [-down], m]), point=state.p)
    assert state.error is None
    d = robot.data
    return np.array([c.dist for c in d.contact[: d.ncon]]), state.p.copy()


@pytest.mark.parametrize("down, lateral", [(8.5, 0.0), (17.0, 0.0), (0.0, 10.0)])
def test_penetration_and_contact_stiffness_are_unchanged(down, lateral):
    """At the demonstration's press (17 N) and half of it on the bottom, and pushed 10 N into
    a wall, the peg penetrates at most 0.05 mm, and the sectored scene within 5 % (1 um) of the
    single-mesh one: the same contact stiffness. The peg ends where the single mesh ends along
    the push (across it friction holds the peg wherever it first stuck)."""
    depth = 0.005 if lateral else None
    (dist_new, p_new), (dist_old, p_old) = (press(SCENES[s], down, lateral, depth)
                                            for s in ("sectored", "single-mesh"))
    pen_new, pen_old = -dist_new.min(), -dist_old.min()
    assert 5e-6 < pen_new < 0.05e-3 and 5e-6 < pen_old < 0.05e-3
    assert pen_new == pytest.approx(pen_old, rel=0.05)
    axis = 0 if lateral else 2
    assert p_new[axis] == pytest.approx(p_old[axis], abs=2e-6)


def test_the_sectored_peg_weighs_what_the_single_mesh_weighs():
    """The wedges and the tip disc are massless: the tool's load (what the F/T compensation
    removes) is the single mesh's, bit for bit."""
    new, old = (P.build_spec(p).compile() for p in (SCENES["sectored"], SCENES["single-mesh"]))
    a, b = new.body("tool").id, old.body("tool").id
    assert new.body_subtreemass[a] == old.body_subtreemass[b]
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
        np.testing.assert_array_equal(getattr(new, field)[a], getattr(old, field)[b])


def test_a_centred_peg_runs_no_wall_test():
    """Why the sectored scene is fast: with the peg centred in the hole, no pair with a wall gets
    past MuJoCo's bounding volumes to the narrow phase (counted with a contact filter, which
    MuJoCo consults right before it), while the single mesh's pairs with most walls do."""
    def wall_pairs(params: P.PegInHoleParams) -> int:
        probe = Probe(params)
        assert not probe.touches(probe.hole_top() + [0, 0, -0.005])
        m, seen = probe.robot.model, []
        walls = {m.geom(f"wall{k}").id for k in range(params.n_walls)}
        mujoco.set_mjcb_contactfilter(lambda m_, d_, g1, g2: seen.append({g1, g2}) or 1)
        try:
            mujoco.mj_collision(m, probe.data)
        finally:
            mujoco.set_mjcb_contactfilter(None)
        return sum(bool(pair & walls) for pair in seen)

    assert wall_pairs(SCENES["sectored"]) == 0
    assert wall_pairs(SCENES["single-mesh"]) > 12


@pytest.mark.parametrize("bad, match", [({"collision": "convex"}, "collision must be"),
                                        ({"n_walls": 2}, "at least 3 walls"),
                                        ({"n_walls": 16}, "dividing 24")])
def test_bad_scene_parameters_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        P.PegInHoleParams(**bad)
