"""Real Franka arms through libfranka, and the sensors beside them.

- :mod:`.base`: what the backends share (configuration, reported state, errors, the cycle log);
- :mod:`.backend`: the shared 1 kHz cycle; :mod:`.fr3` (a Franka Research 3 over pylibfranka)
  and :mod:`.panda` (a Panda over panda-python's libfranka 0.9.2) on top of it;
- :mod:`.host`: checks of the real-time host;
- :mod:`.rdt`: the ATI RDT (UDP) client of a network F/T sensor, with a loopback server in
  :mod:`.rdt_server`;
- :mod:`.wrench_source`: where a backend's wrench comes from; :mod:`.wrench_calibration`: the
  calibration of the robot's own wrench estimate;
- :mod:`.guiding`: hand-guiding the arm for a demonstration.
"""
