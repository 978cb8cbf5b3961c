//! The discretised impedance filter (paper Eq. 6) against the continuous second-order solution.

use controller::error::ControlError;
use controller::impedance::{ImpedanceFilter, ImpedanceParams};
use nalgebra::SVector;
use proptest::prelude::*;

const T: f64 = 0.002;

/// The exact solution of `m x'' + b x' + k x = e` (constant e) from `x(0) = x0, x'(0) = v0`.
///
/// Reference: the textbook homogeneous solutions plus the particular `e/k`, by damping ratio.
fn analytic(m: f64, b: f64, k: f64, e: f64, x0: f64, v0: f64, t: f64) -> f64 {
    let xs = e / k;
    let y0 = x0 - xs;
    let wn = (k / m).sqrt();
    let zeta = b / (2.0 * (k * m).sqrt());
    let y = if (zeta - 1.0).abs() < 1e-12 {
        // Critically damped: y = (c1 + c2 t) e^{-wn t}.
        let c2 = v0 + wn * y0;
        (y0 + c2 * t) * (-wn * t).exp()
    } else if zeta < 1.0 {
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        let c2 = (v0 + zeta * wn * y0) / wd;
        (-zeta * wn * t).exp() * (y0 * (wd * t).cos() + c2 * (wd * t).sin())
    } else {
        let s = (zeta * zeta - 1.0).sqrt();
        let (r1, r2) = (-wn * (zeta - s), -wn * (zeta + s));
        let c1 = (v0 - r2 * y0) / (r1 - r2);
        let c2 = y0 - c1;
        c1 * (r1 * t).exp() + c2 * (r2 * t).exp()
    };
    xs + y
}

fn params1(m: f64, b: f64, k: f64) -> ImpedanceParams<1> {
    ImpedanceParams {
        m: SVector::from([m]),
        b: SVector::from([b]),
        k: SVector::from([k]),
    }
}

/// Largest error of the filter's step response against the continuous one over `steps`,
/// relative to the steady state.
fn step_response_error(m: f64, b: f64, k: f64, steps: usize) -> f64 {
    let e = 10.0;
    let p = params1(m, b, k);
    let mut f = ImpedanceFilter::<1>::new(T);
    let mut worst: f64 = 0.0;
    for n in 0..steps {
        let x = f.step(&SVector::from([e]), &p).unwrap()[0];
        // Tustin sees the step's leading edge as a ramp over the previous period, so its
        // samples sit half a period early: compare against the continuous response at (n+½)T.
        let exact = analytic(m, b, k, e, 0.0, 0.0, (n as f64 + 0.5) * T);
        worst = worst.max((x - exact).abs() / (e / k));
    }
    worst
}

#[test]
fn step_response_matches_continuous_underdamped() {
    // zeta = 0.3 at wn = 31.6 rad/s.
    let err = step_response_error(1.0, 0.6 * 1000f64.sqrt(), 1000.0, 1000);
    assert!(err < 2e-3, "relative error {err:e}");
}

#[test]
fn step_response_matches_continuous_critically_damped() {
    let err = step_response_error(1.0, 2.0 * 1000f64.sqrt(), 1000.0, 1000);
    assert!(err < 2e-3, "relative error {err:e}");
}

#[test]
fn step_response_matches_continuous_overdamped() {
    let err = step_response_error(1.0, 6.0 * 1000f64.sqrt(), 1000.0, 1000);
    assert!(err < 2e-3, "relative error {err:e}");
}

#[test]
fn the_reference_solution_satisfies_the_ode() {
    // Guards the reference itself: residual of m x'' + b x' + k x - e by central differences.
    for (m, b, k) in [
        (1.0, 19.0, 1000.0),
        (1.0, 63.245553203367585, 1000.0),
        (2.0, 400.0, 500.0),
    ] {
        let h = 1e-5;
        for i in 1..50 {
            let t = i as f64 * 0.01;
            let x = |t| analytic(m, b, k, 3.0, 0.01, -0.2, t);
            let (xm, x0, xp) = (x(t - h), x(t), x(t + h));
            let res = m * (xp - 2.0 * x0 + xm) / (h * h) + b * (xp - xm) / (2.0 * h) + k * x0 - 3.0;
            assert!(res.abs() < 1e-4, "residual {res} at t={t} for {m},{b},{k}");
        }
        let x = |t| analytic(m, b, k, 3.0, 0.01, -0.2, t);
        assert!((x(0.0) - 0.01).abs() < 1e-12);
        assert!(((x(h) - x(-h)) / (2.0 * h) + 0.2).abs() < 1e-6);
    }
}

proptest! {
    #[test]
    fn steady_state_is_force_over_stiffness(
        m in 0.1f64..10.0, zeta in 0.5f64..3.0, k in 10.0f64..1e4, e in -100.0f64..100.0,
    ) {
        let b = 2.0 * zeta * (k * m).sqrt();
        let p = params1(m, b, k);
        let mut f = ImpedanceFilter::<1>::new(T);
        // Settle for 40 time constants of the slowest mode.
        let wn = (k / m).sqrt();
        let slow = wn * (zeta - (zeta * zeta - 1.0).max(0.0).sqrt());
        let steps = ((40.0 / slow) / T).ceil() as usize;
        let mut x = 0.0;
        for _ in 0..steps.min(2_000_000) {
            x = f.step(&SVector::from([e]), &p).unwrap()[0];
        }
        prop_assert!((x - e / k).abs() <= 1e-9 * (e / k).abs().max(1e-9), "{x} vs {}", e / k);
    }
}

#[test]
fn switching_parameters_continues_from_the_current_state() {
    // Settle under K = 500, then switch to K = 2000 and B for zeta = 0.7: the filter must carry
    // on from x = E/500 at rest, matching the continuous solution from that state, no jump.
    // (As in the step response, Tustin's samples lead the continuous solution by half a period.)
    let (m, e) = (1.0, 20.0);
    let mut f = ImpedanceFilter::<1>::new(T);
    let soft = params1(m, 2.0 * 500f64.sqrt(), 500.0);
    for _ in 0..5000 {
        f.step(&SVector::from([e]), &soft).unwrap();
    }
    let x0 = f.output()[0];
    assert!((x0 - e / 500.0).abs() < 1e-9);
    let k2 = 2000.0;
    let stiff = params1(m, 1.4 * (k2 * m).sqrt(), k2);
    let mut prev = x0;
    let mut worst_jump: f64 = 0.0;
    let mut worst_err: f64 = 0.0;
    for n in 1..=1000 {
        let x = f.step(&SVector::from([e]), &stiff).unwrap()[0];
        worst_jump = worst_jump.max((x - prev).abs());
        let exact = analytic(m, stiff.b[0], k2, e, x0, 0.0, (n as f64 + 0.5) * T);
        worst_err = worst_err.max((x - exact).abs());
        prev = x;
    }
    let span = e / 500.0 - e / k2;
    assert!(
        worst_err < 2e-3 * span,
        "error {worst_err:e} of span {span:e}"
    );
    // The largest change in one period is what the continuous motion covers in one period
    // at most (peak speed × T), not a jump.
    let peak_speed = span * (k2 / m).sqrt();
    assert!(worst_jump < peak_speed * T, "jump {worst_jump:e}");
    assert!((f.output()[0] - e / k2).abs() < 1e-3 * span);
}

#[test]
fn non_finite_input_is_an_error_and_leaves_the_state() {
    let p = params1(1.0, 60.0, 1000.0);
    let mut a = ImpedanceFilter::<1>::new(T);
    let mut b = ImpedanceFilter::<1>::new(T);
    for _ in 0..10 {
        a.step(&SVector::from([5.0]), &p).unwrap();
        b.step(&SVector::from([5.0]), &p).unwrap();
    }
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert_eq!(
            a.step(&SVector::from([bad]), &p),
            Err(ControlError::NonFinite {
                input: "force error"
            })
        );
    }
    assert_eq!(a, b, "a rejected input must not touch the state");
    let x = a.step(&SVector::from([5.0]), &p).unwrap();
    assert_eq!(x, b.step(&SVector::from([5.0]), &p).unwrap());
}

#[test]
fn invalid_parameters_are_errors() {
    let mut f = ImpedanceFilter::<1>::new(T);
    let e = SVector::from([1.0]);
    assert!(matches!(
        f.step(&e, &params1(0.0, 1.0, 1.0)),
        Err(ControlError::OutOfRange { name: "M", .. })
    ));
    assert!(matches!(
        f.step(&e, &params1(1.0, -1.0, 1.0)),
        Err(ControlError::OutOfRange { name: "B", .. })
    ));
    assert!(matches!(
        f.step(&e, &params1(1.0, 1.0, f64::NAN)),
        Err(ControlError::NonFinite { input: "K" })
    ));
    assert_eq!(f.output()[0], 0.0);
}

#[test]
fn axes_are_independent() {
    let p = ImpedanceParams::<3> {
        m: SVector::from([1.0, 1.0, 1.0]),
        b: SVector::from([60.0, 120.0, 30.0]),
        k: SVector::from([1000.0, 2000.0, 500.0]),
    };
    let mut f3 = ImpedanceFilter::<3>::new(T);
    let mut f1 = [ImpedanceFilter::<1>::new(T); 3];
    let e = SVector::from([3.0, -2.0, 7.0]);
    for _ in 0..200 {
        let x = f3.step(&e, &p).unwrap();
        for i in 0..3 {
            let xi = f1[i]
                .step(&SVector::from([e[i]]), &params1(p.m[i], p.b[i], p.k[i]))
                .unwrap();
            assert_eq!(x[i], xi[0]);
        }
    }
}
