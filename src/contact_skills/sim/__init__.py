"""The simulated Franka: the MuJoCo model and the robot that runs on it.

- :mod:`.panda`: the Panda (and FR3) model built with ``mujoco.MjSpec`` from published figures;
- :mod:`.mujoco_panda`: :class:`~.mujoco_panda.SimulatedPanda`, the model behind libfranka's
  Cartesian pose interface (its command path and limit checks from :mod:`contact_skills.robot`);
- :mod:`.arm_kernels`: its compiled 1 kHz cycle (kinematics and IK, joint impedance,
  measurement) and the flat buffers it runs on;
- :mod:`.physics`: how MuJoCo integrates a trial (sub-steps, integrator, solver);
- :mod:`.ft_sensor`: the Axia80's signal path (the sensor model);
- :mod:`.dynamics`: the arm's apparent mass at the TCP;
- :mod:`.replay`: a robot that tracks every command exactly (the pre-flight check's; no MuJoCo);
- :mod:`.franka_sim`: franka-sim, the libfranka-protocol simulator the FR3 backend is tested
  against.
"""
