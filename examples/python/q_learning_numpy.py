#!/usr/bin/env python3
"""Tabular Q-learning on tclrl.FeederEnv in plain NumPy: the paper's agent
(learning rate 0.5, discount 0.6, exploration 0.5 decaying x0.9 per step,
100 equal-width P_total bins on [0.1, 1.7]) written against Gymnasium's API.

    python examples/python/q_learning_numpy.py --episodes 100 [--backend fmu]

Prints the mean MSE of the last training episodes and of greedy test
episodes next to the smallest gain's (k = 0.1).
scripts/test.sh runs it for a few episodes (python/tests/test_examples.py).
"""

import argparse

import numpy as np

import tclrl

EDGES = np.linspace(0.1, 1.7, 101)[1:-1]  # inner edges: outer bins open-ended


def state(obs, levels):
    """(RPL level, APL bin) -> one index."""
    level = int(np.argmin(np.abs(levels - obs[0])))
    return level * (len(EDGES) + 1) + int(np.searchsorted(EDGES, obs[1], side="right"))


def run_episode(env, q, rng, levels, explore, learn, lr=0.5, gamma=0.6, decay=0.9):
    obs, _ = env.reset(options={"training": learn})
    s = state(obs, levels)
    while True:
        if learn and rng.random() < explore:
            a = int(rng.integers(env.action_space.n))
        else:
            best = np.flatnonzero(q[s] == q[s].max())
            a = int(rng.choice(best))
        obs, reward, terminated, truncated, _ = env.step(a)
        s2 = state(obs, levels)
        if learn:
            target = reward if terminated else reward + gamma * q[s2].max()
            q[s, a] += lr * (target - q[s, a])
            explore *= decay
        s = s2
        if terminated or truncated:
            return env.metric(), explore


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--test-episodes", type=int, default=10)
    p.add_argument("--backend", choices=["native", "fmu"], default="native")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    env = tclrl.FeederEnv(backend=args.backend)
    levels = np.array([1.2])
    q = np.zeros((len(levels) * (len(EDGES) + 1), env.action_space.n))
    rng = np.random.default_rng(args.seed)
    env.reset(seed=args.seed)  # the episode seeds follow from this one
    explore, train = 0.5, []
    for _ in range(args.episodes):
        mse, explore = run_episode(env, q, rng, levels, explore, learn=True)
        train.append(mse)
    test = [run_episode(env, q, rng, levels, 0.0, learn=False)[0] for _ in range(args.test_episodes)]
    k_small = env.action_values.index((0.1,))
    uncontrolled = []
    for _ in range(args.test_episodes):
        env.reset(options={"training": False})
        while not any(env.step(k_small)[2:4]):
            pass
        uncontrolled.append(env.metric())
    tail = train[-max(1, len(train) // 5):]
    print(f"training: {args.episodes} episodes, mean MSE of the last {len(tail)}: {np.mean(tail):.4f}")
    print(f"greedy test: mean MSE {np.mean(test):.4f} over {len(test)} episodes")
    print(f"k = 0.1 on fresh episodes: mean MSE {np.mean(uncontrolled):.4f}")
    env.close()


if __name__ == "__main__":
    main()
