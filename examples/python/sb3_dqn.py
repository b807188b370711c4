#!/usr/bin/env python3
"""Stable-Baselines3 DQN on tclrl.FeederEnv (optional: needs
`pip install stable-baselines3`, which brings PyTorch; not installed by
scripts/test.sh).

    pip install ./python stable-baselines3
    python examples/python/sb3_dqn.py --timesteps 50000 [--backend fmu]

Trains DQN on the paper's feeder (observation [P_ref, P_total], actions
k in [0.1, 0.5, 1, 2, 7]) and reports the mean MSE of greedy evaluation
episodes (run as evaluation episodes: `options={"training": False}`).
"""

import argparse

import numpy as np
from stable_baselines3 import DQN

import tclrl


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--timesteps", type=int, default=50_000)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--backend", choices=["native", "fmu"], default="native")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    env = tclrl.FeederEnv(backend=args.backend)
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=50_000,
        learning_starts=1_000,
        exploration_fraction=0.3,
        gamma=0.6,
        seed=args.seed,
        verbose=0,
    )
    model.learn(total_timesteps=args.timesteps)

    mses = []
    obs, _ = env.reset(seed=10_000 + args.seed, options={"training": False})
    for _ in range(args.eval_episodes):
        while True:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, _ = env.step(int(action))
            if terminated or truncated:
                break
        mses.append(env.metric())
        obs, _ = env.reset()
    print(f"DQN, {args.timesteps} steps: greedy mean MSE {np.mean(mses):.4f} over {len(mses)} episodes")
    env.close()


if __name__ == "__main__":
    main()
