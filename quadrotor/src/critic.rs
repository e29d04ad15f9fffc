//! The critic and the policy update of ch. 5.4 (eqs 152–173), for a
//! subsystem with one command per axis.
//!
//! - [`Utility`]: the globally defined one-step cost of eq (153),
//!   r = zᵀQz + (w_k − w_{k−1})ᵀR(w_k − w_{k−1}) + w_kᵀS w_k, with w = u − u_e
//!   the deviation from the expected control (eq 154).
//! - [`Critic`]: an RBF approximation of the policy's cost-to-go J_h(z)
//!   (eq 152), learned by temporal differences: the stored value moves the
//!   fraction α towards r + γ·J(z_next) (eqs 169–171 written for J).
//! - [`ErrorModel`]: the nominal subsystem (eq 145) as a one-step map of the
//!   tracking error, z' = A z + B (u − u_e). With it the Q function of eq
//!   (161) is Q(z, u) = r(z, u) + γ J(A z + B(u − u_e)), the model-based
//!   form ch. 5.8 argues for: ∂Q/∂u goes through the model, the critic only
//!   has to know the value of where the error goes.
//! - [`AxisLearner`]: one actor (an RBF network over the error, initialised
//!   to the PD) with its critic. Each update it backs up the critic (eq
//!   171), searches ∂Q/∂u = 0 numerically around the actor's output (eq
//!   172) and stores the minimiser into the actor with rate β (eq 173);
//!   the command it applies carries seeded probing noise (Figure 41: a
//!   little exploration around the operating point, no excursions).
//!
//! Pure: time, dt and the seed are arguments; storage is reserved up front.

use crate::rbf::{RbfConfig, RbfNetwork};
use nalgebra::{SMatrix, SVector, Vector1};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Eq (153) for an error of `Z` components and one command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Utility<const Z: usize> {
    /// Diagonal of Q.
    pub error_weight: SVector<f64, Z>,
    /// R: weight of the change of w between samples.
    pub change_weight: f64,
    /// S: weight of w itself.
    pub deviation_weight: f64,
}

impl<const Z: usize> Utility<Z> {
    /// r(z, w, w_prev).
    pub fn cost(&self, z: &SVector<f64, Z>, w: f64, w_prev: f64) -> f64 {
        let dw = w - w_prev;
        z.component_mul(z).dot(&self.error_weight)
            + self.change_weight * dw * dw
            + self.deviation_weight * w * w
    }
}

/// J_h(z) as an RBF network, learned by temporal differences.
#[derive(Debug, Clone, PartialEq)]
pub struct Critic<const Z: usize> {
    network: RbfNetwork<Z, 1>,
    /// γ of eq (152).
    pub discount: f64,
    /// α of eq (171).
    pub rate: f64,
}

impl<const Z: usize> Critic<Z> {
    /// A critic that starts at J = 0 everywhere (one global neuron) and
    /// grows neurons as `config` allows.
    pub fn new(config: RbfConfig<Z>, discount: f64, rate: f64) -> Self {
        Self {
            network: RbfNetwork::linear(config, Vector1::zeros(), SMatrix::zeros()),
            discount,
            rate,
        }
    }

    pub fn value(&self, z: &SVector<f64, Z>) -> f64 {
        self.network.evaluate(z)[0]
    }

    pub fn network(&self) -> &RbfNetwork<Z, 1> {
        &self.network
    }

    /// The backup of eq (171) for the transition z → z_next that cost
    /// `cost`; returns the prediction error e of eq (169).
    pub fn backup(
        &mut self,
        z: &SVector<f64, Z>,
        cost: f64,
        z_next: &SVector<f64, Z>,
        now: f64,
    ) -> f64 {
        let target = cost + self.discount * self.value(z_next);
        let error = target - self.value(z);
        self.network.store(z, &Vector1::new(target), self.rate, now);
        self.network.prune(now);
        error
    }
}

/// The nominal error dynamics over one update period: z' = A z + B (u − u_e).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorModel<const Z: usize> {
    pub a: SMatrix<f64, Z, Z>,
    pub b: SVector<f64, Z>,
}

impl ErrorModel<2> {
    /// A double integrator's error (position, velocity) over `period`
    /// seconds under a constant acceleration deviation: the translation
    /// subsystem when the inner loops are ideal.
    pub fn double_integrator(period: f64) -> Self {
        Self {
            a: SMatrix::<f64, 2, 2>::new(1.0, period, 0.0, 1.0),
            b: SVector::<f64, 2>::new(0.5 * period * period, period),
        }
    }
}

impl<const Z: usize> ErrorModel<Z> {
    pub fn predict(&self, z: &SVector<f64, Z>, w: f64) -> SVector<f64, Z> {
        self.a * z + self.b * w
    }
}

/// Settings of an [`AxisLearner`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnerConfig<const Z: usize> {
    pub utility: Utility<Z>,
    pub model: ErrorModel<Z>,
    /// Actor network (its range is the actor's input range, ch. 5.10).
    pub actor: RbfConfig<Z>,
    /// β of eq (173).
    pub actor_rate: f64,
    pub critic: RbfConfig<Z>,
    pub discount: f64,
    /// α of eq (171).
    pub critic_rate: f64,
    /// Largest change of the command one policy update may ask for.
    pub max_step: f64,
    /// Standard deviation of the probing noise on the applied command.
    pub exploration: f64,
}

/// One axis's actor and critic.
#[derive(Debug, Clone)]
pub struct AxisLearner<const Z: usize> {
    config: LearnerConfig<Z>,
    actor: RbfNetwork<Z, 1>,
    critic: Critic<Z>,
    rng: ChaCha8Rng,
    /// Error and utility of the previous update, for the backup.
    last: Option<(SVector<f64, Z>, f64)>,
    last_deviation: f64,
    probe: f64,
    cost_sum: f64,
    updates: usize,
}

impl<const Z: usize> AxisLearner<Z> {
    /// The actor starts as the linear feedback u = gains · z (the PD).
    pub fn new(config: LearnerConfig<Z>, gains: SVector<f64, Z>, seed: u64) -> Self {
        Self {
            actor: RbfNetwork::linear(config.actor, Vector1::zeros(), gains.transpose()),
            critic: Critic::new(config.critic, config.discount, config.critic_rate),
            config,
            rng: ChaCha8Rng::seed_from_u64(seed),
            last: None,
            last_deviation: 0.0,
            probe: 0.0,
            cost_sum: 0.0,
            updates: 0,
        }
    }

    /// The actor's feedback at `z` plus the current probe: what to fly
    /// between updates.
    pub fn command(&self, z: &SVector<f64, Z>) -> f64 {
        self.actor.evaluate(z)[0] + self.probe
    }

    pub fn actor(&self) -> &RbfNetwork<Z, 1> {
        &self.actor
    }

    pub fn critic(&self) -> &Critic<Z> {
        &self.critic
    }

    /// Mean utility over the updates so far.
    pub fn mean_cost(&self) -> f64 {
        self.cost_sum / self.updates.max(1) as f64
    }

    /// Q(z, u) = r + γ J(z') for the deviation w = u − u_e (eq 161).
    pub fn q_value(&self, z: &SVector<f64, Z>, w: f64) -> f64 {
        self.config.utility.cost(z, w, self.last_deviation)
            + self.critic.discount * self.critic.value(&self.config.model.predict(z, w))
    }

    /// The numerical search of eq (172): Newton steps on a central-
    /// difference ∂Q/∂w around `w0`, held within `max_step` of it.
    pub fn greedy_deviation(&self, z: &SVector<f64, Z>, w0: f64) -> f64 {
        let h = 0.05 * self.config.max_step.max(1e-6);
        let mut w = w0;
        for _ in 0..3 {
            let (lo, mid, hi) = (
                self.q_value(z, w - h),
                self.q_value(z, w),
                self.q_value(z, w + h),
            );
            let slope = (hi - lo) / (2.0 * h);
            let curvature = (hi - 2.0 * mid + lo) / (h * h);
            let step = if curvature > 1e-9 {
                -slope / curvature
            } else {
                -slope.signum() * h
            };
            w = (w + step).clamp(w0 - self.config.max_step, w0 + self.config.max_step);
        }
        w
    }

    /// One ADP update at time `now` with the error `z` and the expected
    /// control `u_e` (eq 156): back up the critic for the last transition,
    /// improve the actor at `z`, draw a new probe. Returns the command.
    pub fn update(&mut self, z: &SVector<f64, Z>, expected: f64, now: f64) -> f64 {
        if let Some((z_prev, cost_prev)) = self.last {
            self.critic.backup(&z_prev, cost_prev, z, now);
        }
        let w0 = self.actor.evaluate(z)[0] - expected;
        let w_best = self.greedy_deviation(z, w0);
        self.actor.store(
            z,
            &Vector1::new(w_best + expected),
            self.config.actor_rate,
            now,
        );
        self.actor.prune(now);
        let noise: f64 = StandardNormal.sample(&mut self.rng);
        self.probe = self.config.exploration * noise;
        let command = self.command(z);
        let w = command - expected;
        let cost = self.config.utility.cost(z, w, self.last_deviation);
        self.cost_sum += cost;
        self.updates += 1;
        self.last = Some((*z, cost));
        self.last_deviation = w;
        command
    }

    /// Neurons added and removed in the actor and the critic together.
    pub fn neurons_added_removed(&self) -> (usize, usize) {
        (
            self.actor.added() + self.critic.network.added(),
            self.actor.removed() + self.critic.network.removed(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;

    fn scalar_config(width: f64) -> RbfConfig<1> {
        RbfConfig {
            input_min: Vector1::new(-1.2),
            input_max: Vector1::new(1.2),
            new_width: Vector1::new(width),
            tolerance: 1e-3,
            coverage: 0.6,
            capacity: 64,
            max_age: f64::INFINITY,
        }
    }

    #[test]
    fn utility_weighs_error_change_and_deviation() {
        let u = Utility {
            error_weight: SVector::<f64, 2>::new(2.0, 0.5),
            change_weight: 3.0,
            deviation_weight: 0.25,
        };
        let z = SVector::<f64, 2>::new(1.0, 2.0);
        // 2·1 + 0.5·4 + 3·(1 − (−1))² + 0.25·1.
        assert!((u.cost(&z, 1.0, -1.0) - (2.0 + 2.0 + 12.0 + 0.25)).abs() < 1e-12);
        assert_eq!(u.cost(&SVector::zeros(), 0.0, 0.0), 0.0);
    }

    /// x' = a x + b u under the fixed policy u = −k x with cost
    /// q x² + s u² has J(x) = p x², p = (q + s k²) / (1 − γ (a − b k)²).
    #[test]
    fn the_critic_learns_a_known_quadratic_value_function() {
        let (a, b, k, q, s, gamma) = (1.0, 0.1, 2.0, 1.0, 0.5, 0.9);
        let closed = a - b * k;
        let p = (q + s * k * k) / (1.0 - gamma * closed * closed);
        let mut critic = Critic::new(scalar_config(0.1), gamma, 0.1);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for i in 0..40_000 {
            let x: f64 = rand_distr::Uniform::new(-1.0, 1.0)
                .unwrap()
                .sample(&mut rng);
            let u = -k * x;
            critic.backup(
                &Vector1::new(x),
                q * x * x + s * u * u,
                &Vector1::new(closed * x),
                i as f64,
            );
        }
        let mut worst = 0.0_f64;
        for x in [-0.8, -0.6, -0.3, 0.0, 0.2, 0.5, 0.8] {
            let j = critic.value(&Vector1::new(x));
            worst = worst.max((j - p * x * x).abs());
        }
        // p ≈ 7.08: J(0.8) ≈ 4.5; the fit holds within 3 % of that.
        assert!(worst < 0.15, "worst {worst}, p {p}");
        assert!(critic.network().added() > 5);
    }

    /// On the same plant the actor, started at a poor gain, moves towards
    /// the discounted LQR gain and lowers the utility it collects.
    #[test]
    fn the_actor_moves_towards_the_optimal_gain() {
        let (a, b, q, s, gamma): (f64, f64, f64, f64, f64) = (1.0, 0.5, 1.0, 0.5, 0.9);
        // Discounted Riccati: P = q + γ a² P − (γ a b P)² / (s + γ b² P).
        let mut riccati = q;
        for _ in 0..1000 {
            riccati = q + gamma * a * a * riccati
                - (gamma * a * b * riccati).powi(2) / (s + gamma * b * b * riccati);
        }
        let optimal = gamma * a * b * riccati / (s + gamma * b * b * riccati);
        let start = 0.4;
        let config = LearnerConfig {
            utility: Utility {
                error_weight: Vector1::new(q),
                change_weight: 0.0,
                deviation_weight: s,
            },
            model: ErrorModel {
                a: SMatrix::<f64, 1, 1>::new(a),
                b: Vector1::new(b),
            },
            actor: scalar_config(0.2),
            actor_rate: 0.2,
            critic: scalar_config(0.15),
            discount: gamma,
            critic_rate: 0.3,
            max_step: 0.2,
            exploration: 0.0,
        };
        let mut learner = AxisLearner::new(config, Vector1::new(-start), 3);
        let gain_at = |l: &AxisLearner<1>, x: f64| -l.actor().evaluate(&Vector1::new(x))[0] / x;
        // Discounted cost of flying the actor (no learning) from x0.
        let rollout = |l: &AxisLearner<1>, x0: f64| {
            let (mut x, mut total, mut weight) = (x0, 0.0, 1.0);
            for _ in 0..60 {
                let u = l.actor().evaluate(&Vector1::new(x))[0];
                total += weight * (q * x * x + s * u * u);
                weight *= gamma;
                x = a * x + b * u;
            }
            total
        };
        let before = rollout(&learner, 0.8);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut x = 0.8;
        for episode in 0..1000 {
            for step in 0..30 {
                let u = learner.update(&Vector1::new(x), 0.0, (episode * 30 + step) as f64);
                x = a * x + b * u;
            }
            x = rand_distr::Uniform::new(-0.9, 0.9)
                .unwrap()
                .sample(&mut rng);
        }
        let after = rollout(&learner, 0.8);
        let optimum = riccati * 0.8 * 0.8;
        assert!(after < before, "{after} vs {before}");
        assert!(
            after - optimum < 0.7 * (before - optimum),
            "{after} {before} {optimum}"
        );
        // Measured: gain 0.95 at x = 0.8 and 1.03 at −0.8 (optimal 0.93,
        // start 0.4); the cost from 0.8 fell from 1.63 to 1.42 (optimum
        // 1.23). Near x = 0 the utility is flat and the actor learns little.
        for x in [-0.8, 0.8] {
            let learned = gain_at(&learner, x);
            assert!(
                (learned - optimal).abs() < 0.35 * (start - optimal).abs(),
                "at {x}: learned {learned}, optimal {optimal}, start {start}"
            );
        }
    }
}
