//! The robot's own state estimator: a continuous–discrete extended Kalman
//! filter (thesis 3.5, eqs 83–98).
//!
//! State (eq 94): `x = [x y θ V ω]ᵀ`, θ counter-clockwise from +x. Model
//! (eqs 83, 95): `ẋ = V cos θ`, `ẏ = V sin θ`, `θ̇ = ω`, `V̇ = a`, `ω̇ = 0`, where
//! the input `a` is the measured longitudinal acceleration, with `G = I`.
//!
//! Each tick the owner calls, in this order:
//! 1. [`Ekf::predict`] — time propagation over `dt` (eqs 91–93): `x̂` and the
//!    Riccati equation `Ṗ = F P + P Fᵀ + G Q Gᵀ` are integrated with sub-steps
//!    of at most [`MAX_SUBSTEP`];
//! 2. [`Ekf::update_odometry`] — measurement update with `[Ω_L Ω_R ω_gyro]`
//!    (eqs 87–90, the wheel and gyro rows of eqs 97–98), the wheel speeds
//!    being means over the last tick (see "Encoder timing");
//! 3. [`Ekf::update_fix`] — only on ticks with a camera fix: update with the
//!    position rows of eqs 97–98, gated by Mahalanobis distance.
//!
//! The filter is pure: no IPC and no clock (`dt` and the fix's age are
//! arguments), deterministic, and allocation-free (stack `nalgebra` types).
//! A step that would produce a non-finite state or covariance, or that meets a
//! non-invertible innovation covariance, returns an [`EkfError`] and leaves
//! the filter exactly as it was.
//!
//! # Deviations from the printed thesis
//!
//! - **Process noise (eq 96).** The printed `Q = diag[q_v cos θ, q_v sin θ,
//!   q_ω, q_a, q_ω̇]` has entries that go negative for half of all headings,
//!   which is not a covariance. Its position entries are a speed noise of
//!   density q_v entering through `g = [cos θ, sin θ]`; we keep the whole
//!   `q_v g gᵀ` (with its off-diagonal `q_v cos θ sin θ`), noise along the
//!   heading whatever the heading, where the diagonal alone put sideways
//!   noise at 45° and none at 0°. A floor of [`POSITION_NOISE_FLOOR`] on both
//!   position entries keeps `Q` positive definite there, so `P` never
//!   degenerates across the motion.
//! - **Wheel model (eqs 82, 98).** The thesis writes
//!   `h = [x, y, (2V + lω)/(2d), (2V − lω)/(2d), ω]` with `y = [x y Ω_L Ω_R ω]`:
//!   it calls `d` a diameter while using it as a radius, and its sign of ω is
//!   flipped (a counter-clockwise turn would spin the *left* wheel faster). We
//!   use the standard convention of the rest of the workspace
//!   ([`RobotTypeParams::wheel_speeds`]): `Ω_L = (V − lω/2)/r`,
//!   `Ω_R = (V + lω/2)/r`, with `r` the wheel radius and `l` the axle length.
//! - **Encoder timing.** The wheel speeds are encoder counts over the last
//!   tick divided by its length T: the mean over the tick, where the state
//!   holds the end of the tick. Under the process model (`V̇ = a`, `ω̇` noise
//!   only) the mean speed is `V − a·T/2` and the mean yaw rate ω, so the
//!   wheel rows are `((V − aT/2) ∓ lω/2)/r` with the tick's measured `a`; the
//!   Jacobian is unchanged. Comparing the means with the end-of-tick V would
//!   lag half a tick during accelerations. The gyro samples ω at the tick's
//!   end and is compared with ω.
//! - **Camera latency.** The camera pipeline delivers, at tick k, the position
//!   the robot had `age` seconds earlier (one frame, `age = dt`). The position
//!   rows of eq 98 become the back-propagated position
//!   `h = [x − age·V cos θ, y − age·V sin θ]` (first order in `age`; with
//!   `age = 0` it is the printed `[x, y]`).
//! - **Gating.** A fix whose squared Mahalanobis distance `νᵀ S⁻¹ ν` exceeds
//!   [`EkfParams::gate_chi2`] is rejected (not fused), so that a reflection
//!   or a neighbour's LED does not corrupt the estimate.
//! - **Covariance update.** Eq 90's `P⁺ = (I − KH) P⁻` is replaced by the
//!   algebraically equal (for the optimal K) Joseph form
//!   `P⁺ = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ`, which stays symmetric positive
//!   definite under rounding; `P` is re-symmetrised after every step.
//! - **Riccati integration (eq 92).** Each sub-step of length h freezes `F`
//!   and `Q` at the midpoint state (the RK2 midpoint rule) and applies the
//!   exact solution of the frozen linear equation to second order:
//!   `P ← Φ P Φᵀ + h·Φ½ Q Φ½ᵀ`, with `Φ = e^{Fh} = I + hF + h²F²/2` (exact here:
//!   `F³ = 0`) and `Φ½ = I + hF/2` (midpoint rule for the noise integral).
//!   This is a second-order scheme for eq 92 like RK2, but a congruence plus
//!   a positive semi-definite term, so it cannot lose positive definiteness.
//!   `x̂` itself is integrated with the RK2 midpoint rule.
//! - **Heading** is wrapped to (−π, π] after every prediction and update. None
//!   of the measurements is an angle (the gyro measures a rate), so no
//!   innovation needs wrapping.

use std::fmt;

use nalgebra::{Matrix2, Matrix3, Matrix5, SMatrix, SVector, Vector2, Vector3, Vector5};
use swarm_common::RobotState;
use swarm_common::angle::wrap;
use swarm_common::robot_type::RobotTypeParams;
use swarm_common::scenario::EkfParams;

/// Longest integration sub-step of [`Ekf::predict`] (s): four sub-steps per
/// 0.05 s tick.
pub const MAX_SUBSTEP: f64 = 0.0125;

/// Upper bound on the number of sub-steps of one [`Ekf::predict`], so that an
/// absurd `dt` costs bounded time (the sub-steps then get longer).
pub const MAX_SUBSTEPS: usize = 100_000;

/// Added to both position entries of `Q` (m²/s), see the module docs.
pub const POSITION_NOISE_FLOOR: f64 = 1e-9;

/// Initial standard deviation of the speed V (m/s); robots start at rest.
pub const INITIAL_SPEED_SIGMA: f64 = 0.01;

/// Initial standard deviation of the yaw rate ω (rad/s); robots start at rest.
pub const INITIAL_YAW_RATE_SIGMA: f64 = 0.01;

// Indices into the state vector, eq 94.
const X: usize = 0;
const Y: usize = 1;
const THETA: usize = 2;
const V: usize = 3;
const OMEGA: usize = 4;

/// The result of offering a position fix to the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FixOutcome {
    /// The fix passed the gate and was fused.
    Fused {
        /// Squared Mahalanobis distance `νᵀ S⁻¹ ν` of the innovation.
        mahalanobis2: f64,
    },
    /// The fix failed the gate (`mahalanobis2 > gate_chi2`); the filter is
    /// unchanged.
    Rejected {
        /// Squared Mahalanobis distance `νᵀ S⁻¹ ν` of the innovation.
        mahalanobis2: f64,
    },
}

impl FixOutcome {
    /// Squared Mahalanobis distance of the innovation, fused or not.
    pub fn mahalanobis2(self) -> f64 {
        match self {
            FixOutcome::Fused { mahalanobis2 } | FixOutcome::Rejected { mahalanobis2 } => {
                mahalanobis2
            }
        }
    }

    pub fn is_fused(self) -> bool {
        matches!(self, FixOutcome::Fused { .. })
    }
}

/// Which filter operation an [`EkfError`] comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EkfStage {
    /// [`Ekf::predict`].
    Predict,
    /// [`Ekf::update_odometry`].
    OdometryUpdate,
    /// [`Ekf::update_fix`].
    FixUpdate,
}

impl fmt::Display for EkfStage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            EkfStage::Predict => "EKF prediction",
            EkfStage::OdometryUpdate => "EKF odometry update",
            EkfStage::FixUpdate => "EKF position-fix update",
        })
    }
}

/// A numerical failure of the filter. The filter is left exactly as it was
/// before the failing call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EkfError {
    /// An argument was NaN or infinite, or a duration was negative.
    InvalidInput {
        stage: EkfStage,
        /// Name of the offending argument.
        name: &'static str,
        value: f64,
    },
    /// The innovation covariance `S = H P Hᵀ + R` is not positive definite, so
    /// it cannot be inverted (e.g. zero measurement noise on a state the
    /// filter is already certain of).
    SingularInnovation { stage: EkfStage },
    /// The state or the covariance would stop being finite.
    NonFinite { stage: EkfStage },
}

impl EkfError {
    pub fn stage(&self) -> EkfStage {
        match *self {
            EkfError::InvalidInput { stage, .. }
            | EkfError::SingularInnovation { stage }
            | EkfError::NonFinite { stage } => stage,
        }
    }
}

impl fmt::Display for EkfError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EkfError::InvalidInput { stage, name, value } => {
                write!(f, "{stage}: invalid argument `{name}` = {value}")
            }
            EkfError::SingularInnovation { stage } => {
                write!(f, "{stage}: innovation covariance is not positive definite")
            }
            EkfError::NonFinite { stage } => {
                write!(f, "{stage}: state or covariance became non-finite")
            }
        }
    }
}

impl std::error::Error for EkfError {}

/// The filter: estimate, covariance, tuning and the robot's geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Ekf {
    x: Vector5<f64>,
    p: Matrix5<f64>,
    params: EkfParams,
    robot: RobotTypeParams,
}

impl Ekf {
    /// A filter at `initial` with `P0 = diag(σp², σp², σθ², σV², σω²)`, σp and
    /// σθ from `params.initial_*_sigma` (eq 86), σV = [`INITIAL_SPEED_SIGMA`],
    /// σω = [`INITIAL_YAW_RATE_SIGMA`].
    pub fn new(initial: RobotState, params: &EkfParams, robot: RobotTypeParams) -> Self {
        let sp2 = params.initial_position_sigma.powi(2);
        let p = Matrix5::from_diagonal(&Vector5::new(
            sp2,
            sp2,
            params.initial_heading_sigma.powi(2),
            INITIAL_SPEED_SIGMA.powi(2),
            INITIAL_YAW_RATE_SIGMA.powi(2),
        ));
        let mut x = initial.to_vector();
        x[THETA] = wrap(x[THETA]);
        Self {
            x,
            p,
            params: params.clone(),
            robot,
        }
    }

    /// Time propagation over `dt` seconds with measured acceleration `accel`
    /// (eqs 91–93). `dt = 0` is a no-op.
    pub fn predict(&mut self, accel: f64, dt: f64) -> Result<(), EkfError> {
        const STAGE: EkfStage = EkfStage::Predict;
        check_finite(STAGE, "accel", accel)?;
        check_finite(STAGE, "dt", dt)?;
        if dt < 0.0 {
            return Err(EkfError::InvalidInput {
                stage: STAGE,
                name: "dt",
                value: dt,
            });
        }
        if dt == 0.0 {
            return Ok(());
        }
        // `as` saturates, and the cap keeps an absurd dt bounded in time.
        let n = ((dt / MAX_SUBSTEP).ceil() as usize).clamp(1, MAX_SUBSTEPS);
        let h = dt / n as f64;
        let mut x = self.x;
        let mut p = self.p;
        for _ in 0..n {
            let x_mid = x + process(&x, accel) * (h / 2.0);
            let f = process_jacobian(&x_mid);
            let q = process_noise(x_mid[THETA], &self.params);
            let phi = Matrix5::identity() + f * h + f * f * (h * h / 2.0);
            let phi_half = Matrix5::identity() + f * (h / 2.0);
            p = phi * p * phi.transpose() + phi_half * q * phi_half.transpose() * h;
            p = symmetrize(&p);
            x += process(&x_mid, accel) * h;
        }
        x[THETA] = wrap(x[THETA]);
        self.commit(STAGE, x, p)
    }

    /// Measurement update with the wheel speeds (rad/s), averaged over the
    /// last `window` seconds in which the acceleration was `accel`, and the
    /// gyro (rad/s) at the end of it:
    /// `h = [(V − a·window/2 − lω/2)/r, (V − a·window/2 + lω/2)/r, ω]`,
    /// `R = diag(wheel_sigma², wheel_sigma², gyro_sigma²)` (eqs 87–90, 97–98
    /// with the standard wheel convention and tick-mean encoders, see the
    /// module docs). `window = 0` compares with the speed now.
    pub fn update_odometry(
        &mut self,
        wheel_left: f64,
        wheel_right: f64,
        gyro: f64,
        accel: f64,
        window: f64,
    ) -> Result<(), EkfError> {
        const STAGE: EkfStage = EkfStage::OdometryUpdate;
        check_finite(STAGE, "wheel_left", wheel_left)?;
        check_finite(STAGE, "wheel_right", wheel_right)?;
        check_finite(STAGE, "gyro", gyro)?;
        check_finite(STAGE, "accel", accel)?;
        check_finite(STAGE, "window", window)?;
        let z = Vector3::new(wheel_left, wheel_right, gyro);
        let nu = z - odometry_model(&self.x, &self.robot, accel * window / 2.0);
        let h = odometry_jacobian(&self.robot);
        let (ws, gs) = (
            self.params.wheel_sigma.powi(2),
            self.params.gyro_sigma.powi(2),
        );
        let r = Matrix3::from_diagonal(&Vector3::new(ws, ws, gs));
        let gain = Gain::new(STAGE, &self.p, &nu, &h, &r)?;
        let (x, p) = gain.apply(&self.x, &self.p, &nu, &h, &r);
        self.commit(STAGE, x, p)
    }

    /// Measurement update with a camera fix `(x, y)` (m) of where the robot
    /// was `age` seconds ago: `h = [x − age·V cos θ, y − age·V sin θ]`,
    /// `R = fix_sigma²·I₂`. The fix is fused only if its squared Mahalanobis
    /// distance is at most [`EkfParams::gate_chi2`]; a rejected fix leaves
    /// the filter unchanged.
    pub fn update_fix(&mut self, x: f64, y: f64, age: f64) -> Result<FixOutcome, EkfError> {
        const STAGE: EkfStage = EkfStage::FixUpdate;
        check_finite(STAGE, "x", x)?;
        check_finite(STAGE, "y", y)?;
        check_finite(STAGE, "age", age)?;
        if age < 0.0 {
            return Err(EkfError::InvalidInput {
                stage: STAGE,
                name: "age",
                value: age,
            });
        }
        let z = Vector2::new(x, y);
        let nu = z - fix_model(&self.x, age);
        let h = fix_jacobian(&self.x, age);
        let r = Matrix2::identity() * self.params.fix_sigma.powi(2);
        let gain = Gain::new(STAGE, &self.p, &nu, &h, &r)?;
        let mahalanobis2 = gain.mahalanobis2;
        if mahalanobis2 > self.params.gate_chi2 {
            return Ok(FixOutcome::Rejected { mahalanobis2 });
        }
        let (x, p) = gain.apply(&self.x, &self.p, &nu, &h, &r);
        self.commit(STAGE, x, p)?;
        Ok(FixOutcome::Fused { mahalanobis2 })
    }

    /// Squared Mahalanobis distance `νᵀ S⁻¹ ν` a fix `(x, y)` taken `age`
    /// seconds ago would have, without fusing it: what data association
    /// compares candidates by.
    pub fn fix_mahalanobis2(&self, x: f64, y: f64, age: f64) -> Result<f64, EkfError> {
        const STAGE: EkfStage = EkfStage::FixUpdate;
        check_finite(STAGE, "x", x)?;
        check_finite(STAGE, "y", y)?;
        check_finite(STAGE, "age", age)?;
        let nu = Vector2::new(x, y) - fix_model(&self.x, age);
        let h = fix_jacobian(&self.x, age);
        let r = Matrix2::identity() * self.params.fix_sigma.powi(2);
        Ok(Gain::new(STAGE, &self.p, &nu, &h, &r)?.mahalanobis2)
    }

    /// Where the filter puts the robot `age` seconds ago (the position a fix
    /// of that time is compared with).
    pub fn position_at_age(&self, age: f64) -> [f64; 2] {
        let p = fix_model(&self.x, age);
        [p[0], p[1]]
    }

    /// The current estimate `x̂`.
    pub fn state(&self) -> RobotState {
        RobotState::from_vector(&self.x)
    }

    /// The current covariance `P` (symmetric positive definite).
    pub fn covariance(&self) -> &Matrix5<f64> {
        &self.p
    }

    /// Replaces the estimate (e.g. from a restart snapshot), keeping the
    /// covariance. The heading is wrapped.
    pub fn reset(&mut self, state: RobotState) {
        self.x = state.to_vector();
        self.x[THETA] = wrap(self.x[THETA]);
    }

    /// Re-anchors the position on a fix `(x, y)` taken `age` seconds ago when
    /// the filter has lost track (a run of gated-out fixes that agree with
    /// each other, e.g. after wheels slipped against a wall): the position
    /// jumps to the fix and its covariance returns to the initial one, without
    /// correlation to the other states.
    pub fn relocalize(&mut self, x: f64, y: f64, age: f64) {
        if !(x.is_finite() && y.is_finite() && age.is_finite()) {
            return;
        }
        let (v, theta) = (self.x[V], self.x[THETA]);
        self.x[X] = x + age * v * theta.cos();
        self.x[Y] = y + age * v * theta.sin();
        let sp2 = self.params.initial_position_sigma.powi(2);
        for i in [X, Y] {
            for j in 0..5 {
                self.p[(i, j)] = 0.0;
                self.p[(j, i)] = 0.0;
            }
            self.p[(i, i)] = sp2;
        }
    }

    /// Adds `variance` (m²) to both position variances: motion the model
    /// does not know of (a robot pushed or slipping), which the owner
    /// suspects when fixes keep failing the gate. Non-finite or negative
    /// values are ignored.
    pub fn inflate_position(&mut self, variance: f64) {
        if variance.is_finite() && variance > 0.0 {
            self.p[(X, X)] += variance;
            self.p[(Y, Y)] += variance;
        }
    }

    /// The tuning this filter runs with.
    pub fn params(&self) -> &EkfParams {
        &self.params
    }

    /// Stores `(x, p)` if both are finite; otherwise leaves the filter as is.
    fn commit(
        &mut self,
        stage: EkfStage,
        x: Vector5<f64>,
        p: Matrix5<f64>,
    ) -> Result<(), EkfError> {
        if !(x.iter().all(|c| c.is_finite()) && p.iter().all(|c| c.is_finite())) {
            return Err(EkfError::NonFinite { stage });
        }
        self.x = x;
        self.p = p;
        Ok(())
    }
}

/// Kalman gain of one measurement update with `M` components (eqs 87–88).
struct Gain<const M: usize> {
    k: SMatrix<f64, 5, M>,
    mahalanobis2: f64,
}

impl<const M: usize> Gain<M> {
    fn new(
        stage: EkfStage,
        p: &Matrix5<f64>,
        nu: &SVector<f64, M>,
        h: &SMatrix<f64, M, 5>,
        r: &SMatrix<f64, M, M>,
    ) -> Result<Self, EkfError> {
        let hp = h * p;
        let s = symmetrize_m(&(hp * h.transpose() + r));
        if !s.iter().all(|c| c.is_finite()) || !nu.iter().all(|c| c.is_finite()) {
            return Err(EkfError::NonFinite { stage });
        }
        let chol = s.cholesky().ok_or(EkfError::SingularInnovation { stage })?;
        let mahalanobis2 = nu.dot(&chol.solve(nu));
        // K = P Hᵀ S⁻¹ = (S⁻¹ H P)ᵀ, as P and S are symmetric.
        let k = chol.solve(&hp).transpose();
        if !mahalanobis2.is_finite() || !k.iter().all(|c| c.is_finite()) {
            return Err(EkfError::SingularInnovation { stage });
        }
        Ok(Self { k, mahalanobis2 })
    }

    /// `x⁺ = x⁻ + K ν` (eq 89, heading wrapped) and the Joseph-form `P⁺`.
    fn apply(
        &self,
        x: &Vector5<f64>,
        p: &Matrix5<f64>,
        nu: &SVector<f64, M>,
        h: &SMatrix<f64, M, 5>,
        r: &SMatrix<f64, M, M>,
    ) -> (Vector5<f64>, Matrix5<f64>) {
        let mut x = x + self.k * nu;
        x[THETA] = wrap(x[THETA]);
        let a = Matrix5::identity() - self.k * h;
        let p = a * p * a.transpose() + self.k * r * self.k.transpose();
        (x, symmetrize(&p))
    }
}

fn check_finite(stage: EkfStage, name: &'static str, value: f64) -> Result<(), EkfError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(EkfError::InvalidInput { stage, name, value })
    }
}

fn symmetrize(p: &Matrix5<f64>) -> Matrix5<f64> {
    (p + p.transpose()) * 0.5
}

fn symmetrize_m<const M: usize>(s: &SMatrix<f64, M, M>) -> SMatrix<f64, M, M> {
    (s + s.transpose()) * 0.5
}

/// `f(x, a)`, eq 95.
fn process(x: &Vector5<f64>, accel: f64) -> Vector5<f64> {
    let (s, c) = x[THETA].sin_cos();
    Vector5::new(x[V] * c, x[V] * s, x[OMEGA], accel, 0.0)
}

/// `F = ∂f/∂x`, eq 93.
fn process_jacobian(x: &Vector5<f64>) -> Matrix5<f64> {
    let (s, c) = x[THETA].sin_cos();
    let v = x[V];
    let mut f = Matrix5::zeros();
    f[(X, THETA)] = -v * s;
    f[(X, V)] = c;
    f[(Y, THETA)] = v * c;
    f[(Y, V)] = s;
    f[(THETA, OMEGA)] = 1.0;
    f
}

/// `Q(θ)`, eq 96 as the full `q_v g gᵀ` on position plus a floor (module
/// docs).
fn process_noise(theta: f64, params: &EkfParams) -> Matrix5<f64> {
    let (s, c) = theta.sin_cos();
    let mut q = Matrix5::from_diagonal(&Vector5::new(
        params.q_v * c * c + POSITION_NOISE_FLOOR,
        params.q_v * s * s + POSITION_NOISE_FLOOR,
        params.q_theta,
        params.q_a,
        params.q_omega_dot,
    ));
    q[(X, Y)] = params.q_v * c * s;
    q[(Y, X)] = q[(X, Y)];
    q
}

/// Wheel and gyro rows of `h`, eq 98 in the standard convention, the wheels
/// seeing the speed `lag` below the current one (tick-mean encoders).
fn odometry_model(x: &Vector5<f64>, robot: &RobotTypeParams, lag: f64) -> Vector3<f64> {
    let (left, right) = robot.wheel_speeds(x[V] - lag, x[OMEGA]);
    Vector3::new(left, right, x[OMEGA])
}

/// `∂h/∂x` of [`odometry_model`] (eq 88); the model is linear.
fn odometry_jacobian(robot: &RobotTypeParams) -> SMatrix<f64, 3, 5> {
    let inv_r = 1.0 / robot.wheel_radius;
    let half = robot.axle_length / (2.0 * robot.wheel_radius);
    let mut h = SMatrix::<f64, 3, 5>::zeros();
    h[(0, V)] = inv_r;
    h[(0, OMEGA)] = -half;
    h[(1, V)] = inv_r;
    h[(1, OMEGA)] = half;
    h[(2, OMEGA)] = 1.0;
    h
}

/// Position rows of `h`, back-propagated by `age` (module docs).
fn fix_model(x: &Vector5<f64>, age: f64) -> Vector2<f64> {
    let (s, c) = x[THETA].sin_cos();
    Vector2::new(x[X] - age * x[V] * c, x[Y] - age * x[V] * s)
}

/// `∂h/∂x` of [`fix_model`] (eq 88).
fn fix_jacobian(x: &Vector5<f64>, age: f64) -> SMatrix<f64, 2, 5> {
    let (s, c) = x[THETA].sin_cos();
    let v = x[V];
    let mut h = SMatrix::<f64, 2, 5>::zeros();
    h[(0, X)] = 1.0;
    h[(0, THETA)] = age * v * s;
    h[(0, V)] = -age * c;
    h[(1, Y)] = 1.0;
    h[(1, THETA)] = -age * v * c;
    h[(1, V)] = -age * s;
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};
    use std::f64::consts::{PI, TAU};
    use swarm_common::robot_type::RobotKind;

    const DT: f64 = 0.05;

    fn small() -> RobotTypeParams {
        RobotKind::Small.params()
    }

    /// Central-difference Jacobian of `g` at `x`.
    fn numeric_jacobian<const M: usize>(
        g: impl Fn(&Vector5<f64>) -> SVector<f64, M>,
        x: &Vector5<f64>,
    ) -> SMatrix<f64, M, 5> {
        let eps = 1e-6;
        let mut j = SMatrix::<f64, M, 5>::zeros();
        for i in 0..5 {
            let mut plus = *x;
            let mut minus = *x;
            plus[i] += eps;
            minus[i] -= eps;
            j.set_column(i, &((g(&plus) - g(&minus)) / (2.0 * eps)));
        }
        j
    }

    fn sample_states() -> [Vector5<f64>; 4] {
        [
            Vector5::new(0.3, -1.2, 0.7, 0.2, -0.4),
            Vector5::new(1.0, 2.0, -2.5, -0.1, 1.3),
            Vector5::new(0.0, 0.0, PI - 0.01, 0.15, 0.0),
            Vector5::new(-0.5, 0.4, -PI / 2.0, 0.0, 0.3),
        ]
    }

    fn assert_close<const R: usize, const C: usize>(
        a: &SMatrix<f64, R, C>,
        b: &SMatrix<f64, R, C>,
        tol: f64,
    ) {
        let err = (a - b).abs().max();
        assert!(err < tol, "matrices differ by {err}:\n{a}\n{b}");
    }

    /// |P − Pᵀ| small relative to |P|, and Cholesky succeeds.
    fn assert_spd(p: &Matrix5<f64>, what: &str) {
        let asym = (p - p.transpose()).abs().max();
        assert!(
            asym <= 1e-12 * p.abs().max(),
            "{what}: P not symmetric ({asym})"
        );
        assert!(
            p.cholesky().is_some(),
            "{what}: P not positive definite:\n{p}"
        );
    }

    #[test]
    fn relocalize_jumps_to_the_fix_and_widens_position_only() {
        let params = EkfParams::default();
        let mut ekf = Ekf::new(
            RobotState {
                x: 1.0,
                y: 1.0,
                theta: 0.0,
                v: 0.1,
                omega: 0.0,
            },
            &params,
            RobotKind::Small.params(),
        );
        for _ in 0..20 {
            ekf.predict(0.0, 0.05).unwrap();
            ekf.update_odometry(6.25, 6.25, 0.0, 0.0, 0.0).unwrap();
        }
        let heading_var = ekf.covariance()[(THETA, THETA)];
        ekf.relocalize(2.0, 0.5, 0.05);
        let s = ekf.state();
        // The fix is 0.05 s old at 0.1 m/s along +x: the robot is 5 mm further on.
        assert!(
            (s.x - 2.005).abs() < 1e-3 && (s.y - 0.5).abs() < 1e-12,
            "{s:?}"
        );
        let p = ekf.covariance();
        assert!((p[(X, X)] - params.initial_position_sigma.powi(2)).abs() < 1e-15);
        assert_eq!(p[(X, THETA)], 0.0);
        assert_eq!(p[(THETA, THETA)], heading_var);
        // Now a fix near the new position is accepted.
        assert!(ekf.update_fix(2.005, 0.5, 0.0).unwrap().is_fused());
    }

    #[test]
    fn process_jacobian_matches_finite_differences() {
        for x in sample_states() {
            let num = numeric_jacobian(|x| process(x, 0.37), &x);
            assert_close(&process_jacobian(&x), &num, 1e-8);
        }
    }

    #[test]
    fn odometry_jacobian_matches_finite_differences() {
        let robot = small();
        for x in sample_states() {
            let num = numeric_jacobian(|x| odometry_model(x, &robot, 0.0), &x);
            assert_close(&odometry_jacobian(&robot), &num, 1e-6);
        }
    }

    #[test]
    fn fix_jacobian_matches_finite_differences() {
        for x in sample_states() {
            for age in [0.0, DT, 0.2] {
                let num = numeric_jacobian(|x| fix_model(x, age), &x);
                assert_close(&fix_jacobian(&x, age), &num, 1e-8);
            }
        }
    }

    #[test]
    fn odometry_model_agrees_with_robot_type_convention() {
        let robot = small();
        let z = odometry_model(&Vector5::new(0.0, 0.0, 0.0, 0.1, 0.5), &robot, 0.0);
        let (left, right) = robot.wheel_speeds(0.1, 0.5);
        assert_eq!((z[0], z[1], z[2]), (left, right, 0.5));
        assert!(
            right > left,
            "counter-clockwise turn spins the right wheel faster"
        );
    }

    #[test]
    fn fix_model_with_zero_age_is_the_position() {
        let x = Vector5::new(0.3, -1.2, 0.7, 0.2, -0.4);
        assert_eq!(fix_model(&x, 0.0), Vector2::new(0.3, -1.2));
    }

    #[test]
    fn predict_at_constant_speed_moves_along_heading_and_grows_covariance() {
        let start = RobotState {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            v: 0.2,
            omega: 0.0,
        };
        let mut ekf = Ekf::new(start, &EkfParams::default(), small());
        let p0 = *ekf.covariance();
        ekf.predict(0.0, 1.0).unwrap();
        let s = ekf.state();
        assert!((s.x - 0.2).abs() < 1e-12, "x = {}", s.x);
        assert!(s.y.abs() < 1e-12 && s.theta.abs() < 1e-12);
        assert!((s.v - 0.2).abs() < 1e-12 && s.omega.abs() < 1e-12);
        let p1 = ekf.covariance();
        for i in 0..5 {
            assert!(p1[(i, i)] > p0[(i, i)], "P[{i},{i}] did not grow");
        }
        // Heading and yaw-rate uncertainty leak into the lateral position.
        assert!(p1[(1, 1)] - p0[(1, 1)] > 1e-5);
        assert_spd(p1, "after predict");
    }

    #[test]
    fn predict_integrates_a_turn_and_the_acceleration() {
        // Constant ω, constant a: θ and V are exact under RK2, and the arc
        // closes a full circle when V is constant.
        let start = RobotState {
            x: 1.0,
            y: 0.0,
            theta: PI / 2.0,
            v: 0.1,
            omega: 0.5,
        };
        let mut ekf = Ekf::new(start, &EkfParams::default(), small());
        for _ in 0..(TAU / 0.5 / DT).round() as usize {
            ekf.predict(0.0, DT).unwrap();
        }
        let t = (TAU / 0.5 / DT).round() * DT;
        let s = ekf.state();
        let theta = PI / 2.0 + 0.5 * t;
        assert!((s.theta - wrap(theta)).abs() < 1e-9);
        // The exact arc of radius V/ω = 0.2 m.
        let exact = RobotState {
            x: 1.0 + 0.2 * (theta.sin() - 1.0),
            y: -0.2 * theta.cos(),
            ..s
        };
        let err = s.distance_to(&exact);
        assert!(err < 1e-7, "off the arc by {err}: {s:?}");
        ekf.predict(0.3, 2.0).unwrap();
        assert!((ekf.state().v - (0.1 + 0.6)).abs() < 1e-12);
    }

    #[test]
    fn odometry_update_pulls_speeds_toward_the_wheels() {
        let robot = small();
        let mut ekf = Ekf::new(
            RobotState::at_rest(0.0, 0.0, 0.0),
            &EkfParams::default(),
            robot,
        );
        let (left, right) = robot.wheel_speeds(0.1, 0.5);
        ekf.predict(0.0, DT).unwrap();
        ekf.update_odometry(left, right, 0.5, 0.0, 0.0).unwrap();
        let s = ekf.state();
        assert!(s.v > 0.0 && s.v < 0.1, "V̂ = {}", s.v);
        assert!(s.omega > 0.0 && s.omega < 0.5 + 1e-12, "ω̂ = {}", s.omega);
        for _ in 0..40 {
            ekf.predict(0.0, DT).unwrap();
            ekf.update_odometry(left, right, 0.5, 0.0, 0.0).unwrap();
        }
        let s = ekf.state();
        assert!((s.v - 0.1).abs() < 2e-3, "V̂ = {}", s.v);
        assert!((s.omega - 0.5).abs() < 1e-3, "ω̂ = {}", s.omega);
        assert_spd(ekf.covariance(), "after odometry");
    }

    #[test]
    fn distractor_fix_is_rejected_and_true_fix_is_fused() {
        let start = RobotState {
            x: 1.0,
            y: 1.0,
            theta: 0.3,
            v: 0.1,
            omega: 0.0,
        };
        let mut ekf = Ekf::new(start, &EkfParams::default(), small());
        ekf.predict(0.0, DT).unwrap();
        let before = ekf.clone();
        let s = ekf.state();
        let outcome = ekf.update_fix(s.x + 0.5, s.y, 0.0).unwrap();
        assert!(
            matches!(outcome, FixOutcome::Rejected { mahalanobis2 } if mahalanobis2 > 100.0),
            "{outcome:?}"
        );
        assert_eq!(ekf, before, "a rejected fix must not change the filter");
        let outcome = ekf.update_fix(s.x + 0.003, s.y - 0.002, 0.0).unwrap();
        assert!(
            matches!(outcome, FixOutcome::Fused { mahalanobis2 } if mahalanobis2 < 1.0),
            "{outcome:?}"
        );
        assert!(ekf.state().x > s.x && ekf.state().y < s.y);
        assert!(ekf.covariance()[(0, 0)] < before.covariance()[(0, 0)]);
        assert_spd(ekf.covariance(), "after fix");
    }

    #[test]
    fn heading_is_wrapped_after_predict_update_and_reset() {
        let start = RobotState {
            x: 0.0,
            y: 0.0,
            theta: PI - 0.01,
            v: 0.0,
            omega: 1.0,
        };
        let mut ekf = Ekf::new(start, &EkfParams::default(), small());
        ekf.predict(0.0, DT).unwrap();
        assert!((ekf.state().theta - (-PI + 0.04)).abs() < 1e-12);
        ekf.update_odometry(0.0, 0.0, 1.0, 0.0, 0.0).unwrap();
        assert!(ekf.state().theta > -PI && ekf.state().theta <= PI);
        ekf.reset(RobotState {
            theta: 5.0 * PI / 2.0,
            ..start
        });
        assert!((ekf.state().theta - PI / 2.0).abs() < 1e-12);
        let p = *ekf.covariance();
        ekf.reset(RobotState::at_rest(2.0, 1.0, 0.0));
        assert_eq!(*ekf.covariance(), p, "reset keeps the covariance");
    }

    #[test]
    fn bad_inputs_and_numerical_failures_are_typed_errors() {
        let mut ekf = Ekf::new(
            RobotState::at_rest(0.0, 0.0, 0.0),
            &EkfParams::default(),
            small(),
        );
        let before = ekf.clone();
        let err = ekf.predict(f64::NAN, DT).unwrap_err();
        assert!(matches!(
            err,
            EkfError::InvalidInput {
                stage: EkfStage::Predict,
                name: "accel",
                ..
            }
        ));
        assert!(matches!(
            ekf.predict(0.0, -DT),
            Err(EkfError::InvalidInput { name: "dt", .. })
        ));
        assert!(matches!(
            ekf.update_odometry(0.0, f64::INFINITY, 0.0, 0.0, 0.0),
            Err(EkfError::InvalidInput {
                name: "wheel_right",
                ..
            })
        ));
        assert!(matches!(
            ekf.update_fix(0.0, 0.0, -1.0),
            Err(EkfError::InvalidInput { name: "age", .. })
        ));
        // An absurd dt overflows the covariance: reported, not stored.
        let mut moving = Ekf::new(
            RobotState {
                v: 0.2,
                ..RobotState::default()
            },
            &EkfParams::default(),
            small(),
        );
        let moving_before = moving.clone();
        assert_eq!(
            moving.predict(0.0, 1e300),
            Err(EkfError::NonFinite {
                stage: EkfStage::Predict
            })
        );
        assert_eq!(moving, moving_before);
        assert_eq!(ekf, before);
        assert!(err.to_string().contains("EKF prediction") && err.to_string().contains("accel"));

        // A perfectly known position and a noiseless fix: S = 0.
        let params = EkfParams {
            initial_position_sigma: 0.0,
            fix_sigma: 0.0,
            ..EkfParams::default()
        };
        let mut certain = Ekf::new(RobotState::at_rest(0.0, 0.0, 0.0), &params, small());
        assert_eq!(
            certain.update_fix(0.0, 0.0, 0.0),
            Err(EkfError::SingularInnovation {
                stage: EkfStage::FixUpdate
            })
        );
    }

    /// Ground truth for the simulated runs: a unicycle at V = 0.15 m/s with
    /// ω = 0.3·sin(0.2 t), and the sensors of a small robot.
    struct Truth {
        robot: RobotTypeParams,
        t: f64,
        state: RobotState,
        theta0: f64,
        counts: (i64, i64),
        rng: ChaCha8Rng,
        accel_noise: Normal<f64>,
        gyro_noise: Normal<f64>,
        fix_noise: Normal<f64>,
    }

    /// One tick's sensor readings.
    struct Sensors {
        accel: f64,
        gyro: f64,
        wheel_left: f64,
        wheel_right: f64,
    }

    const TRUE_SPEED: f64 = 0.15;
    const ENCODER_ANGLE: f64 = TAU / 360.0;

    impl Truth {
        fn new(seed: u64) -> Self {
            let robot = small();
            assert_eq!(robot.encoder_ticks_per_rev, 360);
            let state = RobotState {
                x: 1.0,
                y: 0.8,
                theta: 0.4,
                v: TRUE_SPEED,
                omega: 0.0,
            };
            let mut truth = Self {
                robot,
                t: 0.0,
                state,
                theta0: state.theta,
                counts: (0, 0),
                rng: ChaCha8Rng::seed_from_u64(seed),
                accel_noise: Normal::new(0.0, 0.05).unwrap(),
                gyro_noise: Normal::new(0.0, 0.01).unwrap(),
                fix_noise: Normal::new(0.0, 0.003).unwrap(),
            };
            truth.counts = truth.encoder_counts();
            truth
        }

        fn omega_at(t: f64) -> f64 {
            0.3 * (0.2 * t).sin()
        }

        /// θ(t) in closed form (unwrapped).
        fn theta_at(&self, t: f64) -> f64 {
            self.theta0 + 1.5 * (1.0 - (0.2 * t).cos())
        }

        /// Encoder counts from the closed-form wheel angles
        /// φ_{L,R} = (V t ∓ (l/2)(θ − θ0)) / r.
        fn encoder_counts(&self) -> (i64, i64) {
            let turn = self.robot.axle_length / 2.0 * (self.theta_at(self.t) - self.theta0);
            let dist = TRUE_SPEED * self.t;
            let left = (dist - turn) / self.robot.wheel_radius;
            let right = (dist + turn) / self.robot.wheel_radius;
            (
                (left / ENCODER_ANGLE).floor() as i64,
                (right / ENCODER_ANGLE).floor() as i64,
            )
        }

        /// Advances the truth by one tick (midpoint rule on 50 sub-steps, with
        /// the exact heading) and returns the sensors of the new tick.
        fn advance(&mut self) -> Sensors {
            let n = 50;
            let h = DT / n as f64;
            for i in 0..n {
                let tm = self.t + (i as f64 + 0.5) * h;
                let (s, c) = self.theta_at(tm).sin_cos();
                self.state.x += TRUE_SPEED * c * h;
                self.state.y += TRUE_SPEED * s * h;
            }
            self.t += DT;
            self.state.theta = wrap(self.theta_at(self.t));
            self.state.omega = Self::omega_at(self.t);
            let counts = self.encoder_counts();
            let speed = |now: i64, then: i64| (now - then) as f64 * ENCODER_ANGLE / DT;
            let sensors = Sensors {
                accel: self.accel_noise.sample(&mut self.rng),
                gyro: self.state.omega + self.gyro_noise.sample(&mut self.rng),
                wheel_left: speed(counts.0, self.counts.0),
                wheel_right: speed(counts.1, self.counts.1),
            };
            self.counts = counts;
            sensors
        }

        /// A camera fix of `position` (σ 3 mm).
        fn fix_of(&mut self, position: (f64, f64)) -> (f64, f64) {
            (
                position.0 + self.fix_noise.sample(&mut self.rng),
                position.1 + self.fix_noise.sample(&mut self.rng),
            )
        }
    }

    /// The scenario defaults, with the camera's σ = 3 mm.
    fn default_tuning() -> EkfParams {
        EkfParams {
            fix_sigma: 0.003,
            ..EkfParams::default()
        }
    }

    /// Noise figures matched to the simulated sensors: encoder quantisation
    /// (≈ 0.35 rad/s steps ⇒ σ ≈ 0.15 rad/s), the gyro's 0.01 rad/s, and a
    /// model that is exact but for the accelerometer and a slowly varying ω.
    fn matched_tuning() -> EkfParams {
        EkfParams {
            q_v: 1e-6,
            q_theta: 1e-5,
            q_a: 1e-3,
            q_omega_dot: 0.05,
            wheel_sigma: 0.15,
            gyro_sigma: 0.01,
            ..default_tuning()
        }
    }

    /// Per-tick records of a simulated run.
    struct Run {
        position_errors: Vec<f64>,
        heading_errors: Vec<f64>,
        position_variances: Vec<f64>,
        /// Normalised estimation error squared of the position, eᵀ P⁻¹ e.
        position_nees: Vec<f64>,
        fused: usize,
        rejected: usize,
        final_state: RobotState,
    }

    fn rms(v: &[f64]) -> f64 {
        (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
    }

    /// Runs the filter against the truth for `ticks` ticks; fixes arrive on
    /// ticks where `has_fix(k)`, each being the position at tick k−1.
    fn simulate(
        seed: u64,
        ticks: usize,
        params: &EkfParams,
        has_fix: impl Fn(usize) -> bool,
    ) -> Run {
        let mut truth = Truth::new(seed);
        // Start off by 1 cm and 0.02 rad, at rest.
        let s0 = truth.state;
        let initial = RobotState::at_rest(s0.x + 0.01, s0.y - 0.005, s0.theta + 0.02);
        let mut ekf = Ekf::new(initial, params, truth.robot);
        let mut run = Run {
            position_errors: Vec::new(),
            heading_errors: Vec::new(),
            position_variances: Vec::new(),
            position_nees: Vec::new(),
            fused: 0,
            rejected: 0,
            final_state: initial,
        };
        for k in 1..=ticks {
            let previous = (truth.state.x, truth.state.y);
            let sensors = truth.advance();
            ekf.predict(sensors.accel, DT).unwrap();
            assert_spd(ekf.covariance(), "after predict");
            ekf.update_odometry(
                sensors.wheel_left,
                sensors.wheel_right,
                sensors.gyro,
                sensors.accel,
                DT,
            )
            .unwrap();
            assert_spd(ekf.covariance(), "after odometry");
            if has_fix(k) {
                let (fx, fy) = truth.fix_of(previous);
                match ekf.update_fix(fx, fy, DT).unwrap() {
                    FixOutcome::Fused { .. } => run.fused += 1,
                    FixOutcome::Rejected { .. } => run.rejected += 1,
                }
                assert_spd(ekf.covariance(), "after fix");
            }
            let est = ekf.state();
            run.position_errors.push(est.distance_to(&truth.state));
            run.heading_errors.push(wrap(est.theta - truth.state.theta));
            let p = ekf.covariance();
            run.position_variances.push(p[(0, 0)] + p[(1, 1)]);
            let e = Vector2::new(est.x - truth.state.x, est.y - truth.state.y);
            let pp: Matrix2<f64> = p.fixed_view::<2, 2>(0, 0).into_owned();
            run.position_nees
                .push(e.dot(&pp.cholesky().unwrap().solve(&e)));
            run.final_state = est;
        }
        run
    }

    /// One fix every 5 ticks (5 robots share the camera round-robin).
    fn round_robin(k: usize) -> bool {
        k.is_multiple_of(5)
    }

    /// Position RMSE, heading RMSE, mean position NEES and rejected fixes
    /// of a 60 s run with round-robin fixes.
    fn run_summary(seed: u64, params: &EkfParams) -> (f64, f64, f64, usize) {
        let run = simulate(seed, 1200, params, round_robin);
        assert_eq!(run.fused + run.rejected, 240);
        let nees = run.position_nees.iter().sum::<f64>() / run.position_nees.len() as f64;
        (
            rms(&run.position_errors),
            rms(&run.heading_errors),
            nees,
            run.rejected,
        )
    }

    #[test]
    fn simulated_run_with_default_tuning_tracks_position_and_heading() {
        let (pos, head, nees, rejected) = run_summary(7, &default_tuning());
        // Measured (seed 7): position RMSE 3.35 mm, heading RMSE 12.9 mrad,
        // mean position NEES 1.04 (a single fix alone: 4.2 mm). The default
        // q_v = 1e-4 m²/s lets position random-walk 2.2 mm per tick between
        // fixes, which the fixes then bound.
        assert!(pos < 0.005, "position RMSE {pos}");
        assert!(head < 0.025, "heading RMSE {head}");
        // Consistent or conservative (2 would be exact), never overconfident.
        assert!(nees < 3.0, "mean NEES {nees}");
        // Fixes drawn with σ = 3 mm essentially all pass the 99.9 % gate.
        assert!(rejected <= 2, "{rejected} of 240 true fixes rejected");
    }

    #[test]
    fn simulated_run_with_matched_tuning_tracks_position_and_heading() {
        let (pos, head, nees, rejected) = run_summary(7, &matched_tuning());
        // Measured (seed 7): position RMSE 1.84 mm, heading RMSE 5.2 mrad,
        // mean position NEES 1.40.
        assert!(pos < 0.003, "position RMSE {pos}");
        assert!(head < 0.010, "heading RMSE {head}");
        assert!(nees < 3.0, "mean NEES {nees}");
        assert!(rejected <= 2, "{rejected} of 240 true fixes rejected");
    }

    #[test]
    fn simulated_run_is_deterministic() {
        let a = simulate(11, 200, &default_tuning(), round_robin);
        let b = simulate(11, 200, &default_tuning(), round_robin);
        assert_eq!(a.final_state, b.final_state);
        assert_eq!(a.position_errors, b.position_errors);
    }

    #[test]
    fn dead_reckoning_drifts_boundedly_and_a_fix_recovers() {
        // Fixes for 20 s, then 100 fix-free ticks, then one fix.
        let last_fix_tick = 400;
        let gap = 100;
        let run = simulate(3, last_fix_tick + gap + 1, &default_tuning(), |k| {
            (k <= last_fix_tick && round_robin(k)) || k == last_fix_tick + gap + 1
        });
        let variances = &run.position_variances[last_fix_tick..];
        // Position covariance grows monotonically without fixes …
        for w in variances[..gap].windows(2) {
            assert!(w[1] > w[0], "position variance did not grow: {w:?}");
        }
        // … and the final fix shrinks it.
        assert!(variances[gap] < 0.5 * variances[gap - 1], "{variances:?}");
        let errors = &run.position_errors[last_fix_tick..];
        let at_gap_start = rms(&errors[..10]);
        let at_gap_end = rms(&errors[gap - 10..gap]);
        // Measured (seed 3): 3.7 mm → 9.9 mm RMS over 5 s of dead reckoning,
        // with the filter's position σ at 44 mm by then (default q_v).
        assert!(at_gap_end > at_gap_start, "{at_gap_start} → {at_gap_end}");
        assert!(at_gap_end < 0.02, "dead-reckoning error {at_gap_end}");
        // The filter's own uncertainty covers the error (3σ).
        assert!(errors[gap - 1] < 3.0 * variances[gap - 1].sqrt());
    }

    #[test]
    fn position_process_noise_lies_along_the_heading_whatever_the_heading() {
        let params = EkfParams::default();
        let along = process_noise(0.0, &params);
        for theta in [0.3, PI / 4.0, 2.0, -2.7] {
            let (s, c) = f64::sin_cos(theta);
            let rot = Matrix2::new(c, -s, s, c);
            let q = process_noise(theta, &params);
            let position: Matrix2<f64> = q.fixed_view::<2, 2>(0, 0).into_owned();
            let expected = rot * along.fixed_view::<2, 2>(0, 0) * rot.transpose();
            assert!(
                (position - expected).norm() < 1e-18,
                "θ = {theta}: {position} vs {expected}"
            );
            // Across the heading only the floor.
            let across = Vector2::new(-s, c);
            let sideways = across.dot(&(position * across));
            assert!(
                (sideways - POSITION_NOISE_FLOOR).abs() < 1e-18,
                "θ = {theta}"
            );
        }
    }

    #[test]
    fn tick_mean_encoders_do_not_lag_an_acceleration() {
        // From rest at a constant 0.4 m/s², noiseless: the encoders report
        // each tick's mean speed, V − a·T/2, and the accelerometer a.
        let robot = small();
        let accel = 0.4;
        let run = |window: f64| {
            let mut ekf = Ekf::new(
                RobotState::at_rest(0.0, 0.0, 0.0),
                &EkfParams::default(),
                robot,
            );
            let mut v = 0.0;
            for _ in 0..20 {
                ekf.predict(accel, DT).unwrap();
                v += accel * DT;
                let (l, r) = robot.wheel_speeds(v - accel * DT / 2.0, 0.0);
                ekf.update_odometry(l, r, 0.0, accel, window).unwrap();
            }
            ekf.state().v - v
        };
        let (modelled, lagging) = (run(DT), run(0.0));
        assert!(modelled.abs() < 1e-4, "speed error {modelled} m/s");
        // Read as the speed now, the means pull V towards a·T/2 = 0.01 m/s
        // behind the truth.
        assert!(lagging < -2e-3, "speed error {lagging} m/s");
    }
}
