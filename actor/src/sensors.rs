//! Force-sensor imperfections: seeded Gaussian noise and a constant bias on measured forces.
//!
//! The noise is drawn from a ChaCha generator seeded once, so the same seed gives the same
//! noise sequence. Torques are left exact; only force components are perturbed.

use crate::params::SensorParams;
use controller::Wrench;
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// Noise and bias added to every force a sensor reports.
#[derive(Debug)]
pub struct ForceNoise {
    std: f64,
    bias: Vector3<f64>,
    rng: StdRng,
}

impl ForceNoise {
    /// Noise per `params`, its generator seeded with `seed`.
    pub fn new(params: &SensorParams, seed: u64) -> Self {
        Self {
            std: params.force_noise_std,
            bias: params.force_bias,
            rng: StdRng::seed_from_u64(seed),
        }
    }

    /// `w` as a sensor reports it: force plus bias plus N(0, std²) per component.
    pub fn apply(&mut self, w: &Wrench) -> Wrench {
        let mut force = w.force + self.bias;
        if self.std > 0.0 {
            for f in force.iter_mut() {
                *f += self.std * self.standard_normal();
            }
        }
        Wrench::new(force, w.torque)
    }

    /// One standard normal sample (Box-Muller).
    fn standard_normal(&mut self) -> f64 {
        // 1 - [0, 1) is in (0, 1], so the logarithm is finite.
        let u1 = 1.0 - self.rng.random::<f64>();
        let u2 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(std: f64, bias: [f64; 3]) -> SensorParams {
        SensorParams {
            force_noise_std: std,
            force_bias: Vector3::from(bias),
        }
    }

    #[test]
    fn noise_has_the_configured_moments() {
        let mut noise = ForceNoise::new(&params(2.0, [0.5, -1.0, 0.0]), 7);
        let n = 20_000;
        let (mut sum, mut sq) = (Vector3::zeros(), Vector3::zeros());
        for _ in 0..n {
            let f = noise.apply(&Wrench::zero()).force;
            sum += f;
            sq += f.component_mul(&f);
        }
        let mean = sum / n as f64;
        let var = sq / n as f64 - mean.component_mul(&mean);
        assert!(
            (mean - Vector3::new(0.5, -1.0, 0.0)).amax() < 0.05,
            "mean {mean}"
        );
        assert!(
            (var.map(f64::sqrt) - Vector3::repeat(2.0)).amax() < 0.05,
            "std {var}"
        );
    }

    #[test]
    fn same_seed_same_noise_and_torque_untouched() {
        let w = Wrench::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(4.0, 5.0, 6.0));
        let mut a = ForceNoise::new(&params(1.0, [0.0; 3]), 3);
        let mut b = ForceNoise::new(&params(1.0, [0.0; 3]), 3);
        for _ in 0..10 {
            let (x, y) = (a.apply(&w), b.apply(&w));
            assert_eq!(x, y);
            assert_eq!(x.torque, w.torque);
        }
        let exact = ForceNoise::new(&params(0.0, [0.0; 3]), 3).apply(&w);
        assert_eq!(exact, w);
    }
}
