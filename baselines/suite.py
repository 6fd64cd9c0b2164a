"""The benchmark suite: every evaluation scenario, defined once.

Each :class:`Scenario` names a registered env id, its constructor kwargs, the evaluation reset
seeds and the number of consecutive episodes run after each seeded reset
(``env.reset(seed=s)`` once, then ``episodes − 1`` further ``env.reset()``), so a scenario's
evaluation is one fixed, deterministic set of ``len(seeds) · episodes`` episodes.

``hover-lag`` uses an attitude gain 15 % above the lower end of the reference controller's
stable window, computed from the lag quintic (E7) by
:func:`slungload_gym.analysis.critical_attitude_gain` on first use (never hard-coded): the paper's
controller is stable there, but barely damped.

Seeds: scenario k of the suite (hover, hover-lag, unknown-mass, square, impulse, battery-drain,
circle) resets its :data:`EPISODES` = 100 episodes with seeds (k + 1)·100 000 + 0 … 99, all ≥
:data:`HELD_OUT_SEED_MIN`, so they are disjoint from every training seed ([0, 10 000)) and validation
seed (10 000 + training seed, [10 000, 20 000)) of ``slungload train`` / ``slungload sweep``. ``square`` and
``circle`` start at rest on the reference (their tasks have no random start), so their 100
episodes are identical for a deterministic policy.

``unknown-mass`` samples the true load mass in (0.05, 0.40) kg while the controller (and the
action box) assume m̂ = 0.145 kg. By E8 the integral can only absorb g|m − m̂|/(M + m̂) < σ_i,z,
i.e. |m − m̂| ≲ 0.08 kg; for heavier loads the reference settles low and ξ winds up.

Team scenarios (issue 22, :data:`TEAM_SUITE`): ``SlungLoadTeam-v0`` with its default team, n = 3
paper quadrotors (1.442 kg, 0.9 m cables) in the symmetric 30° formation around the paper's
0.145 kg load. They continue the seed rule: scenario k = 7, 8, 9 (team-hover, team-square,
team-unknown-mass) resets seeds (k + 1)·100 000 + 0 … 99, one seeded episode each.
``team-unknown-mass`` draws the true load mass from the single scenario's range (0.05, 0.40) kg
while the controller and the force boxes assume m̂ = 0.145 kg; three quadrotors give the
integral three times the authority, g|m − m̂|/(Σ M_i + m̂) < σ_i,z, i.e. |m − m̂| ≲ 0.23 kg
(:meth:`slungload_gym.team.control.TeamController.integral_authority`), so loads above ≈ 0.37 kg
are beyond it. The team scenarios live in their own mapping: their observations and actions
have another shape than the single quadrotor's, so no single-quadrotor checkpoint runs on them
and ``SUITE`` (what the shipped checkpoints' tables iterate) stays as it was; :func:`get_scenario`
and ``slungload evaluate --suite`` know both.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

from slungload_gym.control import PaperGains
from slungload_gym.dynamics import SlungLoadParams

__all__ = ["Scenario", "SUITE", "get_scenario", "hover_lag_attitude_gain", "HOVER_LAG_FACTOR",
           "scenario_names", "TEAM_SUITE", "TEAM_UNKNOWN_MASS_RANGE", "EPISODES", "HELD_OUT_SEED_MIN",
           "TRAINING_SEED_RANGE", "VALIDATION_SEED_RANGE"]

HOVER_LAG_FACTOR = 1.15
UNKNOWN_MASS_RANGE = (0.05, 0.40)
TEAM_UNKNOWN_MASS_RANGE = UNKNOWN_MASS_RANGE


@functools.lru_cache(maxsize=None)
def hover_lag_attitude_gain(factor: float = HOVER_LAG_FACTOR) -> float:
    """``factor`` × the reference controller's critical attitude gain (Section VII gains) [1/s]."""
    from slungload_gym.analysis import critical_attitude_gain

    window = critical_attitude_gain(SlungLoadParams(), PaperGains())
    return float(factor * window.lower)


@dataclass(frozen=True)
class Scenario:
    """One evaluation scenario.

    Attributes:
        name: suite key.
        env_id: registered Gymnasium id.
        env_kwargs: kwargs for ``gym.make(env_id, **env_kwargs)`` (read-only mapping).
        seeds: evaluation reset seeds.
        episodes: consecutive episodes after each seeded reset.
        description: one line for tables and docs.
        success_threshold: final load-position error below which an episode counts as a success [m].
        lazy_kwargs: names of kwargs resolved on first use by :meth:`make_kwargs` (e.g. the hover-lag gain).
    """

    name: str
    env_id: str
    env_kwargs: Mapping[str, Any]
    seeds: tuple[int, ...]
    episodes: int
    description: str
    success_threshold: float = 0.1
    lazy_kwargs: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    def __post_init__(self) -> None:
        if not self.seeds or self.episodes < 1:
            raise ValueError(f"scenario {self.name!r} needs ≥ 1 seed and ≥ 1 episode")
        object.__setattr__(self, "env_kwargs", MappingProxyType(dict(self.env_kwargs)))
        object.__setattr__(self, "lazy_kwargs", MappingProxyType(dict(self.lazy_kwargs)))

    def make_kwargs(self) -> dict[str, Any]:
        """The env kwargs with the lazy entries resolved (a fresh dict)."""
        kwargs = dict(self.env_kwargs)
        for key, resolve in self.lazy_kwargs.items():
            kwargs[key] = resolve()
        return kwargs

    def make_env(self, **overrides: Any):
        import gymnasium as gym

        import slungload_gym  # noqa: F401  (registers the ids)

        return gym.make(self.env_id, **{**self.make_kwargs(), **overrides})

    def make_vec_env(self, num_envs: int, **overrides: Any):
        import gymnasium as gym

        import slungload_gym  # noqa: F401

        return gym.make_vec(self.env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                            **{**self.make_kwargs(), **overrides})

    @property
    def num_episodes(self) -> int:
        return len(self.seeds) * self.episodes

    @property
    def is_team(self) -> bool:
        """True for a team scenario (``SlungLoadTeam-v0``: (n, 3) actions, the team observation)."""
        return self.env_id == TEAM

    def episode_plan(self, episodes: int | None = None) -> list[tuple[int, bool]]:
        """(seed, seeded reset?) per evaluation episode: the scenario's seeds, each reset with
        ``reset(seed=s)`` then ``episodes − 1`` unseeded resets; ``episodes=N`` instead gives N
        seeded episodes ``seeds[0], seeds[0] + 1, …``."""
        if episodes is not None:
            if episodes < 1:
                raise ValueError(f"episodes must be ≥ 1, got {episodes}")
            return [(self.seeds[0] + i, True) for i in range(episodes)]
        return [(seed, j == 0) for seed in self.seeds for j in range(self.episodes)]


#: Held-out evaluation episodes per scenario (one seeded reset each).
EPISODES = 100
#: Every suite seed is ≥ this. ``slungload train --seed s`` seeds the training env's generator(s)
#: s … s + n_envs − 1 and the validation env (EvalCallback; ``slungload sweep`` likewise)
#: 10 000 + s, so any training seed s + n_envs ≤ 10 000 keeps both below 20 000.
HELD_OUT_SEED_MIN = 100_000
#: The seed ranges of the training side (half-open): training envs, validation envs.
TRAINING_SEED_RANGE = (0, 10_000)
VALIDATION_SEED_RANGE = (10_000, 20_000)


def _seeds(base: int, count: int) -> tuple[int, ...]:
    return tuple(range(base, base + count))


HOVER = "slungload_gym/SlungLoad-v1"
SQUARE = "slungload_gym/SlungLoadSquare-v1"
CIRCLE = "slungload_gym/SlungLoadCircle-v1"
TEAM = "slungload_gym/SlungLoadTeam-v0"

SUITE: dict[str, Scenario] = {
    s.name: s for s in (
        Scenario("hover", HOVER, {}, _seeds(100_000, EPISODES), 1,
                 "hover at (0,0,0.5) from a random 0.5 m offset and 0.3 rad swing, instant thrust (5)"),
        Scenario("hover-lag", HOVER, {}, _seeds(200_000, EPISODES), 1,
                 f"hover with the attitude loop (21), k̄ = {HOVER_LAG_FACTOR}× the reference's critical gain",
                 lazy_kwargs={"attitude_gain": hover_lag_attitude_gain}),
        Scenario("unknown-mass", HOVER,
                 {"load_mass": UNKNOWN_MASS_RANGE, "nominal_params": SlungLoadParams()},
                 _seeds(300_000, EPISODES), 1,
                 "hover with true load mass ~ U(0.05, 0.40) kg, controller assumes 0.145 kg (E8)"),
        Scenario("square", SQUARE, {}, _seeds(400_000, EPISODES), 1,
                 "Fig. 6 square of waypoints, 10 s each (60 s)", success_threshold=0.1),
        Scenario("impulse", HOVER,
                 {"impulses": ({"time": 8.0, "body": "load", "delta_velocity": (1.0, 0.0, 0.0)},
                               {"time": 18.0, "body": "load", "delta_velocity": (0.0, 1.0, 0.0)},
                               {"time": 28.0, "body": "quad", "delta_velocity": (1.0, 0.0, 0.0)}),
                  "max_episode_steps": 2000},
                 _seeds(500_000, EPISODES), 1,
                 "Fig. 5 kicks: load x at 8 s, load y at 18 s, quad x at 28 s (1 m/s each), 40 s"),
        Scenario("battery-drain", HOVER, {"battery_drain_rate": 0.0015, "max_episode_steps": 1500},
                 _seeds(600_000, EPISODES), 1,
                 "hover for 30 s while thrust efficiency decays as exp(−0.0015 t) (4.4 % at 30 s, inside the integral's reach)",
                 # the integral follows the ramp-like thrust loss with a lag: e_z ≈ g·rate/k_i,z ≈ 0.06 m
                 success_threshold=0.15),
        Scenario("circle", CIRCLE, {}, _seeds(700_000, EPISODES), 1,
                 "track a 1 m radius circle at 0.5 m height (position and velocity reference)",
                 success_threshold=0.3),
    )
}


#: The team scenarios (module docstring): n = 3, the team env's defaults otherwise.
TEAM_SUITE: dict[str, Scenario] = {
    s.name: s for s in (
        Scenario("team-hover", TEAM, {}, _seeds(800_000, EPISODES), 1,
                 "3 quadrotors hover the load at (0,0,0.5) from a random 0.5 m offset and 0.3 rad swings"),
        Scenario("team-square", TEAM, {"task": "square", "max_episode_steps": 3000}, _seeds(900_000, EPISODES), 1,
                 "3 quadrotors carry the load around the Fig. 6 square, 10 s per waypoint (60 s)"),
        Scenario("team-unknown-mass", TEAM,
                 {"load_mass": TEAM_UNKNOWN_MASS_RANGE, "nominal_load_mass": SlungLoadParams().load_mass},
                 _seeds(1_000_000, EPISODES), 1,
                 "3 quadrotors hover a load of true mass ~ U(0.05, 0.40) kg, controller assumes 0.145 kg"),
    )
}


def scenario_names() -> list[str]:
    return list(SUITE)


def get_scenario(name: str) -> Scenario:
    """A scenario of :data:`SUITE` or :data:`TEAM_SUITE` by name."""
    try:
        return SUITE[name] if name in SUITE else TEAM_SUITE[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join([*SUITE, *TEAM_SUITE])}") from None
