"""The robot boundary, without MuJoCo: what any arm this project drives must offer and obey.

- :mod:`.interface`: :class:`~.interface.Robot` and :class:`~.interface.RobotState`, the one
  boundary the execution loop talks to (a simulated Panda, a real Franka, the replay robot);
- :mod:`.models`: the Panda's and the FR3's published limits and figures;
- :mod:`.limits`: the FCI's limit checks, as libfranka applies them;
- :mod:`.command_path`: libfranka 0.9.2's command path (:mod:`.lowpass_filter`, then
  :mod:`.rate_limiting`);
- :mod:`.loop_timing`: statistics of a real-time loop's cycle times and their thresholds.

The MuJoCo simulation is :mod:`contact_skills.sim`; the real backends are
:mod:`contact_skills.franka`.
"""

from __future__ import annotations

from contact_skills.robot.interface import Robot, RobotState

__all__ = ["Robot", "RobotState"]
