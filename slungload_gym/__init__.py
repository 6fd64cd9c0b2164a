"""slungload_gym: Gymnasium environments for a quadrotor lifting a cable-suspended load.

Importing the package registers (each with a native ``vector_entry_point``):

=====================================  ========  ==================
id                                     task      max_episode_steps
=====================================  ========  ==================
``slungload_gym/SlungLoad-v1``         hover     500 (10 s)
``slungload_gym/SlungLoadSquare-v1``   square    3000 (60 s)
``slungload_gym/SlungLoadCircle-v1``   circle    1500 (30 s)
``slungload_gym/SlungLoadVelocity-v1`` velocity  1000 (20 s)
=====================================  ========  ==================

and the same four as ``-v2`` (``episode_draws="counter"``: episodes and random kicks drawn by
Philox4x32-10, identical across engines and N; v1 keeps the legacy ``np_random`` stream, which
reproduces the shipped checkpoints).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from .control import PaperController, PaperGains
from .config import TERMINATION_CODES, TERMINATION_REASONS, termination_name
from .dynamics import SlungLoadParams
from .env import OBSERVATION_SLICES, OBSERVATION_SLICES_LAG, SlungLoadEnv, split_observation
from .vector_env import SlungLoadVectorEnv

# The package version, in one place: pyproject.toml reads it ([tool.setuptools.dynamic]), so
# importlib.metadata.version("slungload-gym") and `slungload --version` give the same string.
__version__ = "0.1.0"

__all__ = [
    "SlungLoadEnv",
    "SlungLoadVectorEnv",
    "SlungLoadParams",
    "PaperGains",
    "PaperController",
    "OBSERVATION_SLICES",
    "OBSERVATION_SLICES_LAG",
    "split_observation",
    "ENV_IDS",
    "TERMINATION_REASONS",
    "TERMINATION_CODES",
    "termination_name",
    "TEAM_ENV_ID",
]

# id -> (task, max_episode_steps). v1 draws its episodes from np_random (the legacy stream the
# shipped checkpoints were trained and evaluated on); v2 from Philox (counter-based: identical
# across engines and N, a vector env's sub-env i equal to a single env seeded s + i).
ENV_IDS = {
    "slungload_gym/SlungLoad-v1": ("hover", 500),
    "slungload_gym/SlungLoadSquare-v1": ("square", 3000),
    "slungload_gym/SlungLoadCircle-v1": ("circle", 1500),
    "slungload_gym/SlungLoadVelocity-v1": ("velocity", 1000),
    "slungload_gym/SlungLoad-v2": ("hover", 500),
    "slungload_gym/SlungLoadSquare-v2": ("square", 3000),
    "slungload_gym/SlungLoadCircle-v2": ("circle", 1500),
    "slungload_gym/SlungLoadVelocity-v2": ("velocity", 1000),
}
_VERSION_KWARGS = {"v1": {}, "v2": {"episode_draws": "counter"}}

for _env_id, (_task, _steps) in ENV_IDS.items():
    if _env_id not in registry:
        register(
            id=_env_id,
            entry_point="slungload_gym.env:SlungLoadEnv",
            vector_entry_point="slungload_gym.vectorize:make_vector_env",
            max_episode_steps=_steps,
            kwargs={"task": _task, **_VERSION_KWARGS[_env_id.rsplit("-", 1)[1]]},
        )

# Team lift (issue 22): n quadrotors, one load (slungload_gym.team; its vector entry point
# builds the numpy or the torch team engine).
TEAM_ENV_ID = "slungload_gym/SlungLoadTeam-v0"
if TEAM_ENV_ID not in registry:
    register(id=TEAM_ENV_ID, entry_point="slungload_gym.team.env:SlungLoadTeamEnv",
             vector_entry_point="slungload_gym.team.vector_env:make_team_vector_env", max_episode_steps=500)
