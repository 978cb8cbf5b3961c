//! SAC and TD3 against an independent PyTorch implementation: `bench/torch_reference.py` builds
//! the same networks as `torch.nn` modules, fills weights, a batch and the policy noise from
//! closed-form formulas implemented again below, runs two updates in float64 and printed
//! `tests/reference/updates.json` (the command is in its `_comment`). Losses, per-tensor
//! gradient norms and entries, and the parameters after both updates must agree to 1e-4
//! relative (entries: relative to the larger of the value and the tensor's RMS).

use std::collections::HashMap;

use learner::bench::LAC_SPACES;
use learner::params::ParamStore;
use learner::{Algorithm, Batch, Learner, LearnerParams};
use serde_json::Value;

const FIXTURE: &str = include_str!("../reference/updates.json");
const B: usize = 16;
const TOL: f64 = 1e-4;

fn wave(n: usize, phase: f64, step: f64, amp: f64) -> Vec<f32> {
    (0..n)
        .map(|k| (amp * (phase + step * k as f64).sin()) as f32)
        .collect()
}

fn fill_by_formula(learner: &mut Learner) {
    let mut names: Vec<String> = learner
        .actor_params()
        .infos()
        .iter()
        .chain(learner.critic_params().infos())
        .map(|i| i.name.clone())
        .collect();
    names.sort();
    let index: HashMap<String, usize> =
        names.into_iter().enumerate().map(|(t, n)| (n, t)).collect();
    learner.reinit(|name, shape, values| {
        let t = index[name] as f64;
        let scale = if shape.len() == 2 {
            0.5 / (shape[1] as f64).sqrt()
        } else {
            0.1
        };
        values.copy_from_slice(&wave(values.len(), 0.37 + 1.9 * t, 0.713, scale));
    });
}

fn batch() -> Batch {
    let s = LAC_SPACES;
    let f = s.force_steps * s.force_channels;
    let mut b = Batch::zeros(B, &s);
    b.motion = wave(B * s.motion_dim, 1.1, 0.37, 1.0);
    b.forces = wave(B * f, 2.3, 0.21, 5.0);
    b.action = wave(B * s.action_dim, 0.7, 0.53, 0.9);
    b.reward = wave(B, 0.2, 1.3, 1.0);
    b.done = (0..B).map(|k| if k % 5 == 4 { 1.0 } else { 0.0 }).collect();
    b.next_motion = wave(B * s.motion_dim, 1.9, 0.41, 1.0);
    b.next_forces = wave(B * f, 0.4, 0.29, 5.0);
    b
}

fn noise(update: usize, next: bool, amp: f64) -> Vec<f32> {
    let n = B * LAC_SPACES.action_dim;
    let (phase, step) = if next { (0.9, 0.77) } else { (2.1, 0.67) };
    wave(n, phase + 0.5 * update as f64, step, amp)
}

fn learner(algorithm: Algorithm) -> Learner {
    let params = LearnerParams {
        algorithm,
        batch_size: B,
        replay_capacity: 10,
        ..LearnerParams::paper()
    };
    let mut l = Learner::new(&params, LAC_SPACES, 11).unwrap();
    fill_by_formula(&mut l);
    l
}

fn close(what: &str, got: f64, want: f64, scale: f64) {
    let err = (got - want).abs() / want.abs().max(scale);
    assert!(
        err <= TOL,
        "{what}: {got:.9e} vs torch {want:.9e} (relative {err:.1e})"
    );
}

/// Compares `values` with a `{norm, at: [[index, value]...]}` summary.
fn summary(what: &str, values: &[f32], want: &Value) {
    let norm = values
        .iter()
        .map(|&v| f64::from(v).powi(2))
        .sum::<f64>()
        .sqrt();
    let want_norm = want["norm"].as_f64().unwrap();
    close(&format!("{what} norm"), norm, want_norm, 1e-12);
    let rms = want_norm / (values.len() as f64).sqrt();
    for e in want["at"].as_array().unwrap() {
        let i = e[0].as_u64().unwrap() as usize;
        close(
            &format!("{what}[{i}]"),
            f64::from(values[i]),
            e[1].as_f64().unwrap(),
            rms,
        );
    }
}

fn stores(store: &ParamStore, data: &[f32], want: &Value, what: &str) {
    for info in store.infos() {
        let w = &want[&info.name];
        assert!(!w.is_null(), "{what}: torch has no `{}`", info.name);
        summary(&format!("{what} {}", info.name), info.slot.of(data), w);
    }
}

#[test]
fn checkpoint_names_and_shapes_are_torch_state_dict_keys() {
    let fixture: Value = serde_json::from_str(FIXTURE).unwrap();
    let torch = fixture["names"].as_object().unwrap();
    let l = learner(Algorithm::Sac);
    let ours: Vec<(String, Vec<usize>)> = l
        .actor_params()
        .infos()
        .iter()
        .chain(l.critic_params().infos())
        .map(|i| (i.name.clone(), i.shape.clone()))
        .collect();
    assert_eq!(ours.len(), torch.len(), "tensor count");
    for (name, shape) in ours {
        let t: Vec<usize> = torch[&name]
            .as_array()
            .unwrap_or_else(|| panic!("torch has no {name}"))
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(shape, t, "{name}");
    }
}

#[test]
fn sac_updates_match_pytorch() {
    let fixture: Value = serde_json::from_str(FIXTURE).unwrap();
    let want = &fixture["sac"];
    let mut l = learner(Algorithm::Sac);
    let b = batch();
    for u in 0..2 {
        let r = l
            .update_with_noise(&b, &noise(u, true, 1.2), &noise(u, false, 1.2))
            .unwrap();
        let w = &want["updates"][u];
        close(
            &format!("update {u} critic loss"),
            r.critic_loss,
            w["critic_loss"].as_f64().unwrap(),
            0.0,
        );
        close(
            &format!("update {u} actor loss"),
            r.actor_loss.unwrap(),
            w["actor_loss"].as_f64().unwrap(),
            0.0,
        );
        close(
            &format!("update {u} alpha loss"),
            r.alpha_loss.unwrap(),
            w["alpha_loss"].as_f64().unwrap(),
            0.0,
        );
        close(
            &format!("update {u} alpha"),
            r.alpha,
            w["alpha"].as_f64().unwrap(),
            0.0,
        );
        stores(
            l.critic_params(),
            l.critic_grads(),
            &w["critic_grads"],
            &format!("update {u} grad"),
        );
        stores(
            l.actor_params(),
            l.actor_grads(),
            &w["actor_grads"],
            &format!("update {u} grad"),
        );
    }
    let fin = &want["final"];
    stores(l.actor_params(), l.actor_params().data(), fin, "final");
    stores(l.critic_params(), l.critic_params().data(), fin, "final");
    let target = l.critic_target_params();
    stores(target, target.data(), fin, "final");
    let log_alpha = l.alpha().ln();
    close(
        "final log α",
        log_alpha,
        fin["log_alpha"]["at"][0][1].as_f64().unwrap(),
        0.0,
    );
}

#[test]
fn td3_updates_match_pytorch() {
    let fixture: Value = serde_json::from_str(FIXTURE).unwrap();
    let want = &fixture["td3"];
    let mut l = learner(Algorithm::Td3);
    let b = batch();
    for u in 0..2 {
        let r = l.update_with_noise(&b, &noise(u, true, 3.0), &[]).unwrap();
        let w = &want["updates"][u];
        close(
            &format!("update {u} critic loss"),
            r.critic_loss,
            w["critic_loss"].as_f64().unwrap(),
            0.0,
        );
        stores(
            l.critic_params(),
            l.critic_grads(),
            &w["critic_grads"],
            &format!("update {u} grad"),
        );
        match w.get("actor_loss") {
            Some(a) => {
                close(
                    &format!("update {u} actor loss"),
                    r.actor_loss.unwrap(),
                    a.as_f64().unwrap(),
                    0.0,
                );
                stores(
                    l.actor_params(),
                    l.actor_grads(),
                    &w["actor_grads"],
                    &format!("update {u} grad"),
                );
            }
            None => assert_eq!(
                r.actor_loss, None,
                "update {u}: the actor waits for the policy delay"
            ),
        }
    }
    let fin = &want["final"];
    stores(l.actor_params(), l.actor_params().data(), fin, "final");
    stores(l.critic_params(), l.critic_params().data(), fin, "final");
    let target = l.critic_target_params();
    stores(target, target.data(), fin, "final");
    let actor_target = l.actor_target_params().unwrap();
    stores(actor_target, actor_target.data(), fin, "final");
}
