//! The bench entry points: the update rate, and the arguments the PyTorch script gets.

use learner::LearnerParams;
use learner::bench::{LAC_SPACES, TORCH_UPDATE_PY, torch_args, update_rate};

use crate::common::{SPACES, small_params};

#[test]
fn update_rate_times_real_updates() {
    let rate = update_rate(&small_params(), SPACES, 0.2).unwrap();
    assert!(rate.updates > 10 && rate.seconds >= 0.2, "{rate:?}");
    assert!((rate.updates_per_s - rate.updates as f64 / rate.seconds).abs() < 1e-9);
    assert_eq!(rate.threads, 1);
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
