"""Analytic policy gradients on the torch team engine (issue 22): a residual on the reference team law.

    python -m slungload_train.team_apg --scenario team-hover --seeds 0,1,2   # train, ship, evaluate

The policy is u_i = u_ref,i(obs, ξ) + ``residual_bound``·a_i, a = tanh(MLP(obs, k_i,z ξ/σ_i,z)) ∈
[−1, 1]^(n×3), u_ref the reference team controller (:class:`slungload_gym.team.control.TeamController`,
the same function on torch tensors as on numpy) and the last layer zero-initialised, so the
untrained policy *is* the reference. It is trained as ``train/apg.py`` trains the single
quadrotor: N sub-envs of the differentiable torch team engine (float64, NEXT_STEP autoreset),
loss = −mean reward over a window of H steps, one Adam step on its gradient (clipped), then the
state is detached (``set_state(state.detach())``: truncated BPTT, no gradient across windows).
ξ follows the reference's E6 rule (ξ ← ξ − dt·e_z after each step, 0 on a new episode).

A trained policy is a :class:`TeamAPGPolicy` with SB3's ``predict`` (ξ carried in ``state``),
saved by ``torch.save`` as ``baselines/checkpoints/team-apg-residual_<scenario>_s<seed>.pt`` with
a sidecar ``.json`` (``"algo": "team-apg"``) that ``slungload evaluate`` reads.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from slungload_baselines.suite import TEAM_SUITE, get_scenario
from slungload_gym.team.control import TeamController

__all__ = ["TeamAPGPolicy", "train_team_apg", "load_team_apg_policy", "save_team_apg_policy", "TEAM_APG_FORMAT",
           "main"]

TEAM_APG_FORMAT = "slungload-team-apg-1"
REPO = Path(__file__).resolve().parents[1]
CHECKPOINTS = REPO / "baselines" / "checkpoints"


class TeamAPGPolicy(torch.nn.Module):
    """Reference team law + bounded residual (module docstring), float64, with SB3's ``predict``.

    Args:
        scenario: the team scenario name (its env gives the controller's nominal parameters,
            the force boxes and the control period).
        hidden: hidden layer widths of the residual MLP.
        residual_bound: the residual's bound per force component [N].
    """

    def __init__(self, scenario: str, hidden: Sequence[int] = (64, 64), residual_bound: float = 2.0) -> None:
        super().__init__()
        self.scenario, self.hidden, self.residual_bound = scenario, tuple(int(h) for h in hidden), float(residual_bound)
        env = get_scenario(scenario).make_env()
        config = env.unwrapped.config
        self.controller = TeamController.from_env(env)
        self.obs_dim, self.num_quads, self.dt = int(env.observation_space.shape[0]), config.num_quads, config.dt
        env.close()
        self.register_buffer("offset", torch.tensor(np.array([b.offset for b in config.force_boxes]), dtype=torch.float64))
        self.register_buffer("scale", torch.tensor(np.array([b.scale for b in config.force_boxes]), dtype=torch.float64))
        self.xi_scale = self.controller.gains.ki_z / self.controller.gains.sigma_i_z
        layers: list[torch.nn.Module] = []
        width = self.obs_dim + 1
        for h in self.hidden:
            layers += [torch.nn.Linear(width, h, dtype=torch.float64), torch.nn.Tanh()]
            width = h
        last = torch.nn.Linear(width, 3 * self.num_quads, dtype=torch.float64)
        torch.nn.init.zeros_(last.weight)
        torch.nn.init.zeros_(last.bias)
        self.net = torch.nn.Sequential(*layers, last)

    def forward(self, obs: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
        """Env actions (N, n, 3) for observations (N, obs_dim) and ξ (N,)."""
        obs = obs.to(torch.float64)
        features = torch.cat([obs, torch.clamp(self.xi_scale * xi, -1.0, 1.0)[:, None]], dim=1)
        residual = torch.tanh(self.net(features)).reshape(-1, self.num_quads, 3)
        force = self.controller.force_from_observation(obs, xi) + self.residual_bound * residual
        return (force - self.offset) / self.scale

    def advance(self, obs: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
        """ξ after a step taken on ``obs`` (E6: ξ̇ = −e_z)."""
        return xi - self.dt * obs[:, 2].to(torch.float64)

    @property
    def observation_space(self):
        import gymnasium as gym

        return gym.spaces.Box(-np.inf, np.inf, shape=(self.obs_dim,), dtype=np.float32)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, np.ndarray]:
        obs = torch.as_tensor(np.asarray(observation, dtype=np.float64)).reshape(-1, self.obs_dim)
        xi = torch.zeros(obs.shape[0], dtype=torch.float64) if state is None else \
            torch.as_tensor(np.asarray(state, dtype=np.float64)).reshape(-1)
        if episode_start is not None:
            xi = torch.where(torch.as_tensor(np.asarray(episode_start, dtype=bool).reshape(-1)), 0.0, xi)
        with torch.no_grad():
            action = self(obs, xi).numpy().astype(np.float32)
            xi_next = self.advance(obs, xi).numpy()
        return (action[0] if np.ndim(observation) == 1 else action), xi_next

    def architecture(self) -> dict:
        return {"scenario": self.scenario, "hidden": list(self.hidden), "residual_bound": self.residual_bound}


def load_team_apg_policy(path: str | Path) -> TeamAPGPolicy:
    blob = torch.load(Path(path), map_location="cpu", weights_only=True)
    if blob.get("format") != TEAM_APG_FORMAT:
        raise ValueError(f"{path} is not a team APG policy (format {blob.get('format')!r})")
    arch = blob["architecture"]
    policy = TeamAPGPolicy(arch["scenario"], arch["hidden"], arch["residual_bound"])
    policy.load_state_dict(blob["state_dict"])
    return policy.eval()


def train_team_apg(scenario: str, seed: int, iterations: int = 60, n_envs: int = 128, horizon: int = 32,
                   learning_rate: float = 1e-3, max_grad_norm: float = 1.0, log=print) -> tuple[TeamAPGPolicy, dict]:
    """Train one policy; returns it and the run's record (wall time, steps, mean window rewards)."""
    torch.manual_seed(seed)
    policy = TeamAPGPolicy(scenario)
    env = get_scenario(scenario).make_vec_env(n_envs, backend="torch", dtype=torch.float64, differentiable=True,
                                              autoreset_mode="next_step")
    optimizer = torch.optim.Adam(policy.net.parameters(), lr=learning_rate)
    obs, _ = env.reset(seed=seed)
    xi = torch.zeros(n_envs, dtype=torch.float64)
    ended = torch.zeros(n_envs, dtype=torch.bool)  # rows the next step resets (NEXT_STEP)
    rewards, t0 = [], time.perf_counter()
    for it in range(iterations):
        total = 0.0
        for _ in range(horizon):
            next_obs, reward, terminated, truncated, _ = env.step(policy(obs, xi))
            xi = torch.where(ended, 0.0, policy.advance(obs, xi))  # a reset row starts its episode at ξ = 0
            ended = terminated | truncated
            total = total + reward.mean()
            obs = next_obs
        loss = -total / horizon
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.net.parameters(), max_grad_norm)
        optimizer.step()
        obs = env.unwrapped.set_state(env.unwrapped.state.detach())
        xi = xi.detach()
        rewards.append(-float(loss.detach()))
        if it % 10 == 0 or it == iterations - 1:
            log(f"  seed {seed} iteration {it}: mean window reward {rewards[-1]:.4f}")
    env.close()
    record = {"seed": seed, "scenario": scenario, "iterations": iterations, "n_envs": n_envs, "horizon": horizon,
              "learning_rate": learning_rate, "timesteps": iterations * n_envs * horizon,
              "wall_time_s": time.perf_counter() - t0, "window_rewards": rewards}
    return policy.eval(), record


def save_team_apg_policy(policy: TeamAPGPolicy, record: dict, dest: Path = CHECKPOINTS) -> Path:
    """``<dest>/team-apg-residual_<scenario>_s<seed>.pt`` and its sidecar ``.json``; returns the .pt path."""
    label = f"team-apg-residual_{record['scenario']}_s{record['seed']}"
    path = Path(dest) / f"{label}.pt"
    torch.save({"format": TEAM_APG_FORMAT, "architecture": policy.architecture(),
                "state_dict": policy.state_dict()}, path)
    meta = {"algo": "team-apg", "label": label, "group": f"team-apg-residual_{record['scenario']}",
            "vec_env": "native",  # one generator seeded `seed` (slungload_train.ship.seed_ranges)
            "versions": {"torch": torch.__version__, "numpy": np.__version__},
            "command": f"python -m slungload_train.team_apg --scenario {record['scenario']} --seeds {record['seed']} "
                       f"--iterations {record['iterations']} --n-envs {record['n_envs']} "
                       f"--learning-rate {record['learning_rate']}", **record}
    path.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")
    return path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m slungload_train.team_apg", description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="team-hover", choices=list(TEAM_SUITE))
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated training seeds (each in [0, 10 000))")
    parser.add_argument("--iterations", type=int, default=25)
    parser.add_argument("--n-envs", type=int, default=64)
    parser.add_argument("--learning-rate", type=float, default=2e-3)
    parser.add_argument("--dest", default=str(CHECKPOINTS))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    for seed in (int(s) for s in args.seeds.split(",")):
        policy, record = train_team_apg(args.scenario, seed, iterations=args.iterations, n_envs=args.n_envs,
                                        learning_rate=args.learning_rate)
        path = save_team_apg_policy(policy, record, Path(args.dest))
        print(f"wrote {path} ({record['wall_time_s']:.0f} s, {record['timesteps']} steps)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
