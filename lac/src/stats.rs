//! 95 % confidence intervals for `lac report`'s comparisons: a success rate (Wilson's score
//! interval), a difference of two success rates (Newcombe's hybrid score interval) and a
//! difference of two means (Welch's t interval). Pure arithmetic on counts, means and standard
//! deviations; no IO.

use serde::Serialize;

/// The standard normal's 97.5 % quantile: a two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;

/// An estimate with its 95 % confidence interval, `lo <= estimate <= hi`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct Interval {
    pub estimate: f64,
    pub lo: f64,
    pub hi: f64,
}

impl Interval {
    /// Where the interval lies against `threshold`: wholly above, wholly below, or across it.
    pub(crate) fn side(&self, threshold: f64) -> Side {
        if self.lo > threshold {
            Side::Above
        } else if self.hi < threshold {
            Side::Below
        } else {
            Side::Across
        }
    }
}

/// Where an interval lies against a threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Side {
    Above,
    Below,
    Across,
}

/// Wilson's score interval of a success rate `successes / trials`; `None` without trials.
/// Unlike the normal approximation it stays inside [0, 1] and is not empty at 0 or n successes.
pub(crate) fn wilson(successes: usize, trials: usize) -> Option<Interval> {
    if trials == 0 || successes > trials {
        return None;
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z95 / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    Some(Interval {
        estimate: p,
        lo: (centre - half).max(0.0).min(p),
        hi: (centre + half).min(1.0).max(p),
    })
}

/// Newcombe's hybrid score interval (his method 10) of the difference of two success rates,
/// `k1 / n1 - k2 / n2`, from each rate's Wilson interval; `None` if either has no trials.
pub(crate) fn rate_difference(k1: usize, n1: usize, k2: usize, n2: usize) -> Option<Interval> {
    let (a, b) = (wilson(k1, n1)?, wilson(k2, n2)?);
    let d = a.estimate - b.estimate;
    Some(Interval {
        estimate: d,
        lo: d - ((a.estimate - a.lo).powi(2) + (b.hi - b.estimate).powi(2)).sqrt(),
        hi: d + ((a.hi - a.estimate).powi(2) + (b.estimate - b.lo).powi(2)).sqrt(),
    })
}

/// One sample's summary for [`mean_difference`]: its mean, its population standard deviation
/// (as `lac eval` reports it) and its size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Sample {
    pub mean: f64,
    pub population_std: f64,
    pub n: usize,
}

/// Welch's t interval of the difference of two means, `a.mean - b.mean`, without assuming equal
/// variances (Welch-Satterthwaite degrees of freedom); `None` if either sample has fewer than
/// two values or a non-finite figure.
pub(crate) fn mean_difference(a: Sample, b: Sample) -> Option<Interval> {
    let var_of_mean = |s: Sample| -> Option<f64> {
        let finite = s.mean.is_finite() && s.population_std.is_finite();
        (s.n >= 2 && finite).then(|| {
            let n = s.n as f64;
            s.population_std.powi(2) * n / (n - 1.0) / n
        })
    };
    let (va, vb) = (var_of_mean(a)?, var_of_mean(b)?);
    let d = a.mean - b.mean;
    let se2 = va + vb;
    if se2 == 0.0 {
        return Some(Interval {
            estimate: d,
            lo: d,
            hi: d,
        });
    }
    let dof = se2 * se2 / (va * va / (a.n as f64 - 1.0) + vb * vb / (b.n as f64 - 1.0));
    let half = t975(dof) * se2.sqrt();
    Some(Interval {
        estimate: d,
        lo: d - half,
        hi: d + half,
    })
}

/// Student's t 97.5 % quantile at `dof` degrees of freedom (at least 1): from 7 on by the
/// Cornish-Fisher expansion around the normal quantile (Abramowitz and Stegun 26.7.5), within
/// 5e-5 of the exact value; below 7, where the series is poor, the exact value at the whole
/// degrees of freedom below `dof`, as a printed table is read: a little wide, never narrow.
fn t975(dof: f64) -> f64 {
    // The exact quantiles at 1-6 degrees of freedom.
    const SMALL: [f64; 6] = [
        12.706_205, 4.302_653, 3.182_446, 2.776_445, 2.570_582, 2.446_912,
    ];
    let nu = dof.max(1.0);
    if nu < 7.0 {
        return SMALL[nu.floor() as usize - 1];
    }
    let z = Z95;
    let (z3, z5, z7, z9) = (z.powi(3), z.powi(5), z.powi(7), z.powi(9));
    let g1 = (z3 + z) / 4.0;
    let g2 = (5.0 * z5 + 16.0 * z3 + 3.0 * z) / 96.0;
    let g3 = (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / 384.0;
    let g4 = (79.0 * z9 + 776.0 * z7 + 1482.0 * z5 - 1920.0 * z3 - 945.0 * z) / 92160.0;
    z + g1 / nu + g2 / nu.powi(2) + g3 / nu.powi(3) + g4 / nu.powi(4)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn the_t_quantile_matches_the_table() {
        // Student's t 0.975 quantiles, solved from the t distribution's regularised incomplete
        // beta function with mpmath at 30 digits.
        for (dof, t) in [
            (1.0, 12.706_205),
            (2.0, 4.302_653),
            (4.0, 2.776_445),
            (5.0, 2.570_582),
            (7.0, 2.364_624),
            (10.0, 2.228_139),
            (20.0, 2.085_963),
            (38.0, 2.024_394),
            (118.0, 1.980_272),
            (1e6, 1.959_966),
        ] {
            assert!(close(t975(dof), t, 1e-4), "t975({dof}) = {}", t975(dof));
        }
        // Between whole small degrees of freedom it errs wide: t(2.5) is 3.5747.
        assert!(close(t975(2.5), 4.302_653, 1e-6));
        assert!(t975(6.5) > 2.402_002 && t975(7.0) < t975(6.99));
    }

    #[test]
    fn wilson_matches_a_worked_example_and_stays_in_the_unit_interval() {
        // 53 of 60: p = 0.8833, Wilson 95 % [0.7782, 0.9423] (the formula at 30 digits with
        // mpmath).
        let w = wilson(53, 60).expect("trials");
        assert!(close(w.estimate, 53.0 / 60.0, 1e-12));
        assert!(
            close(w.lo, 0.7782, 1e-4) && close(w.hi, 0.9423, 1e-4),
            "{w:?}"
        );
        // All successes: the interval reaches 1 and is not a point.
        let all = wilson(20, 20).expect("trials");
        assert!(
            close(all.hi, 1.0, 1e-12) && close(all.lo, 0.8389, 1e-4),
            "{all:?}"
        );
        let none = wilson(0, 20).expect("trials");
        assert!(
            close(none.lo, 0.0, 1e-12) && close(none.hi, 0.1611, 1e-4),
            "{none:?}"
        );
        assert_eq!(wilson(0, 0), None);
        assert_eq!(wilson(3, 2), None);
    }

    #[test]
    fn newcombe_matches_his_worked_example() {
        // Newcombe (1998), Statistics in Medicine 17, table II, example (a): 56/70 - 48/80,
        // method 10: 0.2000 [0.0524, 0.3339].
        let d = rate_difference(56, 70, 48, 80).expect("trials");
        assert!(close(d.estimate, 0.2, 1e-12));
        assert!(
            close(d.lo, 0.0524, 1e-4) && close(d.hi, 0.3339, 1e-4),
            "{d:?}"
        );
        // Equal rates: centred on zero, and across it.
        let eq = rate_difference(18, 20, 18, 20).expect("trials");
        assert!(close(eq.estimate, 0.0, 1e-12) && eq.side(0.0) == Side::Across);
        assert_eq!(rate_difference(1, 0, 1, 2), None);
    }

    #[test]
    fn welch_matches_a_hand_computed_interval() {
        // a: 10 values with sample std 2 (population std 2 * sqrt(9/10)), mean 12; b: 20 values
        // with sample std 4, mean 10. se^2 = 0.4 + 0.8 = 1.2, dof = 1.44 / (0.16/9 + 0.64/19)
        // = 27.98, t = 2.0485, half = 2.2440 (the t quantile solved with mpmath).
        let a = Sample {
            mean: 12.0,
            population_std: 2.0 * (0.9f64).sqrt(),
            n: 10,
        };
        let b = Sample {
            mean: 10.0,
            population_std: 4.0 * (19.0f64 / 20.0).sqrt(),
            n: 20,
        };
        let d = mean_difference(a, b).expect("enough values");
        assert!(close(d.estimate, 2.0, 1e-12));
        assert!(close(d.hi - d.estimate, 2.2440, 1e-3), "{d:?}");
        assert!(close(d.estimate - d.lo, 2.2440, 1e-3), "{d:?}");
        assert_eq!(d.side(0.0), Side::Across);
        // Swapping the samples mirrors the interval.
        let m = mean_difference(b, a).expect("enough values");
        assert!(close(m.lo, -d.hi, 1e-12) && close(m.hi, -d.lo, 1e-12));
    }

    #[test]
    fn welch_needs_two_finite_values_and_handles_no_spread() {
        let s = |mean, std, n| Sample {
            mean,
            population_std: std,
            n,
        };
        assert_eq!(mean_difference(s(1.0, 0.0, 1), s(1.0, 1.0, 5)), None);
        assert_eq!(mean_difference(s(f64::NAN, 1.0, 5), s(1.0, 1.0, 5)), None);
        let flat = mean_difference(s(3.0, 0.0, 5), s(1.0, 0.0, 5)).expect("values");
        assert_eq!((flat.lo, flat.estimate, flat.hi), (2.0, 2.0, 2.0));
        assert_eq!(flat.side(0.0), Side::Above);
        assert_eq!(flat.side(2.5), Side::Below);
    }
}
