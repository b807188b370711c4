//! Tabular Q-learning with epsilon-greedy exploration (paper, Table 3).

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::AgentError;

/// Q-learning hyperparameters; defaults are the paper's (Table 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QLearnerConfig {
    /// Step size alpha of the update.
    pub learning_rate: f64,
    /// Discount factor gamma.
    pub discount: f64,
    /// Initial probability epsilon of a uniformly random action.
    pub exploration_rate: f64,
    /// Factor applied to epsilon after every learning step (not per episode,
    /// as in ModelicaGym's QLearner): with 0.9, epsilon is below 1e-3 after
    /// about 60 steps, so exploration in practice comes from the zero-initial
    /// Q table (every untried action looks better than a tried one, since all
    /// rewards are <= 0) and random tie-breaking.
    pub exploration_decay: f64,
    /// Apply the decay after every learning step (`step`, the paper's and
    /// ModelicaGym's) or once per learning episode (`episode`).
    pub decay_every: DecayEvery,
    /// Value every Q-table entry starts from.
    pub initial_q: f64,
}

/// When the exploration rate decays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DecayEvery {
    #[default]
    Step,
    Episode,
}

impl Default for QLearnerConfig {
    fn default() -> Self {
        QLearnerConfig {
            learning_rate: 0.5,
            discount: 0.6,
            exploration_rate: 0.5,
            exploration_decay: 0.9,
            decay_every: DecayEvery::Step,
            initial_q: 0.0,
        }
    }
}

impl QLearnerConfig {
    pub fn validate(&self) -> Result<(), AgentError> {
        let unit = |name: &str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(AgentError::out_of_range(
                    format!("qlearning.{name}"),
                    "in [0, 1]",
                    Some(v.to_string()),
                ))
            }
        };
        unit("learning_rate", self.learning_rate)?;
        unit("discount", self.discount)?;
        unit("exploration_rate", self.exploration_rate)?;
        unit("exploration_decay", self.exploration_decay)?;
        if !self.initial_q.is_finite() {
            return Err(AgentError::out_of_range(
                "qlearning.initial_q",
                "finite",
                Some(self.initial_q.to_string()),
            ));
        }
        Ok(())
    }
}

/// A Q table (`n_states` x `n_actions`, zero-initialised, row-major) and the
/// current exploration rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QLearner {
    n_states: usize,
    n_actions: usize,
    q: Vec<f64>,
    epsilon: f64,
    cfg: QLearnerConfig,
    /// Number of learning steps taken per (state, action), for diagnostics.
    visits: Vec<u64>,
}

impl QLearner {
    /// A zero-visit table of `n_states x n_actions` entries; an empty table
    /// or one whose entry count overflows is an error (the experiments
    /// refuse absurd tables earlier, with their size: `experiment::size`).
    pub fn new(n_states: usize, n_actions: usize, cfg: QLearnerConfig) -> Result<Self, AgentError> {
        let entries = n_states
            .checked_mul(n_actions)
            .filter(|&n| n > 0 && n <= isize::MAX as usize / 8)
            .ok_or_else(|| {
                AgentError::from(crate::experiment::SizeError::QTableStates {
                    n_states,
                    n_actions,
                })
            })?;
        Ok(QLearner {
            n_states,
            n_actions,
            q: vec![cfg.initial_q; entries],
            epsilon: cfg.exploration_rate,
            cfg,
            visits: vec![0; entries],
        })
    }

    pub fn n_states(&self) -> usize {
        self.n_states
    }
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }
    /// Current exploration probability.
    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }
    pub fn config(&self) -> &QLearnerConfig {
        &self.cfg
    }

    /// Q values of one state.
    pub fn row(&self, state: usize) -> &[f64] {
        &self.q[state * self.n_actions..(state + 1) * self.n_actions]
    }

    /// Learning steps taken from each action of `state`.
    pub fn visits(&self, state: usize) -> &[u64] {
        &self.visits[state * self.n_actions..(state + 1) * self.n_actions]
    }

    /// Highest Q value of a state.
    pub fn max_q(&self, state: usize) -> f64 {
        self.row(state)
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Greedy action; ties (e.g. unvisited zero rows) broken uniformly at
    /// random. A row without a comparable value (only NaN, which the
    /// environment never lets a reward become) is one tie of all actions.
    pub fn act_greedy<R: Rng + ?Sized>(&self, state: usize, rng: &mut R) -> usize {
        let row = self.row(state);
        let best = self.max_q(state);
        let n_best = row.iter().filter(|&&q| q == best).count();
        if n_best == 1 {
            return row.iter().position(|&q| q == best).unwrap_or(0);
        }
        if n_best == 0 {
            return rng.gen_range(0..self.n_actions);
        }
        let pick = rng.gen_range(0..n_best);
        row.iter()
            .enumerate()
            .filter(|(_, &q)| q == best)
            .nth(pick)
            .map_or(0, |(i, _)| i)
    }

    /// Epsilon-greedy action: with probability epsilon a uniformly random
    /// action out of ALL `n_actions` (ModelicaGym drew with numpy's
    /// exclusive `randint(0, n - 1)` and so never explored the last action;
    /// we do not copy that), otherwise [`QLearner::act_greedy`].
    pub fn act<R: Rng + ?Sized>(&self, state: usize, rng: &mut R) -> usize {
        if rng.gen::<f64>() < self.epsilon {
            rng.gen_range(0..self.n_actions)
        } else {
            self.act_greedy(state, rng)
        }
    }

    /// One Q-learning update
    /// `Q(s,a) += alpha (r + gamma max_a' Q(s',a') - Q(s,a))`, with no
    /// bootstrap when `terminal` (the episode ended by overshoot; a time-limit
    /// truncation is not terminal). Then epsilon *= decay.
    pub fn learn(&mut self, s: usize, a: usize, r: f64, s_next: usize, terminal: bool) {
        let target = if terminal {
            r
        } else {
            r + self.cfg.discount * self.max_q(s_next)
        };
        let i = s * self.n_actions + a;
        self.q[i] += self.cfg.learning_rate * (target - self.q[i]);
        self.visits[i] += 1;
        if self.cfg.decay_every == DecayEvery::Step {
            self.epsilon *= self.cfg.exploration_decay;
        }
    }

    /// End of a learning episode: decays epsilon under
    /// [`DecayEvery::Episode`].
    pub fn end_episode(&mut self) {
        if self.cfg.decay_every == DecayEvery::Episode {
            self.epsilon *= self.cfg.exploration_decay;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn update_arithmetic_on_two_state_example() {
        // Two states, two actions, alpha 0.5, gamma 0.6.
        let mut q = QLearner::new(2, 2, QLearnerConfig::default()).unwrap();
        // s0 --a1--> s1 with r = -10: Q(0,1) = 0 + 0.5 (-10 + 0.6 * 0 - 0) = -5.
        q.learn(0, 1, -10.0, 1, false);
        assert_eq!(q.row(0), &[0.0, -5.0]);
        // s1 --a0--> s0 with r = -2: max Q(s0) = 0 -> Q(1,0) = -1.
        q.learn(1, 0, -2.0, 0, false);
        assert_eq!(q.row(1), &[-1.0, 0.0]);
        // s0 --a0--> s1 with r = -4: max Q(s1) = 0 -> Q(0,0) = -2.
        q.learn(0, 0, -4.0, 1, false);
        // s1 --a1--> s0 with r = -4: max Q(s0) = -2 ->
        // Q(1,1) = 0.5 (-4 + 0.6 (-2)) = -2.6.
        q.learn(1, 1, -4.0, 0, false);
        assert!((q.row(1)[1] + 2.6).abs() < 1e-12);
        // Again s0 --a0--> s1, r = -4: max Q(s1) = -1 ->
        // Q(0,0) = -2 + 0.5 (-4 - 0.6 - (-2)) = -3.3.
        q.learn(0, 0, -4.0, 1, false);
        assert!((q.row(0)[0] + 3.3).abs() < 1e-12);
        // Terminal: no bootstrap. Q(1,0) = -1 + 0.5 (-1000 - (-1)) = -500.5.
        q.learn(1, 0, -1000.0, 0, true);
        assert!((q.row(1)[0] + 500.5).abs() < 1e-12);
        assert_eq!(q.visits(0), &[2, 1]);
    }

    #[test]
    fn exploration_decays_geometrically_per_learning_step() {
        let mut q = QLearner::new(1, 5, QLearnerConfig::default()).unwrap();
        assert_eq!(q.epsilon(), 0.5);
        for i in 1..=10 {
            q.learn(0, 0, -1.0, 0, false);
            assert!((q.epsilon() - 0.5 * 0.9f64.powi(i)).abs() < 1e-15);
        }
    }

    #[test]
    fn exploration_reaches_every_action_including_the_last() {
        let cfg = QLearnerConfig {
            exploration_rate: 1.0,
            ..QLearnerConfig::default()
        };
        let mut q = QLearner::new(1, 5, cfg).unwrap();
        q.learn(0, 0, 1.0, 0, true); // make action 0 the unique greedy one
        q.epsilon = 1.0;
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut seen = [0usize; 5];
        for _ in 0..5000 {
            seen[q.act(0, &mut rng)] += 1;
        }
        assert!(seen.iter().all(|&c| c > 800), "{seen:?}");
    }

    #[test]
    fn a_row_of_nan_never_panics_and_tables_that_cannot_exist_are_errors() {
        let mut q = QLearner::new(1, 3, QLearnerConfig::default()).unwrap();
        q.q.iter_mut().for_each(|x| *x = f64::NAN);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert!(q.act_greedy(0, &mut rng) < 3);
        assert!(q.act(0, &mut rng) < 3);
        for (s, a) in [(0, 3), (3, 0), (usize::MAX, 2), (1 << 62, 1 << 3)] {
            let e = QLearner::new(s, a, QLearnerConfig::default()).unwrap_err();
            assert!(e.to_string().contains("cannot be allocated"), "{e}");
        }
    }

    #[test]
    fn greedy_breaks_ties_at_random_and_prefers_the_max() {
        let mut q = QLearner::new(1, 3, QLearnerConfig::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut seen = [0usize; 3];
        for _ in 0..3000 {
            seen[q.act_greedy(0, &mut rng)] += 1;
        }
        assert!(seen.iter().all(|&c| c > 800), "{seen:?}");
        q.learn(0, 1, -1.0, 0, true); // a1 worse; a0, a2 tie at 0
        let mut seen = [0usize; 3];
        for _ in 0..2000 {
            seen[q.act_greedy(0, &mut rng)] += 1;
        }
        assert_eq!(seen[1], 0);
        assert!(seen[0] > 800 && seen[2] > 800, "{seen:?}");
    }
}
