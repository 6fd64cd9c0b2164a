"""APG (train/apg.py): smoke run through ``slungload train --algo apg``, the training loss's
gradient against finite differences, save/load/predict, the shared reference law on torch, and
a shipped APG checkpoint against its documented row."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("yaml")

from slungload_baselines.evaluate import evaluate_scenario, evaluate_scenario_batched, load_policy  # noqa: E402
from slungload_baselines.reference import ReferencePolicy  # noqa: E402
from slungload_baselines.suite import get_scenario  # noqa: E402
from slungload_gym.bodies import flatten  # noqa: E402
from slungload_gym.control import PaperController, PaperGains  # noqa: E402
from slungload_gym.wrappers import ResidualPaperControlWrapper  # noqa: E402
from slungload_train.apg import (APGConfig, APGPolicy, APGTrainer, TorchReference, evaluate_policy_vector,  # noqa: E402
                                 load_apg_policy, save_apg_policy)
from slungload_train.train import main  # noqa: E402

CHECKPOINTS = Path(__file__).resolve().parents[1] / "baselines" / "checkpoints"
APG_RESULTS = CHECKPOINTS / "apg_results.json"


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_apg_smoke_run_improves_the_return(tmp_path):
    """A short run (7680 steps, eager engine: no compile in CI) through the train CLI beats its own
    untrained policy on the validation episodes, and the model loads back for ``slungload
    evaluate``. Its wall time is recorded, not asserted (speed lives in
    ``benchmarks/learning_speed.py``: it took 6.5 s on a slow shared machine and under 5 s on another)."""
    yml = tmp_path / "apg.yml"
    yml.write_text("default: {n_envs: 16, horizon: 16, n_timesteps: 7680, learning_rate: 0.02, long_horizon: 0,\n"
                   "          compile_env: false, warmup_steps: 0, eval_freq: 0}\n")
    argv = ["--algo", "apg", "--scenario", "hover", "--seed", "0", "--hyperparams", str(yml), "--out", str(tmp_path),
            "--no-progress-bar", "--no-tensorboard"]
    assert main(argv) == 0
    run = tmp_path / "apg_hover_s0"
    meta = json.loads((run / "model.json").read_text())
    assert meta["algo"] == "apg" and meta["residual"] is False and meta["timesteps"] == 7680
    assert meta["wall_time_s"] > 0.0
    assert (run / "monitor.csv").read_text().startswith("#")

    torch.manual_seed(0)  # the trainer's initial policy
    untrained = APGPolicy(12)
    scenario = get_scenario("hover")
    before = evaluate_policy_vector(untrained, scenario, False, 3.0, 16, 10_000)["mean_return"]
    policy = load_policy(str(run / "model.zip"))
    assert policy.kind == "apg" and not policy.residual
    after = evaluate_policy_vector(policy.model, scenario, False, 3.0, 16, 10_000)["mean_return"]
    assert after > before + 50.0, (before, after)


def _tiny_trainer(residual: bool) -> APGTrainer:
    config = APGConfig(n_envs=2, horizon=4, long_horizon=0, dtype="float64", compile_env=False, warmup_steps=0,
                       eval_freq=0, barrier_weight=1.0, barrier_fraction=0.1)  # the barrier is active
    trainer = APGTrainer("hover-lag" if residual else "hover", residual, 3, config,
                         env_kwargs={"observation_dtype": np.float64})
    trainer.policy.double()
    torch.manual_seed(1)
    with torch.no_grad():
        for p in trainer.policy.parameters():  # nonzero everywhere (the residual head starts at 0)
            p.copy_(0.3 * torch.randn_like(p))
    return trainer


def _loss(trainer: APGTrainer) -> torch.Tensor:
    trainer.obs, _ = trainer.env.reset(seed=7)
    trainer.xi = torch.zeros_like(trainer.xi)
    loss, _ = trainer.rollout_loss()
    return loss


@pytest.mark.parametrize("residual", [False, True], ids=["scratch", "residual"])
def test_training_loss_gradient_matches_finite_differences(residual):
    """d(loss)/d(policy parameters) by backpropagation through the engine (float64, 2 envs, 4
    steps, barrier on, residual: the reference law and ξ in the graph) against central
    differences."""
    trainer = _tiny_trainer(residual)
    loss = _loss(trainer)
    trainer.policy.zero_grad()
    loss.backward()
    rng = np.random.default_rng(0)
    checked = 0
    for name, p in trainer.policy.named_parameters():
        grad = p.grad.detach().reshape(-1).clone()
        picks = set(np.argsort(-grad.abs().numpy())[:2].tolist()) | set(rng.integers(0, grad.numel(), 2).tolist())
        for i in picks:
            eps = 1e-6
            flat = p.data.view(-1)
            old = float(flat[i])
            flat[i] = old + eps
            plus = float(_loss(trainer).detach())
            flat[i] = old - eps
            minus = float(_loss(trainer).detach())
            flat[i] = old
            fd = (plus - minus) / (2 * eps)
            assert float(grad[i]) == pytest.approx(fd, rel=1e-5, abs=1e-9), (name, i)
            checked += 1
    assert checked >= 12
    assert not bool(trainer.env.episode_state.step.eq(0).any())  # no autoreset inside the window


def test_detach_cuts_the_graph_between_windows():
    trainer = _tiny_trainer(residual=True)
    loss, _ = trainer.rollout_loss()
    assert trainer.env.state.requires_grad
    loss.backward()
    trainer.detach()
    for tensor in (*flatten(trainer.env.episode_state.x), trainer.obs, trainer.xi):  # fresh leaves: no history
        assert tensor.grad_fn is None
    loss, _ = trainer.rollout_loss()  # the next window backpropagates on its own graph
    loss.backward()


def test_warmup_compiles_every_graph_that_training_uses():
    """After ``warmup()`` the compiled engine never compiles again in training, also once episodes
    end inside a window (the engine then takes its parameters as one table: a second graph, which
    the warm-up used to leave to the first early termination, costing seconds of training time).
    hover-lag's own settings (N = 64), so that the on-disk compile cache of training is reused."""
    from slungload_train.apg import load_config

    trainer = APGTrainer(get_scenario("hover-lag"), False, 0, load_config("hover-lag", False))
    try:
        trainer.warmup()
        assert trainer.num_timesteps == 0 and not trainer.finished  # the warm-up left no trace
        with torch._dynamo.config.patch(error_on_recompile=True):  # a recompile raises
            for _ in range(16):  # seed 0 first ends episodes mid-window in iteration 10
                trainer.iteration()
        assert len(trainer.finished) > 0
    finally:
        trainer.close()


def test_reference_law_on_torch_equals_numpy():
    """One law: PaperController.force / integral_rate on torch tensors (with autograd) give the
    numpy values, and TorchReference's features equal the residual wrapper's."""
    env = get_scenario("unknown-mass").make_env()
    base = env.unwrapped
    controller = PaperController(PaperGains(), base.nominal_params)
    rng = np.random.default_rng(0)
    obs = rng.normal(scale=0.4, size=(32, 12))
    obs[:, 8] = 1.0
    xi = rng.normal(size=32)
    want = controller.force(obs[:, 0:3], obs[:, 3:6], obs[:, 6:9], obs[:, 9:12], xi)
    t_obs = torch.tensor(obs, requires_grad=True)
    got = controller.force(t_obs[:, 0:3], t_obs[:, 3:6], t_obs[:, 6:9], t_obs[:, 9:12], torch.tensor(xi))
    assert isinstance(got, torch.Tensor) and got.requires_grad
    np.testing.assert_allclose(got.detach().numpy(), want, rtol=1e-14, atol=1e-13)
    np.testing.assert_array_equal(controller.integral_rate(t_obs[:, 0:3], torch.tensor(xi)).detach().numpy(),
                                  controller.integral_rate(obs[:, 0:3], xi))
    policy = ReferencePolicy.from_env(env)
    np.testing.assert_allclose(policy.force(obs, xi), want, rtol=0, atol=0)

    class _Env:  # the accessors TorchReference reads, float64 on CPU
        nominal_params, dt, dtype, device = base.nominal_params, base.dt, torch.float64, torch.device("cpu")
        force_from_action = staticmethod(base.force_from_action)

    reference = TorchReference(_Env(), 3.0)
    wrapper = ResidualPaperControlWrapper(env, residual_bound=3.0)
    o32 = obs.astype(np.float32)
    features = reference.features(torch.tensor(o32.astype(np.float64)), torch.tensor(xi)).numpy()
    np.testing.assert_allclose(features[:, 12:], wrapper._core.features(o32, xi), rtol=0, atol=1e-6)
    env.close()


def test_save_load_predict_bit_identical(tmp_path):
    torch.manual_seed(5)
    policy = APGPolicy(16, hidden=(32, 32), residual=True)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.1 * torch.randn_like(p))
    path = save_apg_policy(policy, tmp_path / "apg_test.zip")
    loaded = load_apg_policy(path)
    assert loaded.architecture() == policy.architecture()
    for (k, a), (_, b) in zip(policy.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), k
    obs = np.random.default_rng(1).normal(size=(64, 16)).astype(np.float32)
    a1, s1 = policy.predict(obs, state="kept")
    a2, s2 = loaded.predict(obs, state="kept")
    assert a1.dtype == np.float32 and a1.shape == (64, 3) and s1 == s2 == "kept"
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(policy.predict(obs[0])[0], loaded.predict(obs[0])[0])
    # without a sidecar, slungload evaluate recognises the archive and its residual flag
    spec = load_policy(str(path))
    assert spec.kind == "apg" and spec.residual
    env, predictor = spec.prepare(get_scenario("unknown-mass").make_env())
    assert isinstance(env, ResidualPaperControlWrapper) and predictor is spec.model
    env.close()
    (tmp_path / "apg_test.json").write_text(json.dumps({"algo": "apg", "label": "t", "residual": True,
                                                        "wrapper_kwargs": {"residual_bound": 3.0}}))
    first = evaluate_scenario(load_policy(str(path)), get_scenario("unknown-mass"), episodes=2)
    second = evaluate_scenario(load_policy(str(path)), get_scenario("unknown-mass"), episodes=2)
    assert [m.as_dict() for _, m in first] == [m.as_dict() for _, m in second]


def _shipped():
    """The first shipped checkpoint of every APG group (each scenario, scratch and residual)."""
    if not APG_RESULTS.exists():
        return []
    first: dict = {}
    for entry in json.loads(APG_RESULTS.read_text())["checkpoints"]:
        first.setdefault(entry["group"], entry)
    return list(first.values())


@pytest.mark.parametrize("entry", _shipped(), ids=lambda e: e["file"])
def test_shipped_apg_checkpoint_reproduces_its_row(entry):
    """A shipped APG checkpoint, evaluated on all 100 held-out episodes of its scenario
    (batched, 1 torch thread), gives its documented means (README rows, apg_results.json)."""
    policy = load_policy(str(CHECKPOINTS / entry["file"]))
    assert policy.kind == "apg"
    results = evaluate_scenario_batched(policy, get_scenario(entry["scenario"]))
    assert [seed for seed, _ in results] == entry["seeds"]
    for key, documented in entry["metrics"].items():
        got = float(np.mean([getattr(m, key) for _, m in results]))
        assert got == pytest.approx(documented, rel=1e-6, abs=1e-6), key


def test_readme_apg_table_is_generated_from_the_stored_results():
    """The APG table of docs/rl-baselines.md (it was the README's) is what ``python -m slungload_train.apg ship`` writes from
    apg_results.json (each row's means over its stored episodes, and the reference's means)."""
    from slungload_train.apg import APG_BEGIN, readme_table
    from slungload_train.ship import END, generated_block

    entries = json.loads(APG_RESULTS.read_text())["checkpoints"]
    for entry in entries:
        for key, values in entry["episodes"].items():
            assert entry["metrics"][key] == pytest.approx(float(np.mean(values)), rel=1e-12), (entry["file"], key)
    reference = json.loads((CHECKPOINTS / "suite_results.json").read_text())["episode_metrics"]["reference"]
    readme = (CHECKPOINTS.parents[1] / "docs" / "rl-baselines.md").read_text()
    block = generated_block(readme, "apg", APG_BEGIN, END).strip()
    assert block == readme_table(entries, reference).strip()
    assert block.count("\n| `apg") == len(entries) >= 9


def test_readme_learning_speed_table_is_generated_from_the_committed_run():
    """The learning-speed table of docs/rl-baselines.md (it was the README's) is what ``benchmarks/learning_speed.py`` writes from its
    committed JSON: per target, the median over seeds of the per-seed first hits in that JSON."""
    from slungload_benchmarks.learning_speed import README_BEGIN, readme_table
    from slungload_train.ship import END, generated_block

    result = json.loads((CHECKPOINTS.parents[1] / "benchmarks" / "learning_speed.json").read_text())
    readme = (CHECKPOINTS.parents[1] / "docs" / "rl-baselines.md").read_text()
    block = generated_block(readme, "learning-speed", README_BEGIN, END)
    assert block.strip() == readme_table(result).strip()
    for block_result in result["scenarios"].values():
        seeds = {r["learner"]: set() for r in block_result["runs"]}
        for run in block_result["runs"]:
            seeds[run["learner"]].add(run["seed"])
            hit = run["hits"]["a_reference_return"]
            if hit is not None:  # a first hit is a curve point that meets the target
                point = next(p for p in run["curve"] if p["train_s"] == hit["train_s"])
                assert point["episode_return"] >= block_result["targets"]["a_reference_return"]["value"]
        assert all(len(s) >= 3 for s in seeds.values()), seeds
