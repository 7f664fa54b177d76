"""Contact DMPs: position, quaternion and wrench primitives on one phase (paper eqs. 9-19).

``from contact_skills.dmp import ContactDMP, Reference``::

    dmp = ContactDMP.fit(demo, n_basis=1000)
    ref = dmp.rollout(dt=1e-3)                      # ref.t, .positions, .quaternions, .wrenches
    ref = dmp.rollout(goal=(p, q), tau=1.2 * dmp.tau)
    ref = dmp.rollout(goal=dmp.g + (0.003, 0, 0), settle=True)  # continues until at the goal
    params, arrays = dmp.to_arrays()                # JSON-able dict, weight arrays
    dmp = ContactDMP.from_arrays(params, arrays)

Modules: :mod:`~contact_skills.dmp.basis` (phase, basis, banded solver), :mod:`~.position`,
:mod:`~.orientation`, :mod:`~.wrench`, :mod:`~.contact`.

Time units
----------
``t`` is time in **seconds** from the start of the movement, and ``tau`` is in **seconds**; by
default ``tau`` is the demonstration's duration ``T``. The paper counts ``t`` in control steps with
``tau = 25``; for a 20 s demonstration at 1 kHz that puts the phase at ``exp(-800)`` by the end, so
the centres of eq. 12 underflow and the forcing term of eq. 10 vanishes long before the movement
does. In seconds the DMP no longer depends on the sample rate (a 100 Hz demonstration rolls out at
1 kHz), and with ``tau = T`` the phase always ends at ``z(T) = exp(-alpha_z)`` (0.37 for the paper's
``alpha_z = 1``), so the width-to-spacing ratio of the Gaussians, and with it the conditioning of
eq. 16, is the same for every demonstration. (The paper's number read in seconds, ``tau = 25``,
gives ``z(T) = 0.45`` for a 20 s demonstration, nearly the same; pass ``tau=25.0`` to use it.) A
rollout with another ``tau`` lasts ``T tau' / tau``: ``tau`` is the temporal scaling of eq. 9.

Goal scaling
------------
``g - x_0`` (eq. 10) and ``D_o`` (eq. 18) are used only on axes where the net motion is a real
fraction of the excursion; an axis that returns to its start (the peg goes down and back up) uses
unit scaling instead of dividing by a near-zero offset. See :mod:`contact_skills.dmp.position`.

Convergence
-----------
With ``tau = T`` the phase is still ``exp(-alpha_z)`` when the movement ends, so the forcing term of
eqs. 10 and 18 is fully active there, and the attractor of eq. 9 (time constant
``tau / sqrt(alpha beta)``, a third of the movement with the paper's gains) has not caught up with a
changed goal, a changed start or hand-edited weights. Making the phase decay faster (a larger
``alpha_z``) would move the basis centres of eq. 12 and change the fit and the reproduction inside
the movement; a gate that reaches zero *inside* the movement would make a demonstration that ends
while moving impossible to reproduce (its forcing term is not zero at the end). The DMP therefore
keeps the paper's eqs. 9-19 unchanged on the movement ``0 <= t <= T'`` (``T' = T tau' / tau``, the
rollout's duration) and defines what the paper leaves undefined, the time after it:

* the phase is held at ``z(T')``, so the basis is never evaluated beyond the last centre, where the
  last, one-sidedly constrained weight would take over (the limit of the phase stopping of
  Ijspeert et al. 2013, "Dynamical movement primitives: learning attractor models for motor
  behaviors", with the phase stopped completely);
* the forcing term is multiplied by a gate (:func:`~contact_skills.dmp.basis.forcing_gate`) that
  fades it from its value at the end to exactly zero over
  :data:`~contact_skills.dmp.basis.GATE_WIDTH` ``tau`` with continuous acceleration and jerk;
* from then on eqs. 9 and 17 are bare spring-damper attractors, critically damped with
  ``beta = alpha / 4``, and converge to the goal whatever the weights, the basis count, the goal or
  the start (for orientation: from anywhere less than 180 degrees from the goal);
* the wrench of eq. 19, a function of the phase only, holds its value at the end.

``rollout(settle=False)``, the default, returns the movement only, sample for sample the paper's
execution and the reference the rest of the package was built on; ``rollout(settle=True)`` continues
on the same time grid until position and orientation are within a tolerance of the goal, with a hard
cap (:meth:`ContactDMP.rollout`). The fit is unchanged by the gate (it is 1 on every demonstrated
sample); its end condition carries the demonstrated end velocity and acceleration on instead of
stopping at once (:mod:`contact_skills.dmp.position`), so a demonstration that ends while moving is
reproduced up to its end and then brought back to the goal by the attractor.
"""

from contact_skills.dmp.contact import ContactDMP, Reference

__all__ = ["ContactDMP", "Reference"]
