//! The bench entry points: the update rate, and the arguments the PyTorch script gets.

use learner::LearnerParams;
use learner::bench::{LAC_SPACES, TORCH_UPDATE_PY, compare, torch_args, update_rate};

use crate::common::{SPACES, small_params};

#[test]
fn update_rate_times_real_updates() {
    let rate = update_rate(&small_params(), SPACES, 0.2).unwrap();
    assert!(rate.updates > 10 && rate.seconds >= 0.2, "{rate:?}");
    assert!((rate.updates_per_s - rate.updates as f64 / rate.seconds).abs() < 1e-9);
    assert_eq!(rate.threads, 1);
}

#[test]
fn a_comparison_times_every_round_and_reports_the_median() {
    let c = compare(&small_params(), SPACES, 0.3, 3).unwrap();
    assert_eq!(c.rounds.len(), 3);
    let mut ours: Vec<f64> = c.rounds.iter().map(|r| r.0).collect();
    assert!(ours.iter().all(|&r| r > 0.0), "{ours:?}");
    ours.sort_by(f64::total_cmp);
    assert_eq!(c.rust.updates_per_s, ours[1]);
    assert!(c.rust.seconds >= 0.3, "{:?}", c.rust);
    let json = c.to_json();
    assert_eq!(json["rounds"], 3);
    assert_eq!(json["round_updates_per_s"].as_array().unwrap().len(), 3);
    // The roofline: the products' FLOPs of an update, and the peak they are held against.
    assert!(c.flops_per_update() > 0.0 && json["gflop_per_update"].as_f64().unwrap() > 0.0);
    if let Some(peak) = c.fma_peak() {
        assert_eq!(c.round_fma_peaks.len(), 3);
        let (fraction, bound) = (c.peak_fraction().unwrap(), c.peak_bound().unwrap());
        assert!(peak > 0.0 && fraction > 0.0 && bound > 0.0, "{c:?}");
        assert_eq!(json["peak_bound_updates_per_s"].as_f64(), Some(bound));
    }
    // PyTorch's side: every round measured, or none and the reason.
    match &c.torch {
        Some(t) => {
            assert!(c.rounds.iter().all(|r| r.1.is_some()) && t.updates_per_s > 0.0);
            assert!(c.ratio().is_some_and(|r| r > 0.0));
        }
        None => assert!(c.torch_skipped.is_some() && c.ratio().is_none()),
    }
}

#[test]
fn the_torch_script_gets_the_same_update_on_one_thread() {
    let args = torch_args(&LearnerParams::paper(), LAC_SPACES, 5.0).join(" ");
    for expected in [
        "--algorithm sac",
        "--encoder lstm",
        "--motion-dim 37",
        "--force-steps 25",
        "--force-channels 3",
        "--action-dim 9",
        "--lstm-hidden 16",
        "--force-features 3",
        "--actor-hidden 256,256",
        "--critic-hidden 256,256",
        "--batch 128",
        "--seconds 5",
    ] {
        assert!(args.contains(expected), "{args} lacks {expected}");
    }
    assert!(TORCH_UPDATE_PY.contains("torch.set_num_threads(1)"));
    // Served rounds: one timed round per line on standard input.
    assert!(TORCH_UPDATE_PY.contains("\"--serve\""));
}

#[test]
fn a_missing_interpreter_is_an_error_naming_it() {
    let err = learner::bench::torch_update_rate(
        std::path::Path::new("/nonexistent/python"),
        &small_params(),
        SPACES,
        0.1,
    )
    .unwrap_err();
    assert!(err.to_string().contains("/nonexistent/python"), "{err}");
}
