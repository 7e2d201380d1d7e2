"""PPO (SB3 CnnPolicy) on camera images: the centralised view of a task in the ``image`` mode, a fixed budget.

    python baselines/train_ppo_images.py --total-timesteps 30000 --out docs/ppo_images

Trains PPO with SB3's ``CnnPolicy`` (NatureCNN) on ``image`` observations (the two
followers' current and previous 64 x 64 frames stacked as channels, no header), then
evaluates the deterministic policy and the zero-action policy on the same seeds:
mean image error of the followers over each episode, episode length and return.
Writes results.json (with the resolved settings and the command) into --out.
"""

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import gymnasium
import numpy as np

import omniform_env  # noqa: F401  (registers the ids)


def rollout(env, act, seeds):
    out = []
    for seed in seeds:
        obs, info = env.reset(seed=int(seed))
        errors, ret, done, steps = [], 0.0, False, 0
        while not done:
            obs, r, term, trunc, info = env.step(act(obs))
            errors.append(float(np.mean(info["image_error"])))
            ret += r
            steps += 1
            done = term or trunc
        out.append({"seed": int(seed), "mean_image_error": float(np.mean(errors)), "steps": steps, "return": ret})
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="omniform_env/RandomLeader-v0")
    parser.add_argument("--total-timesteps", type=int, default=30000, help="PPO timesteps (agent-steps)")
    parser.add_argument("--timesteps", dest="old_timesteps", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--eval-seeds", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/ppo_images"))
    parser.add_argument("--save-model", action="store_true", help="also save the SB3 model (model.zip) into --out")
    args = parser.parse_args(argv)
    if args.old_timesteps is not None:  # the old spelling, kept for a while
        warnings.warn("--timesteps is deprecated: use --total-timesteps (the spelling of every command)",
                      FutureWarning, stacklevel=2)
        args.total_timesteps = args.old_timesteps
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    kwargs = dict(view="centralised", obs_mode="image", sensor={"image_size": args.image_size, "image_header": 0})
    env = gymnasium.make(args.task, **kwargs)
    settings = dict(n_steps=512, batch_size=64, n_epochs=4, learning_rate=3e-4, gamma=0.99, seed=args.seed)
    model = PPO("CnnPolicy", env, device="cpu", verbose=0, **settings)
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.total_timesteps)
    train_s = time.perf_counter() - t0
    seeds = range(1000, 1000 + args.eval_seeds)
    learned = rollout(env, lambda o: model.predict(o, deterministic=True)[0], seeds)
    zero = rollout(env, lambda o: np.zeros(env.action_space.shape, np.float32), seeds)
    summary = {k: {"mean_image_error": float(np.mean([e["mean_image_error"] for e in v])),
                   "mean_steps": float(np.mean([e["steps"] for e in v])),
                   "mean_return": float(np.mean([e["return"] for e in v]))} for k, v in
               (("ppo_cnn", learned), ("zero", zero))}
    command = ["python", "baselines/train_ppo_images.py", *(sys.argv[1:] if argv is None else argv)]
    result = {"command": " ".join(command),
              "task": args.task, "env_kwargs": kwargs, "ppo": settings, "timesteps": args.total_timesteps,
              "train_seconds": train_s, "summary": summary, "episodes": {"ppo_cnn": learned, "zero": zero}}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(result, indent=2))
    if args.save_model:
        model.save(args.out / "model")
    print(json.dumps(summary, indent=2))
    return result


if __name__ == "__main__":
    main()
    sys.exit(0)
