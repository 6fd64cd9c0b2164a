"""Team lift (issue 22): n quadrotors carry one point load on taut cables.

* :mod:`slungload_gym.team.model`: the equations of motion, the tensions' linear system, one
  control period (RK4, then the momentum-keeping projection onto the n-cable manifold), on
  Python floats, numpy rows and torch tensors alike.
"""

from __future__ import annotations

__all__: list[str] = []
