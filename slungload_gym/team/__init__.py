"""Team lift (issue 22): n quadrotors carry one point load on taut cables.

* :mod:`slungload_gym.team.model`: the equations of motion, the tensions' linear system, one
  control period (RK4, then the momentum-keeping projection onto the n-cable manifold), on
  Python floats, numpy rows and torch tensors alike.
* :class:`SlungLoadTeamEnv` (``gym.make("slungload_gym/SlungLoadTeam-v0", num_quads=n, ...)``)
  and :class:`TeamVectorEnv` (``gym.make_vec(..., vectorization_mode="vector_entry_point")``;
  ``backend="torch"`` for the torch engine).
* :func:`parallel_env`: the PettingZoo ``ParallelEnv``, one agent per quadrotor (imports
  pettingzoo, the ``pettingzoo`` extra, when called).
"""

from __future__ import annotations

from typing import Any

from .config import TeamConfig
from .env import SlungLoadTeamEnv
from .vector_env import TeamVectorEnv, make_team_vector_env

__all__ = ["SlungLoadTeamEnv", "TeamVectorEnv", "TeamConfig", "make_team_vector_env", "parallel_env"]


def parallel_env(**kwargs: Any) -> Any:
    """The PettingZoo ``ParallelEnv`` (:class:`slungload_gym.team.parallel.TeamParallelEnv`)."""
    from .parallel import TeamParallelEnv

    return TeamParallelEnv(**kwargs)
