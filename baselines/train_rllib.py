"""Optional: parameter-shared PPO with Ray RLlib on the PettingZoo env (extra ``rllib``).

    python -m venv /tmp/rayvenv --system-site-packages && /tmp/rayvenv/bin/pip install -e ".[rllib]"
    /tmp/rayvenv/bin/python baselines/train_rllib.py --iterations 20 --out runs/rllib
    /tmp/rayvenv/bin/python -m omniform_env evaluate --policy runs/rllib --scenario random_leader
    /tmp/rayvenv/bin/python -m omniform_env compare --checkpoint runs/rllib --seeds 10

Ray RLlib pins its own gymnasium (1.2.2 for Ray 2.60), so install it in a separate
environment (the training page of the docs gives the same command). The env is
``ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv``
over :class:`~omniform_env.env.parallel.FormationEnv`, under the same rule as the SB3 route
(:class:`~omniform_env.rl.EndWorldOnTermination`: a termination ends the
episode, survivors truncated), and with ``__all__`` set when every follower has
ended by termination *or* truncation (the stock wrapper only checks each kind
separately, which never ends an episode that mixes them). Every follower maps
to one shared policy (id ``shared``). Writes an RLlib checkpoint into --out/checkpoint and the
resolved config beside it (--out/config.yaml, with ``framework: rllib``): ``evaluate --policy``
and ``compare --checkpoint`` take the --out folder and run the shared policy's RLModule
deterministically (:class:`omniform_env.rl.checkpoints.RLlibPolicy`).
"""

from __future__ import annotations

import sys
from pathlib import Path

import yaml

from omniform_env.cli import command_parser, nonnegative_int, parse_overrides, positive_int, run
from omniform_env.extras import require
from omniform_env.rl.checkpoints import RLLIB_MODULE_PATH

POLICY_ID = "shared"


def make_rllib_env(env_config: dict):
    """The RLlib multi-agent env of ``env_config`` (``scenario``, ``scenario_overrides``, ``obs_mode``)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from omniform_env.env import FormationEnv, TaskSpec
    from omniform_env.rl import EndWorldOnTermination

    class FormationRLlibEnv(ParallelPettingZooEnv):
        def step(self, action_dict):
            obs, rew, term, trunc, infos = self.par_env.step(action_dict)
            ended = all(term.get(a, False) or trunc.get(a, False) for a in set(term) | set(trunc))
            term["__all__"] = all(term.values())
            trunc["__all__"] = ended and not term["__all__"]
            return obs, rew, term, trunc, infos

    env = FormationEnv(TaskSpec.from_config({"scenario": "random_leader", **env_config}))
    return FormationRLlibEnv(EndWorldOnTermination(env))


def build_config(scenario: str = "random_leader", scenario_overrides: dict | None = None, seed: int = 0,
                 train_batch_size: int = 4000, minibatch_size: int = 500, num_epochs: int = 10,
                 lr: float = 3e-4, num_env_runners: int = 0):
    """An RLlib ``PPOConfig`` with one policy shared by all followers."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.tune.registry import register_env

    register_env("omniform_env", make_rllib_env)
    env_config = {"scenario": scenario, "scenario_overrides": scenario_overrides or {}}
    return (PPOConfig()
            .environment("omniform_env", env_config=env_config)
            .multi_agent(policies={POLICY_ID}, policy_mapping_fn=lambda agent_id, *args, **kwargs: POLICY_ID)
            .env_runners(num_env_runners=num_env_runners)
            .training(train_batch_size_per_learner=train_batch_size, minibatch_size=minibatch_size,
                      num_epochs=num_epochs, lr=lr)
            .debugging(seed=seed))


def main(argv: list[str] | None = None) -> Path:
    parser = command_parser("train_rllib", __doc__)
    parser.add_argument("--scenario", default="random_leader")
    parser.add_argument("--iterations", type=positive_int, default=10)
    parser.add_argument("--seed", type=nonnegative_int, default=0)
    parser.add_argument("--train-batch-size", type=positive_int, default=4000)
    parser.add_argument("--minibatch-size", type=positive_int, default=500)
    parser.add_argument("--num-epochs", type=positive_int, default=10)
    parser.add_argument("--out", type=Path, default=Path("runs/rllib"))
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario key, dotted, value in YAML; repeatable")
    args = parser.parse_args(argv)
    overrides = parse_overrides(args.overrides)
    from omniform_env.env import TaskSpec

    TaskSpec.from_config({"scenario": args.scenario, "scenario_overrides": overrides})  # bad keys: before ray starts
    ray = require("ray", "rllib")
    config = build_config(args.scenario, overrides, args.seed, args.train_batch_size, args.minibatch_size,
                          args.num_epochs)
    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    algo = config.build_algo()
    for i in range(args.iterations):
        result = algo.train()
        ret = result.get("env_runners", {}).get("episode_return_mean", float("nan"))
        print(f"iteration {i + 1}/{args.iterations}: episode return mean {ret:.2f}")
    args.out.mkdir(parents=True, exist_ok=True)
    path = Path(str(algo.save_to_path(str(args.out.resolve() / "checkpoint"))))
    if not (path / Path(*RLLIB_MODULE_PATH) / POLICY_ID).is_dir():
        raise RuntimeError(f"RLlib wrote {path} without {Path(*RLLIB_MODULE_PATH) / POLICY_ID}: evaluate.py and "
                           f"compare.py could not load it")
    resolved = {"framework": "rllib", "checkpoint": path.name, "policy_id": POLICY_ID, "obs_mode": None,
                "scenario": args.scenario, "scenario_overrides": overrides, "seed": args.seed,
                "iterations": args.iterations, "train_batch_size": args.train_batch_size,
                "minibatch_size": args.minibatch_size, "num_epochs": args.num_epochs}
    (args.out / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
    algo.stop()
    ray.shutdown()
    print(f"wrote {path}")
    return path


if __name__ == "__main__":
    sys.exit(run(main))
