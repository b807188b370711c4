#!/usr/bin/env python3
"""The paper's Q-learning experiment with the Python stack: fmugym +
gymnasium + a plain NumPy tabular Q-learner, on the same feeder FMU that
`tclrl train --backend fmu` drives.

Same protocol as `tclrl train` with the competing approach and the baseline
off: 5 repeats x (100 learning + 50 greedy test episodes), 200 steps of 1 s,
u_i ~ U[0, 1) drawn at every reset, constant RPL 1.2, actions
k in [0.1, 0.5, 1, 2, 7], learning rate 0.5, discount 0.6, exploration 0.5
decayed x0.9 after every learning step (uniform over ALL actions), random
tie-breaking, 100 equal-width APL bins on [0.1, 1.7] (outer bins open),
reward -1000 (APL - RPL)^2, overshoot APL > RPL + 1 gives -1000 and ends
learning episodes (test episodes run the whole window, as tclrl's default
`termination = "training_only"`). Episode MSE: mean of (APL - RPL)^2 over
the 201 samples t = 0, 1, ..., 200 (initial sample included).

Random streams are numpy's (seeded from --seed), not tclrl's ChaCha8, so
the MSEs agree with tclrl's statistically, not digit for digit.

Prints one JSON object: wall times (total, import, env construction,
experiment) and the test-MSE statistics.
"""

import argparse
import json
import sys
import time
from pathlib import Path

T0 = time.perf_counter()
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fmugym_feeder import ACTIONS, FeederEnv, feeder_config  # noqa: E402

T_IMPORT = time.perf_counter() - T0


class QLearner:
    def __init__(self, n_states, n_actions, rng, lr=0.5, gamma=0.6, eps=0.5, decay=0.9):
        self.q = np.zeros((n_states, n_actions))
        self.rng, self.lr, self.gamma, self.eps, self.decay = rng, lr, gamma, eps, decay
        self.n_actions = n_actions

    def greedy(self, s):
        row = self.q[s]
        best = np.flatnonzero(row == row.max())
        return int(best[0]) if len(best) == 1 else int(self.rng.choice(best))

    def act(self, s):
        if self.rng.random() < self.eps:
            return int(self.rng.integers(self.n_actions))
        return self.greedy(s)

    def learn(self, s, a, r, s_next, terminal):
        target = r if terminal else r + self.gamma * self.q[s_next].max()
        self.q[s, a] += self.lr * (target - self.q[s, a])
        self.eps *= self.decay


def equal_width_edges(lo=0.1, hi=1.7, n=100):
    w = (hi - lo) / n
    return np.array([lo + i * w for i in range(1, n)])


def run_episode(env, agent, edges, n_steps, learn):
    obs, _ = env.reset()
    apl, rpl = float(obs[env.i_apl]), float(obs[env.i_rpl])
    s = int(np.searchsorted(edges, apl, side="right"))
    sq = [(apl - rpl) ** 2]
    for _ in range(n_steps):
        a = agent.act(s) if learn else agent.greedy(s)
        obs, reward, _, _, _ = env.step(a)
        apl, rpl = float(obs[env.i_apl]), float(obs[env.i_rpl])
        s_next = int(np.searchsorted(edges, apl, side="right"))
        terminal = learn and apl > rpl + 1.0
        sq.append((apl - rpl) ** 2)
        if learn:
            agent.learn(s, a, reward, s_next, terminal)
        s = s_next
        if terminal:
            break
    return float(np.mean(sq))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fmu", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--train-episodes", type=int, default=100)
    p.add_argument("--test-episodes", type=int, default=50)
    p.add_argument("--steps", type=int, default=200)
    args = p.parse_args()

    t = time.perf_counter()
    env = FeederEnv(feeder_config(args.fmu, stop_time=float(args.steps)))
    env.reset(seed=args.seed)  # seeds env.np_random (the u_i draws) once
    t_env = time.perf_counter() - t

    edges = equal_width_edges()
    rng = np.random.default_rng(args.seed + 1)
    t = time.perf_counter()
    train, test = [], []
    for _ in range(args.repeats):
        agent = QLearner(len(edges) + 1, len(ACTIONS), rng)
        for _ in range(args.train_episodes):
            train.append(run_episode(env, agent, edges, args.steps, learn=True))
        for _ in range(args.test_episodes):
            test.append(run_episode(env, agent, edges, args.steps, learn=False))
    t_exp = time.perf_counter() - t
    env.close()
    episodes = args.repeats * (args.train_episodes + args.test_episodes)
    print(json.dumps({
        "tool": "fmugym+gymnasium+numpy",
        "episodes": episodes,
        "steps": episodes * args.steps,
        "import_s": T_IMPORT,
        "env_construct_s": t_env,
        "experiment_s": t_exp,
        "total_in_process_s": time.perf_counter() - T0,
        "test_mse_median": float(np.median(test)),
        "test_mse_mean": float(np.mean(test)),
        "train_mse_mean_last20": float(np.mean(train[-20:])),
    }))


if __name__ == "__main__":
    main()
