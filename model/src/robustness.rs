//! The per-tick models of what (4.4) and §1.3 add to the plant, built once from a scenario's
//! `[[disturbance]]`, `[plant.friction]` and `[sensor]` sections
//! ([`scenario::DisturbanceSpec`](crate::scenario::DisturbanceSpec) and the rest):
//!
//! - [`Disturbance`]: `d(t_n)` of `M(q) q̈ + h(q, q̇) = u + d` (4.4), the sum of the terms,
//!   held over the step from tick n to n + 1;
//! - [`Friction`]: `τ_f(q̇) = b ⊙ q̇ + c ⊙ tanh(q̇ / v_s)`, subtracted from the torque at every
//!   integration stage;
//! - [`Sensor`]: the measured `qm`, `q̇m` the controller sees at each tick.
//!
//! Each is evaluated in tick order, once per tick, and allocates nothing after construction;
//! every random draw comes from a ChaCha8 generator seeded by the scenario, so a run is the
//! same in every mode.
//!
//! The band-limited noise is white Gaussian noise through a first-order low-pass filter,
//! discretised exactly at the tick: `y_{n+1} = a·y_n + √(1 − a²)·σ·w_n`, `a = e^{−2π·B·dt}`,
//! `w_n ~ N(0, 1)`, started from its stationary law `y_0 = σ·w_0`. Its RMS is `σ` at every
//! tick and its spectrum falls off at 20 dB per decade above the bandwidth `B`.

use nalgebra::SVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::arm::JointState;
use crate::dynamics::spatial::RigidInertia;
use crate::scenario::{
    inertia_matrix, window_ticks, DisturbanceKind, FrictionConfig, PayloadSpec, Scenario, SensorConfig,
    VelocityMeasurement,
};

/// A `[[payload]]`'s spatial inertia about the last link's frame origin, in its coordinates:
/// `mass` at `xyz` with `inertia` about its centre of mass.
pub fn payload_inertia(p: &PayloadSpec) -> RigidInertia {
    let c = p.xyz.unwrap_or([0.0; 3]);
    let i = p.inertia.map_or(nalgebra::Matrix3::zeros(), |i| inertia_matrix(&i));
    RigidInertia::from_com(p.mass, nalgebra::Vector3::new(c[0], c[1], c[2]), i)
}

/// One term of `d(t)`, resolved for the arm and the tick.
#[derive(Debug, Clone)]
struct Term<const N: usize> {
    /// First tick, `round(t/dt)`.
    start: u64,
    /// First tick past it.
    end: u64,
    amplitude: SVector<f64, N>,
    shape: Shape<N>,
}

/// A term's time course. The noise's generator makes its variant the largest; there is one
/// per term, made once.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
enum Shape<const N: usize> {
    Constant,
    /// `sin(ω·(t_n − t_start) + φ)`.
    Sine {
        omega_dt: f64,
        phase: f64,
    },
    /// The filtered noise: its state at tick `next − 1`, and the filter's pole.
    Noise {
        rng: ChaCha8Rng,
        y: SVector<f64, N>,
        next: u64,
        a: f64,
        b: f64,
    },
    /// `(n − start) / ticks`, capped at 1.
    Ramp {
        ticks: f64,
    },
}

/// `d(t)` of (4.4): the sum of a scenario's `[[disturbance]]` terms.
#[derive(Debug, Clone)]
pub struct Disturbance<const N: usize> {
    terms: Vec<Term<N>>,
}

impl<const N: usize> Disturbance<N> {
    /// The terms of `scenario` (validated), or `None` when it has none.
    pub fn of_scenario(scenario: &Scenario) -> Option<Self> {
        if scenario.disturbances.is_empty() {
            return None;
        }
        let dt = scenario.dt;
        let terms = scenario
            .disturbances
            .iter()
            .map(|s| {
                let (start, mut end) = window_ticks(s.t, s.until, dt);
                let shape = match s.kind {
                    DisturbanceKind::Constant => Shape::Constant,
                    DisturbanceKind::Sine => Shape::Sine {
                        omega_dt: 2.0 * std::f64::consts::PI * s.frequency_hz.unwrap_or(0.0) * dt,
                        phase: s.phase.unwrap_or(0.0),
                    },
                    DisturbanceKind::Noise => {
                        let a = (-2.0 * std::f64::consts::PI * s.bandwidth_hz.unwrap_or(0.0) * dt).exp();
                        Shape::Noise {
                            rng: ChaCha8Rng::seed_from_u64(s.seed.unwrap_or(0)),
                            y: SVector::zeros(),
                            next: start,
                            a,
                            b: (1.0 - a * a).sqrt(),
                        }
                    }
                    DisturbanceKind::Impulse => {
                        let ticks = ((s.duration.unwrap_or(0.0) / dt).round() as u64).max(1);
                        end = end.min(start.saturating_add(ticks));
                        Shape::Constant
                    }
                    DisturbanceKind::Ramp => Shape::Ramp { ticks: ((s.duration.unwrap_or(0.0) / dt).round()).max(1.0) },
                };
                Term { start, end, amplitude: s.amplitude.to_vector::<N>(), shape }
            })
            .collect();
        Some(Self { terms })
    }

    /// `d(t_k)`, the disturbance applied over the step from tick `k` to `k + 1`. Called for
    /// every tick in order (a noise term draws once per tick of its window).
    pub fn at(&mut self, k: u64) -> SVector<f64, N> {
        let mut d = SVector::zeros();
        for term in &mut self.terms {
            if k < term.start || k >= term.end {
                continue;
            }
            let n = (k - term.start) as f64;
            match &mut term.shape {
                Shape::Constant => d += term.amplitude,
                Shape::Sine { omega_dt, phase } => d += term.amplitude * (*omega_dt * n + *phase).sin(),
                Shape::Ramp { ticks } => d += term.amplitude * (n / *ticks).min(1.0),
                Shape::Noise { rng, y, next, a, b } => {
                    while *next <= k {
                        let w = SVector::<f64, N>::from_fn(|_, _| StandardNormal.sample(rng));
                        *y = if *next == term.start { w } else { *y * *a + w * *b };
                        *next += 1;
                    }
                    d += y.component_mul(&term.amplitude);
                }
            }
        }
        d
    }
}

/// `[plant.friction]`: `τ_f(q̇) = b ⊙ q̇ + c ⊙ tanh(q̇ / v_s)` per joint, opposing the motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Friction<const N: usize> {
    /// Viscous coefficients `b`, N·m·s/rad.
    pub viscous: SVector<f64, N>,
    /// Coulomb levels `c`, N·m.
    pub coulomb: SVector<f64, N>,
    /// The tanh's velocity scale `v_s`, rad/s.
    pub velocity_scale: f64,
}

impl<const N: usize> Friction<N> {
    /// The friction of `[plant.friction]`.
    pub fn of_config(c: &FrictionConfig) -> Self {
        Self { viscous: c.viscous.to_vector(), coulomb: c.coulomb.to_vector(), velocity_scale: c.velocity_scale }
    }

    /// `τ_f(q̇)`, the torque friction takes from the joints.
    #[inline]
    pub fn torque(&self, qd: &SVector<f64, N>) -> SVector<f64, N> {
        let v = self.velocity_scale;
        SVector::from_fn(|i, _| self.viscous[i] * qd[i] + self.coulomb[i] * (qd[i] / v).tanh())
    }
}

/// `[sensor]`: `qm = Δ ⊙ round((q + n) ⊘ Δ)` with `Δ = 2π / counts_per_rev` and
/// `n ~ N(0, noise_rms²)`; `q̇m` the true `q̇` or `v_k = α·v_{k−1} + (1 − α)·(qm_k − qm_{k−1})/dt`,
/// `α = e^{−2π·f_c·dt}`, `v_0 = 0`.
#[derive(Debug, Clone)]
pub struct Sensor<const N: usize> {
    /// `Δ` per joint, rad (0: not quantised).
    quantum: SVector<f64, N>,
    /// The noise's RMS per joint (None: none).
    noise: Option<(SVector<f64, N>, ChaCha8Rng)>,
    /// The filtered difference's `α` (None: the true velocity).
    alpha: Option<f64>,
    dt: f64,
    /// The last measurement (position, filtered velocity) and its tick.
    last: Option<(u64, SVector<f64, N>, SVector<f64, N>)>,
}

impl<const N: usize> Sensor<N> {
    /// The sensor of `scenario`, or `None` without a `[sensor]`.
    pub fn of_scenario(scenario: &Scenario) -> Option<Self> {
        scenario.sensor.as_ref().map(|s| Self::of_config(s, scenario.dt))
    }

    /// The sensor of `[sensor]` at tick length `dt`.
    pub fn of_config(c: &SensorConfig, dt: f64) -> Self {
        let quantum = c
            .counts_per_rev
            .as_ref()
            .map_or(SVector::zeros(), |n| n.to_vector::<N>().map(|n| 2.0 * std::f64::consts::PI / n));
        let noise = c
            .noise_rms
            .as_ref()
            .filter(|n| n.written().iter().any(|v| *v != 0.0))
            .map(|n| (n.to_vector::<N>(), ChaCha8Rng::seed_from_u64(c.seed)));
        let alpha = match c.velocity {
            VelocityMeasurement::True => None,
            VelocityMeasurement::Filtered => {
                Some((-2.0 * std::f64::consts::PI * c.cutoff_hz.unwrap_or(f64::INFINITY) * dt).exp())
            }
        };
        Self { quantum, noise, alpha, dt, last: None }
    }

    /// The measurement of the true state `x` at tick `k` (called once per tick, in order).
    pub fn measure(&mut self, k: u64, x: &JointState<N>) -> JointState<N> {
        let mut q = x.q;
        if let Some((rms, rng)) = &mut self.noise {
            for i in 0..N {
                let w: f64 = StandardNormal.sample(rng);
                q[i] += rms[i] * w;
            }
        }
        for i in 0..N {
            let d = self.quantum[i];
            if d > 0.0 {
                q[i] = (q[i] / d).round() * d;
            }
        }
        let qd = match (self.alpha, self.last) {
            (None, _) => x.qd,
            (Some(_), None) => SVector::zeros(),
            (Some(a), Some((j, q_prev, v_prev))) => {
                let h = (k.saturating_sub(j)).max(1) as f64 * self.dt;
                v_prev * a + (q - q_prev) * ((1.0 - a) / h)
            }
        };
        self.last = Some((k, q, qd));
        JointState { q, qd }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{DisturbanceSpec, PerJoint};

    fn spec(kind: DisturbanceKind) -> DisturbanceSpec {
        DisturbanceSpec { kind, ..DisturbanceSpec::constant(0.1, PerJoint::Each(vec![2.0, -1.0])) }
    }

    /// Each kind's time course at its ticks: start at round(t/dt), end exclusive at
    /// round(until/dt), overlapping terms add.
    #[test]
    fn the_terms_follow_their_kinds_and_add() {
        let mut s = Scenario { dt: 0.01, ..Scenario::default() };
        let sine = DisturbanceSpec {
            frequency_hz: Some(5.0),
            phase: Some(0.5),
            until: Some(0.3),
            ..spec(DisturbanceKind::Sine)
        };
        let impulse = DisturbanceSpec { duration: Some(0.03), ..spec(DisturbanceKind::Impulse) };
        let ramp = DisturbanceSpec { duration: Some(0.1), t: Some(0.2), ..spec(DisturbanceKind::Ramp) };
        s.disturbances = vec![spec(DisturbanceKind::Constant), sine];
        let mut d = Disturbance::<2>::of_scenario(&s).unwrap();
        assert_eq!(d.at(9), SVector::<f64, 2>::zeros(), "before t");
        assert_eq!(d.at(10)[0], 2.0 + 2.0 * 0.5f64.sin());
        let w = 2.0 * std::f64::consts::PI * 5.0 * 0.01;
        assert_eq!(d.at(15)[1], -1.0 + -(w * 5.0 + 0.5).sin());
        assert_eq!(d.at(30), SVector::from([2.0, -1.0]), "the sine ended at round(until/dt)");
        s.disturbances = vec![impulse];
        let mut d = Disturbance::<2>::of_scenario(&s).unwrap();
        let on: Vec<u64> = (0..20).filter(|&k| d.at(k)[0] != 0.0).collect();
        assert_eq!(on, [10, 11, 12]);
        s.disturbances = vec![ramp];
        let mut d = Disturbance::<2>::of_scenario(&s).unwrap();
        assert_eq!(d.at(20)[0], 0.0);
        assert_eq!(d.at(25)[0], 1.0);
        assert_eq!(d.at(40)[0], 2.0);
    }

    /// The noise: its RMS is the amplitude, its lag-one correlation the filter's pole, and a
    /// seed gives the same draws.
    #[test]
    fn the_noise_has_its_rms_and_bandwidth_and_repeats_from_its_seed() {
        let mut s = Scenario { dt: 0.001, ..Scenario::default() };
        let noise = DisturbanceSpec {
            t: Some(0.0),
            bandwidth_hz: Some(10.0),
            seed: Some(7),
            amplitude: PerJoint::Each(vec![3.0, 0.5]),
            ..spec(DisturbanceKind::Noise)
        };
        s.disturbances = vec![noise];
        let mut d = Disturbance::<2>::of_scenario(&s).unwrap();
        let n = 400_000u64;
        let xs: Vec<SVector<f64, 2>> = (0..n).map(|k| d.at(k)).collect();
        let rms = |j: usize| (xs.iter().map(|x| x[j] * x[j]).sum::<f64>() / n as f64).sqrt();
        assert!((rms(0) - 3.0).abs() < 0.1, "{}", rms(0));
        assert!((rms(1) - 0.5).abs() < 0.02, "{}", rms(1));
        let lag1 = xs.windows(2).map(|w| w[0][0] * w[1][0]).sum::<f64>() / (n as f64 * rms(0) * rms(0));
        let a = (-2.0 * std::f64::consts::PI * 10.0 * 0.001f64).exp();
        assert!((lag1 - a).abs() < 0.005, "{lag1} against {a}");
        let mut again = Disturbance::<2>::of_scenario(&s).unwrap();
        assert!((0..1000).all(|k| again.at(k) == xs[k as usize]));
    }

    /// The smooth Coulomb term is odd, below its level, and near it past a few velocity scales.
    #[test]
    fn friction_is_viscous_plus_smooth_coulomb() {
        let f = Friction::<1> { viscous: SVector::from([0.5]), coulomb: SVector::from([2.0]), velocity_scale: 0.01 };
        assert_eq!(f.torque(&SVector::from([0.0]))[0], 0.0);
        let t = f.torque(&SVector::from([1.0]))[0];
        assert!((t - 2.5).abs() < 1e-12, "{t}");
        assert_eq!(f.torque(&SVector::from([-0.3]))[0], -f.torque(&SVector::from([0.3]))[0]);
    }

    /// Quantised positions are multiples of 2π/counts; the filtered difference of a ramp
    /// converges to its slope.
    #[test]
    fn the_sensor_quantises_and_filters() {
        let c = SensorConfig {
            counts_per_rev: Some(PerJoint::Same(4096.0)),
            velocity: VelocityMeasurement::Filtered,
            cutoff_hz: Some(20.0),
            ..SensorConfig::default()
        };
        let mut s = Sensor::<2>::of_config(&c, 0.001);
        let delta = 2.0 * std::f64::consts::PI / 4096.0;
        let mut mean = SVector::<f64, 2>::zeros();
        for k in 0..2000u64 {
            let t = k as f64 * 0.001;
            let x = JointState { q: SVector::from([0.3 + 1.5 * t, -2.0 * t]), qd: SVector::from([1.5, -2.0]) };
            let last = s.measure(k, &x);
            if k >= 1000 {
                mean += last.qd / 1000.0;
            }
            for i in 0..2 {
                let m = last.q[i] / delta;
                assert!((m - m.round()).abs() < 1e-9, "{} not a multiple of Δ", last.q[i]);
                assert!((last.q[i] - x.q[i]).abs() <= delta / 2.0 + 1e-15);
            }
        }
        assert!((mean[0] - 1.5).abs() < 0.01 && (mean[1] + 2.0).abs() < 0.01, "{mean:?}");
    }
}
