"""What every layer shares and that depends on nothing of the project's own.

- :mod:`.spatial`: the conventions (units, frames, quaternion order ``[w, x, y, z]``), stated
  once, and the quaternion algebra of the paper (log/exp, eqs. 5-6);
- :mod:`.kernels`: the compiled (numba) quaternion kernels that the hot loops share;
- :mod:`.demonstration`: a recorded demonstration (pose and wrench at 1 kHz);
- :mod:`.examples`: a synthetic peg demonstration for tests and ``contact-skills example``;
- :mod:`.profiles`: smooth motion profiles;
- :mod:`.interruption`: Ctrl-C as a request to stop at the next safe point;
- :mod:`.provenance`: the versions, CPU and commit a result was measured with.
"""
