"""Behaviour cloning of the reference policy (eq. 13) as a start for PPO: the ``cloning`` block of a recipe.

Before PPO, :func:`clone_reference` trains the actor's mean action to regress the
reference policy's action on the same observations (mean squared error), on
rollouts of the recipe's own task: ``cloning.timesteps`` follower-steps in
rounds of ``num_worlds * F * ppo.n_steps``, each round ``cloning.epochs`` passes
of Adam over shuffled minibatches of ``cloning.batch_size``, then discarded (so
memory stays one round). The reference acts for the first ``dagger_from``
share of the rounds (default: all); afterwards the learner's own mean action
drives the worlds while the reference still labels every observation (DAgger,
Ross et al. 2011), so the policy is also trained on the states its own errors
lead to (on `features` those were mostly lost-leader states, whose saturated
labels undid the cloning: ``docs/results/compare_features_cloning_probes/``).

On ``features`` observations the reference reads the points through the
perception pipeline (:class:`~omniform_env.policies.features.FeaturesAdapter`);
the network learns from the points alone. The critic is not trained here; PPO
starts with it fresh. Everything is seeded by the config's ``seed``, so a run is
regenerable bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..env.batch import TaskSpec
from ..policies.reference import FeedbackLinearizationPolicy
from .config import CLONING_DEFAULTS
from .vec_env import make_sb3_vec_env

__all__ = ["CLONING_DEFAULTS", "clone_reference", "actor_mean"]

SEED_OFFSET = 1_000_003
"""The cloning worlds draw from seed + this, a stream apart from PPO's training worlds (seed + i)."""


def actor_mean(policy, obs):
    """The actor's mean action (before SB3 clips it to the box) for a batch of torch observations."""
    features = policy.extract_features(obs, policy.pi_features_extractor)
    latent = policy.mlp_extractor.forward_actor(features)
    return policy.action_net(latent)


def clone_reference(model, cfg: dict, log: Callable[[str], None] = print) -> dict:
    """Train ``model``'s actor to output the reference's action (module docstring); returns its loss history.

    ``cfg["cloning"]`` holds the block (defaults :data:`CLONING_DEFAULTS`). A
    residual config cannot clone (its learned action is a correction, already
    zero at the start).
    """
    import torch

    c = dict(CLONING_DEFAULTS, **(cfg.get("cloning") or {}))
    total = int(c["timesteps"])
    history = {"rounds": [], "timesteps": 0}
    if total <= 0:
        return history
    venv = make_sb3_vec_env(TaskSpec.from_config(cfg), int(cfg["num_worlds"]))
    reference = FeedbackLinearizationPolicy(venv.batch)
    n_steps = int((cfg.get("ppo") or {}).get("n_steps", 128))
    per_round = venv.num_envs * n_steps
    rounds = max(1, -(-total // per_round))
    learner_from = int(np.ceil(float(c["dagger_from"]) * rounds))
    rng = np.random.default_rng(int(cfg["seed"]))
    policy = model.policy
    optimizer = torch.optim.Adam(policy.parameters(), lr=float(c["learning_rate"]))
    obs = venv.reset(seed=int(cfg["seed"]) + SEED_OFFSET)
    batch = int(c["batch_size"])
    for r in range(rounds):
        learner_acts = r >= learner_from
        xs, ys = np.empty((n_steps,) + obs.shape, np.float32), np.empty((n_steps, venv.num_envs, 2), np.float32)
        for t in range(n_steps):
            target = reference.act(obs)
            xs[t], ys[t] = obs, target
            if learner_acts:
                with torch.no_grad():
                    act = actor_mean(policy, torch.as_tensor(obs)).numpy()
                act = np.clip(act, -1.0, 1.0)
            else:
                act = target
            obs, _, _, _ = venv.step(act)
        X, Y = torch.as_tensor(xs.reshape(per_round, -1)), torch.as_tensor(ys.reshape(per_round, 2))
        losses = []
        policy.set_training_mode(True)
        for _ in range(int(c["epochs"])):
            order = torch.as_tensor(rng.permutation(per_round))
            for lo in range(0, per_round, batch):
                idx = order[lo:lo + batch]
                loss = torch.mean((actor_mean(policy, X[idx]) - Y[idx]) ** 2)
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                losses.append(loss.item())
        policy.set_training_mode(False)
        history["rounds"].append({"round": r, "learner_acts": learner_acts, "loss": float(np.mean(losses[-10:]))})
        history["timesteps"] += per_round
        if r == rounds - 1 or r % max(1, rounds // 8) == 0:
            log(f"[cloning {history['timesteps']:>8d} steps] {'learner' if learner_acts else 'reference'} acts, "
                f"action MSE {history['rounds'][-1]['loss']:.3e}")
    venv.close()
    return history
