//! The adaptive radial-basis-function network of ch. 5.7, the function
//! store the thesis's actors and critic are built on.
//!
//! - Normalised RBF with a local linear model per neuron:
//!   y(x) = Σ n_i(x)·(v_i + G_i·(x − c_i)), n_i = φ_i / Σ φ_j. One neuron
//!   with infinite widths and G = the PD gains *is* the PD controller, which
//!   is how the actors start (ch. 5.4, 5.7).
//! - Widths are per dimension and may be infinite: a neuron is global on the
//!   dimensions that do not matter where it sits.
//! - A sample is stored by moving the output a fraction β towards it (eq
//!   173) through the neurons active at that point; where no local neuron
//!   covers the point and the output is off by more than the tolerance, a
//!   neuron is added there instead. Neurons global in every dimension (the
//!   initial PD) are the fixed prior and are never tuned, so learning at one
//!   operating point does not change what was stored at another (Fig. 38).
//! - Each neuron remembers when it was last tuned; [`RbfNetwork::prune`]
//!   drops the oldest if the output at its centre stays within the
//!   tolerance without it.
//! - Inputs are clamped into the network's input range: outside it the
//!   network sees, and learns at, the range's edge (the failure of ch. 5.10).
//!
//! Storage is reserved up front: storing and pruning do not allocate.

use nalgebra::{SMatrix, SVector};

/// One neuron.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neuron<const I: usize, const O: usize> {
    pub center: SVector<f64, I>,
    /// 1/σ per dimension; 0 is an infinite width.
    pub inverse_width: SVector<f64, I>,
    pub value: SVector<f64, O>,
    pub gradient: SMatrix<f64, O, I>,
    /// Time of the last tuning (s).
    pub updated: f64,
}

impl<const I: usize, const O: usize> Neuron<I, O> {
    fn activation(&self, x: &SVector<f64, I>) -> f64 {
        let d = (x - self.center).component_mul(&self.inverse_width);
        (-0.5 * d.norm_squared()).exp()
    }

    fn local_model(&self, x: &SVector<f64, I>) -> SVector<f64, O> {
        self.value + self.gradient * (x - self.center)
    }

    /// Global in every dimension: the fixed prior.
    pub fn is_global(&self) -> bool {
        self.inverse_width.iter().all(|w| *w == 0.0)
    }
}

/// How a network grows and forgets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RbfConfig<const I: usize> {
    /// The input range; inputs are clamped into it.
    pub input_min: SVector<f64, I>,
    pub input_max: SVector<f64, I>,
    /// Width σ of added neurons per dimension; `f64::INFINITY` makes them
    /// global on that dimension.
    pub new_width: SVector<f64, I>,
    /// Output error below which a sample needs no neuron of its own.
    pub tolerance: f64,
    /// A local neuron whose activation at a point exceeds this covers it.
    pub coverage: f64,
    /// Most neurons the network holds.
    pub capacity: usize,
    /// Neurons not tuned for this long (s) may be pruned.
    pub max_age: f64,
}

/// What storing a sample did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StoreOutcome {
    /// The active neurons were tuned.
    Tuned,
    /// A neuron was added at the sample.
    Added,
    /// The point is covered by no tunable neuron and the network is full,
    /// or the sample was already within tolerance: nothing changed.
    Unchanged,
}

/// The network, `I` inputs and `O` outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct RbfNetwork<const I: usize, const O: usize> {
    config: RbfConfig<I>,
    neurons: Vec<Neuron<I, O>>,
    added: usize,
    removed: usize,
}

impl<const I: usize, const O: usize> RbfNetwork<I, O> {
    /// A network holding the linear map y = offset + gains·x everywhere
    /// (a PD controller when x holds the errors): one global neuron.
    pub fn linear(
        config: RbfConfig<I>,
        offset: SVector<f64, O>,
        gains: SMatrix<f64, O, I>,
    ) -> Self {
        let mut neurons = Vec::with_capacity(config.capacity.max(1));
        neurons.push(Neuron {
            center: SVector::zeros(),
            inverse_width: SVector::zeros(),
            value: offset,
            gradient: gains,
            updated: 0.0,
        });
        Self {
            config,
            neurons,
            added: 0,
            removed: 0,
        }
    }

    pub fn neurons(&self) -> &[Neuron<I, O>] {
        &self.neurons
    }

    /// Neurons added and removed since creation.
    pub fn added(&self) -> usize {
        self.added
    }

    pub fn removed(&self) -> usize {
        self.removed
    }

    pub fn clamp(&self, x: &SVector<f64, I>) -> SVector<f64, I> {
        x.zip_zip_map(
            &self.config.input_min,
            &self.config.input_max,
            |v, lo, hi| v.clamp(lo, hi),
        )
    }

    /// y(x), the input clamped into range first.
    pub fn evaluate(&self, x: &SVector<f64, I>) -> SVector<f64, O> {
        self.evaluate_without(&self.clamp(x), usize::MAX)
    }

    fn evaluate_without(&self, x: &SVector<f64, I>, skip: usize) -> SVector<f64, O> {
        let mut sum = SVector::zeros();
        let mut total = 0.0;
        for (i, n) in self.neurons.iter().enumerate() {
            if i == skip {
                continue;
            }
            let phi = n.activation(x);
            sum += n.local_model(x) * phi;
            total += phi;
        }
        if total > 0.0 {
            sum / total
        } else {
            SVector::zeros()
        }
    }

    /// Move the output at `x` the fraction `rate` towards `target` (eq 173)
    /// at time `now`.
    pub fn store(
        &mut self,
        x: &SVector<f64, I>,
        target: &SVector<f64, O>,
        rate: f64,
        now: f64,
    ) -> StoreOutcome {
        let x = self.clamp(x);
        let current = self.evaluate_without(&x, usize::MAX);
        let miss = target - current;
        let covered = self
            .neurons
            .iter()
            .any(|n| !n.is_global() && n.activation(&x) > self.config.coverage);
        if !covered
            && miss.norm() > self.config.tolerance
            && self.neurons.len() < self.config.capacity
        {
            self.add_neuron(&x, &(current + miss * rate), now);
            return StoreOutcome::Added;
        }
        // Minimum-norm change of the tunable neurons' values that puts the
        // output exactly at current + rate·miss: ∂y/∂v_i = n_i.
        let total: f64 = self.neurons.iter().map(|n| n.activation(&x)).sum();
        let tunable: f64 = self
            .neurons
            .iter()
            .filter(|n| !n.is_global())
            .map(|n| (n.activation(&x) / total).powi(2))
            .sum();
        if tunable < 1e-12 || miss.norm() == 0.0 {
            return StoreOutcome::Unchanged;
        }
        let step = miss * (rate / tunable);
        for n in self.neurons.iter_mut().filter(|n| !n.is_global()) {
            let share = n.activation(&x) / total;
            n.value += step * share;
            if share > 0.01 {
                n.updated = now;
            }
        }
        StoreOutcome::Tuned
    }

    /// A neuron at `x` whose addition leaves the output there at `output`,
    /// with the local slope of the network as it was.
    fn add_neuron(&mut self, x: &SVector<f64, I>, output: &SVector<f64, O>, now: f64) {
        let mut weighted = SVector::<f64, O>::zeros();
        let mut total = 0.0;
        let mut gradient = SMatrix::<f64, O, I>::zeros();
        let mut strongest = 0.0;
        for n in &self.neurons {
            let phi = n.activation(x);
            weighted += n.local_model(x) * phi;
            total += phi;
            if phi > strongest {
                strongest = phi;
                gradient = n.gradient;
            }
        }
        // (Σφ·y_old + v)/(Σφ + 1) = output.
        let value = output * (total + 1.0) - weighted;
        self.neurons.push(Neuron {
            center: *x,
            inverse_width: self
                .config
                .new_width
                .map(|w| if w.is_finite() { 1.0 / w } else { 0.0 }),
            value,
            gradient,
            updated: now,
        });
        self.added += 1;
    }

    /// Remove the oldest tunable neuron not tuned for `max_age` whose
    /// removal keeps the output at its centre within the tolerance. Old
    /// neurons that are still needed are marked as tuned `now`, so they are
    /// looked at again only after another `max_age`. At most one removal
    /// per call; true when one was removed.
    pub fn prune(&mut self, now: f64) -> bool {
        loop {
            let oldest = self
                .neurons
                .iter()
                .enumerate()
                .filter(|(_, n)| !n.is_global() && now - n.updated > self.config.max_age)
                .min_by(|a, b| a.1.updated.total_cmp(&b.1.updated))
                .map(|(i, _)| i);
            let Some(i) = oldest else { return false };
            let center = self.neurons[i].center;
            let with = self.evaluate_without(&center, usize::MAX);
            let without = self.evaluate_without(&center, i);
            if (with - without).norm() < self.config.tolerance {
                self.neurons.swap_remove(i);
                self.removed += 1;
                return true;
            }
            self.neurons[i].updated = now;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix1x2, Vector1, Vector2};

    fn config() -> RbfConfig<2> {
        RbfConfig {
            input_min: Vector2::new(-5.0, -1.0),
            input_max: Vector2::new(5.0, 1.0),
            new_width: Vector2::new(0.5, f64::INFINITY),
            tolerance: 0.05,
            coverage: 0.6,
            capacity: 32,
            max_age: 10.0,
        }
    }

    fn pd() -> RbfNetwork<2, 1> {
        RbfNetwork::linear(config(), Vector1::new(0.0), Matrix1x2::new(1.5, 2.0))
    }

    #[test]
    fn starts_as_the_pd_inside_its_range_and_saturates_outside() {
        let net = pd();
        for (e, de) in [(0.0, 0.0), (1.0, -0.5), (-4.0, 0.9)] {
            let y = net.evaluate(&Vector2::new(e, de))[0];
            assert!((y - (1.5 * e + 2.0 * de)).abs() < 1e-12);
        }
        // 3 m/s of velocity error reads as the 1 m/s edge.
        let edge = net.evaluate(&Vector2::new(0.0, 3.0))[0];
        assert!((edge - 2.0).abs() < 1e-12);
    }

    #[test]
    fn an_uncovered_sample_adds_a_neuron_and_nearby_ones_tune_it() {
        let mut net = pd();
        let x = Vector2::new(2.0, 0.0);
        let target = Vector1::new(net.evaluate(&x)[0] + 1.0);
        assert_eq!(net.store(&x, &target, 0.5, 1.0), StoreOutcome::Added);
        assert!((net.evaluate(&x)[0] - (target[0] - 0.5)).abs() < 1e-12);
        assert_eq!(
            net.store(&Vector2::new(2.1, 0.3), &target, 0.5, 2.0),
            StoreOutcome::Tuned
        );
        assert_eq!(net.neurons().len(), 2);
        assert_eq!(net.added(), 1);
        // Repeated storing converges on the target.
        for k in 0..20 {
            net.store(&x, &target, 0.5, 3.0 + k as f64);
        }
        assert!((net.evaluate(&x)[0] - target[0]).abs() < 1e-5);
    }

    #[test]
    fn an_infinitely_wide_dimension_is_learned_along_its_whole_line() {
        // Figure 39: the added neuron is global on the second input.
        let mut net = pd();
        let x = Vector2::new(-3.0, 0.0);
        let offset = 0.8;
        for k in 0..30 {
            let target = Vector1::new(1.5 * x.x + offset);
            net.store(&x, &target, 0.5, k as f64);
        }
        for de in [-1.0, -0.3, 0.6, 1.0] {
            let y = net.evaluate(&Vector2::new(-3.0, de))[0];
            assert!(
                (y - (1.5 * -3.0 + 2.0 * de + offset)).abs() < 1e-3,
                "{de}: {y}"
            );
        }
    }

    #[test]
    fn learning_in_one_region_keeps_what_another_learned() {
        // Figure 38: visit region 1, then region 2 for a long time.
        let mut net = pd();
        let r1 = Vector2::new(-3.0, 0.0);
        let r2 = Vector2::new(3.0, 0.0);
        let t1 = Vector1::new(net.evaluate(&r1)[0] + 1.0);
        let t2 = Vector1::new(net.evaluate(&r2)[0] - 1.0);
        for k in 0..50 {
            net.store(&r1, &t1, 0.3, k as f64);
        }
        let learned = net.evaluate(&r1)[0];
        for k in 0..500 {
            net.store(&r2, &t2, 0.3, 50.0 + k as f64);
        }
        assert!((net.evaluate(&r2)[0] - t2[0]).abs() < 1e-3);
        assert!(
            (net.evaluate(&r1)[0] - learned).abs() < 1e-3,
            "forgot region 1"
        );
        // Between them the network still is the PD.
        assert!((net.evaluate(&Vector2::new(0.0, 0.2))[0] - 0.4).abs() < 1e-3);
    }

    #[test]
    fn prunes_old_redundant_neurons_and_keeps_needed_ones() {
        let mut net = pd();
        let x = Vector2::new(2.0, 0.0);
        let target = Vector1::new(net.evaluate(&x)[0] + 1.0);
        for k in 0..20 {
            net.store(&x, &target, 0.5, k as f64);
        }
        // A second neuron, added for an offset that later went away: tuned
        // back, it stores nothing the PD lacks.
        let y = Vector2::new(-2.0, 0.0);
        let pd_there = Vector1::new(net.evaluate(&y)[0]);
        net.store(&y, &Vector1::new(pd_there[0] + 0.2), 1.0, 20.0);
        for k in 0..40 {
            net.store(&y, &pd_there, 0.5, 21.0 + k as f64);
        }
        assert_eq!(net.neurons().len(), 3);
        // Both are now old; the one at −2 stores nothing the PD lacks.
        let now = 200.0;
        while net.prune(now) {}
        assert_eq!(net.neurons().len(), 2);
        assert_eq!(net.removed(), 1);
        assert!(
            (net.evaluate(&x)[0] - target[0]).abs() < 1e-3,
            "the needed one stayed"
        );
        // Nothing young is pruned.
        assert!(!net.clone().prune(25.0));
    }

    #[test]
    fn a_full_network_tunes_instead_of_growing() {
        let mut cfg = config();
        cfg.capacity = 2;
        let mut net = RbfNetwork::<2, 1>::linear(cfg, Vector1::new(0.0), Matrix1x2::new(1.5, 2.0));
        assert_eq!(
            net.store(&Vector2::new(2.0, 0.0), &Vector1::new(10.0), 0.5, 0.0),
            StoreOutcome::Added
        );
        assert_ne!(
            net.store(&Vector2::new(-4.0, 0.0), &Vector1::new(10.0), 0.5, 1.0),
            StoreOutcome::Added
        );
        assert_eq!(net.neurons().len(), 2);
    }
}
