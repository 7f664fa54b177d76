"""The simulated Panda computes MuJoCo's sensors in the last physics sub-step of a cycle only
(the one whose F/T reading it measures): the same states, bit for bit, as computing them in
every sub-step, in tracking, holding after an error and hand guiding."""

import mujoco
import numpy as np

from contact_skills.sim import panda
from contact_skills.sim.mujoco_panda import SimulatedPanda


class EverySubstep(SimulatedPanda):
    """The sub-steps as before the cut: sensors computed in every one."""

    def _substeps(self) -> None:
        mujoco.mj_step2(self.model, self.data)
        for _ in range(self.n_substeps - 1):
            mujoco.mj_step(self.model, self.data)


def _robot(cls, n_substeps):
    tool, tcp = panda.ball_tool(radius=0.01)

    def plate(spec):
        spec.worldbody.add_geom(name="plate", type=mujoco.mjtGeom.mjGEOM_BOX,
                                size=[0.1, 0.1, 0.01], pos=[0.307, 0.0, 0.5053 - 5e-4 - 0.01])

    spec = panda.build_scene(tool, tcp, environment=plate, timestep=1e-3 / n_substeps)
    return cls(spec, seed=3, n_substeps=n_substeps)


def _drive(robot):
    """Press the ball 4.5 mm into the plate 0.5 mm below it (the ball tool's TCP is at
    z = 0.5053 m at rest, as in bench/control_loop.py), then hand-guide it; every cycle's state."""
    out = []
    p0, q0 = robot.read_state().p.copy(), robot.read_state().q.copy()
    for k in range(300):
        robot.command(p0 - [0.0, 0.0, min(k, 100) * 5e-5], q0)
        s = robot.read_state()
        out.append(np.concatenate([s.p, s.q, s.wrench, s.joint_pos, s.joint_vel, s.twist]))
    for _ in range(50):
        s = robot.hand_guide_step([0.0, 2.0, 0.0, 0.0, 0.0, 0.0])
        out.append(np.concatenate([s.p, s.q, s.wrench, s.joint_pos, s.joint_vel, s.twist]))
    return np.array(out)


def test_sensors_in_the_last_substep_only_change_no_bit():
    for n_substeps in (1, 2, 4):
        cut, every = _robot(SimulatedPanda, n_substeps), _robot(EverySubstep, n_substeps)
        a, b = _drive(cut), _drive(every)
        assert np.array_equal(a, b), n_substeps
        assert np.array_equal(cut.data.sensordata, every.data.sensordata)
        assert cut.model.opt.disableflags == every.model.opt.disableflags == 0


def test_the_press_touches_the_plate():
    robot = _robot(SimulatedPanda, 4)
    trace = _drive(robot)
    assert np.abs(trace[:300, 9]).max() > 1.0  # F_z of the press: contact forces went through
