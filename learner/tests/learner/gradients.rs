//! Every layer's backward against central finite differences, along random directions confined
//! to one tensor at a time (robust in f32, where per-entry differences drown in rounding).
//! Tolerance: 2e-3 relative, at one step for single layers; for whole networks, where ReLU kinks
//! and f32 rounding make any single step unreliable for some tensor, at the best of four steps
//! (a wrong gradient is off at every step).

use learner::layers::mlp::ParamGrads;
use learner::layers::{Linear, Lstm, Mlp, TanhGaussian};
use learner::matmul::{MatMut, MatRef, Par};
use learner::nets::{Actor, ActorMode, Critic};
use learner::params::ParamStore;
use learner::{Algorithm, EncoderKind, LearnerParams, Rng};

use crate::common::{
    SPACES, best_directional, directional, normals, rows_of, small_params, weighted,
};

const LAYER_TOL: f64 = 2e-3;
const NET_TOL: f64 = 2e-3;

#[test]
fn linear_backward_matches_finite_differences() {
    let (b, i, o) = (4, 7, 5);
    let mut rng = Rng::seed_from(1);
    let mut store = ParamStore::new();
    let lin = Linear::new(&mut store.builder("l", &mut rng), i, o);
    let mut x = normals(&mut rng, b * i);
    let c = normals(&mut rng, b * o);
    let forward = |p: &[f32], x: &[f32]| {
        let mut y = vec![0.0; b * o];
        lin.forward(p, MatRef::new(x, b, i), MatMut::new(&mut y, b, o), Par::SEQ);
        weighted(&c, &y)
    };
    let mut g = vec![0.0; store.len()];
    lin.backward_params(
        &mut g,
        MatRef::new(&x, b, i),
        MatRef::new(&c, b, o),
        Par::SEQ,
    );
    let mut dx = vec![0.0; b * i];
    lin.backward_input(
        store.data(),
        MatRef::new(&c, b, o),
        0,
        MatMut::new(&mut dx, b, i),
        false,
        Par::SEQ,
    );
    let mut p = store.data().to_vec();
    for (k, info) in store.infos().iter().enumerate() {
        let r = info.slot.offset..info.slot.offset + info.slot.len;
        let xs = x.clone();
        directional(
            &info.name,
            &mut p,
            &g,
            r,
            &mut |p| forward(p, &xs),
            k as u64,
            1e-2,
            LAYER_TOL,
        );
    }
    let p = store.data().to_vec();
    directional(
        "l input",
        &mut x,
        &dx,
        0..b * i,
        &mut |x| forward(&p, x),
        9,
        1e-2,
        LAYER_TOL,
    );

    // A column range of the input gradient equals those columns of the full one, and
    // accumulating adds.
    let mut part = vec![1.0; b * 3];
    lin.backward_input(
        store.data(),
        MatRef::new(&c, b, o),
        2,
        MatMut::new(&mut part, b, 3),
        true,
        Par::SEQ,
    );
    for row in 0..b {
        for j in 0..3 {
            assert!((part[row * 3 + j] - 1.0 - dx[row * i + 2 + j]).abs() < 1e-5);
        }
    }
}

#[test]
fn mlp_backward_matches_finite_differences() {
    let (b, dims) = (6, [6usize, 12, 9, 4]);
    for relu_last in [false, true] {
        let mut rng = Rng::seed_from(2);
        let mut store = ParamStore::new();
        let mlp = Mlp::new(&mut store.builder("mlp", &mut rng), &dims, relu_last);
        let names: Vec<&str> = store.infos().iter().map(|i| i.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "mlp.0.weight",
                "mlp.0.bias",
                "mlp.2.weight",
                "mlp.2.bias",
                "mlp.4.weight",
                "mlp.4.bias"
            ]
        );
        let mut x = normals(&mut rng, b * dims[0]);
        let c = normals(&mut rng, b * dims[3]);
        let mut cache = mlp.cache(b);
        let mut forward = |p: &[f32], x: &[f32]| {
            let y = mlp.forward(p, MatRef::new(x, b, dims[0]), &mut cache, Par::SEQ);
            weighted(&c, &rows_of(y))
        };
        forward(store.data(), &x);
        let mut cache2 = mlp.cache(b);
        mlp.forward(
            store.data(),
            MatRef::new(&x, b, dims[0]),
            &mut cache2,
            Par::SEQ,
        );
        let mut g = vec![0.0; store.len()];
        let mut dx = vec![0.0; b * 4];
        mlp.backward(
            store.data(),
            &mut g,
            MatRef::new(&x, b, dims[0]),
            &mut cache2,
            MatRef::new(&c, b, dims[3]),
            Some((2, MatMut::new(&mut dx, b, 4))),
            ParamGrads::Yes,
            Par::SEQ,
        );
        let mut p = store.data().to_vec();
        for (k, info) in store.infos().iter().enumerate() {
            let r = info.slot.offset..info.slot.offset + info.slot.len;
            let xs = x.clone();
            directional(
                &info.name,
                &mut p,
                &g,
                r,
                &mut |p| forward(p, &xs),
                k as u64,
                3e-3,
                LAYER_TOL,
            );
        }
        // Input columns 2..6 only: embed dx into a full-width gradient that is zero elsewhere.
        let mut full = vec![0.0; b * dims[0]];
        for row in 0..b {
            full[row * dims[0] + 2..row * dims[0] + 6].copy_from_slice(&dx[row * 4..row * 4 + 4]);
        }
        let p = store.data().to_vec();
        for row in 0..b {
            let r = row * dims[0] + 2..row * dims[0] + 6;
            directional(
                "mlp input",
                &mut x,
                &full,
                r,
                &mut |x| forward(&p, x),
                40 + row as u64,
                3e-3,
                LAYER_TOL,
            );
        }
    }
}

fn lstm_check(hidden: usize, steps: usize) {
    let (b, i) = (3, 3);
    let mut rng = Rng::seed_from(3 + hidden as u64);
    let mut store = ParamStore::new();
    let lstm = Lstm::new(&mut store.builder("lstm", &mut rng), i, hidden);
    let names: Vec<&str> = store.infos().iter().map(|i| i.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "lstm.weight_ih_l0",
            "lstm.weight_hh_l0",
            "lstm.bias_ih_l0",
            "lstm.bias_hh_l0"
        ]
    );
    let xs: Vec<f32> = normals(&mut rng, b * steps * i)
        .iter()
        .map(|v| 2.0 * v)
        .collect();
    let c = normals(&mut rng, b * hidden);
    let mut cache = lstm.cache(b, steps);
    let mut forward = |p: &[f32]| weighted(&c, lstm.forward_seq(p, &xs, b, &mut cache));
    forward(store.data());
    let mut cache2 = lstm.cache(b, steps);
    lstm.forward_seq(store.data(), &xs, b, &mut cache2);
    let mut g = vec![0.0; store.len()];
    lstm.backward_seq(store.data(), &mut g, &mut cache2, &c, b, Par::SEQ);
    let mut p = store.data().to_vec();
    for (k, info) in store.infos().iter().enumerate() {
        if steps == 1 && info.name.ends_with("weight_hh_l0") {
            // From the zero state, one step never multiplies W_hh by anything but zero.
            assert!(info.slot.of(&g).iter().all(|&v| v == 0.0));
            continue;
        }
        let r = info.slot.offset..info.slot.offset + info.slot.len;
        directional(
            &info.name,
            &mut p,
            &g,
            r,
            &mut forward,
            10 + k as u64,
            3e-3,
            LAYER_TOL,
        );
    }
    // Through time: the gradient of the recurrent weights is not just the last step's. Cutting
    // the sequence to its last step changes it.
    let mut short = lstm.cache(b, 1);
    let last: Vec<f32> = (0..b)
        .flat_map(|row| xs[(row * steps + steps - 1) * i..(row * steps + steps) * i].to_vec())
        .collect();
    lstm.forward_seq(store.data(), &last, b, &mut short);
    let mut g_short = vec![0.0; store.len()];
    lstm.backward_seq(store.data(), &mut g_short, &mut short, &c, b, Par::SEQ);
    let w_hh = store.infos()[1].slot;
    let diff: f32 = w_hh
        .of(&g)
        .iter()
        .zip(w_hh.of(&g_short))
        .map(|(a, b)| (a - b).abs())
        .sum();
    assert!(steps == 1 || diff > 1e-3, "BPTT reached no earlier step");
}

#[test]
fn lstm_bptt_matches_finite_differences_through_25_steps() {
    // 16 hidden: the vectorised path (4H = 64); 5 hidden: the remainder path.
    lstm_check(16, 25);
    lstm_check(5, 25);
    lstm_check(5, 1);
}

#[test]
fn lstm_step_with_explicit_state_equals_the_sequence_forward() {
    let (b, i, h, steps) = (2, 3, 16, 7);
    let mut rng = Rng::seed_from(5);
    let mut store = ParamStore::new();
    let lstm = Lstm::new(&mut store.builder("lstm", &mut rng), i, h);
    let xs = normals(&mut rng, b * steps * i);
    let mut cache = lstm.cache(b, steps);
    let h_seq = lstm.forward_seq(store.data(), &xs, b, &mut cache).to_vec();
    let mut state = lstm.zero_state(b);
    let mut scratch = vec![0.0; b * 6 * h];
    for t in 0..steps {
        let x_t = MatRef::strided(&xs[t * i..], b, i, steps * i, 1);
        lstm.step(store.data(), x_t, &mut state, &mut scratch, Par::SEQ);
    }
    for (a, s) in h_seq.iter().zip(&state.h) {
        assert!((a - s).abs() < 1e-5, "{a} vs {s}");
    }
}

#[test]
fn tanh_gaussian_backward_matches_finite_differences() {
    let (b, d) = (4, 3);
    let head = TanhGaussian::new(d);
    let mut rng = Rng::seed_from(6);
    let mut mu_ls: Vec<f32> = normals(&mut rng, 2 * b * d)
        .iter()
        .map(|v| v.clamp(-1.5, 1.5))
        .collect();
    mu_ls[b * d + 1] = -25.0; // clamped below: no gradient
    mu_ls[b * d + 5] = 2.7; // clamped above
    let eps = normals(&mut rng, b * d);
    let (ca, cl) = (normals(&mut rng, b * d), normals(&mut rng, b));
    let mut cache = head.cache(b);
    let mut forward = |x: &[f32]| {
        let (mut a, mut logp) = (vec![0.0; b * d], vec![0.0; b]);
        head.sample(
            &x[..b * d],
            &x[b * d..],
            &eps,
            &mut cache,
            &mut a,
            &mut logp,
        );
        weighted(&ca, &a) + weighted(&cl, &logp)
    };
    forward(&mu_ls);
    let mut cache2 = head.cache(b);
    let (mut a, mut logp) = (vec![0.0; b * d], vec![0.0; b]);
    head.sample(
        &mu_ls[..b * d],
        &mu_ls[b * d..],
        &eps,
        &mut cache2,
        &mut a,
        &mut logp,
    );
    let mut g = vec![0.0; 2 * b * d];
    let (gm, gl) = g.split_at_mut(b * d);
    head.backward(&cache2, &ca, &cl, gm, gl);
    assert_eq!(
        (g[b * d + 1], g[b * d + 5]),
        (0.0, 0.0),
        "clamped log σ passes gradient"
    );
    // log π against the closed form for one entry set.
    let ls0 = mu_ls[b * d..b * d + d].to_vec();
    let mut expect = 0.0f64;
    for j in 0..d {
        let ls = f64::from(ls0[j].clamp(-20.0, 2.0));
        let u = f64::from(mu_ls[j]) + ls.exp() * f64::from(eps[j]);
        let gauss = -0.5 * f64::from(eps[j]).powi(2) - ls - 0.5 * (2.0 * std::f64::consts::PI).ln();
        expect += gauss - (1.0 - u.tanh().powi(2)).ln();
    }
    assert!(
        (f64::from(logp[0]) - expect).abs() < 1e-4,
        "log π {} vs {expect}",
        logp[0]
    );
    let n = 2 * b * d;
    let mut x = mu_ls.clone();
    directional("dμ", &mut x, &g, 0..b * d, &mut forward, 1, 1e-3, LAYER_TOL);
    let inside: Vec<usize> = (b * d..n)
        .filter(|&k| k != b * d + 1 && k != b * d + 5)
        .collect();
    for k in inside {
        directional(
            "dlog σ",
            &mut x,
            &g,
            k..k + 1,
            &mut forward,
            2,
            1e-3,
            LAYER_TOL,
        );
    }
}

fn actor_check(algorithm: Algorithm, encoder: EncoderKind) {
    let params = LearnerParams {
        algorithm,
        encoder,
        ..small_params()
    };
    let stochastic = algorithm == Algorithm::Sac;
    let b = 4;
    let mut rng = Rng::seed_from(7);
    let mut store = ParamStore::new();
    let actor = Actor::new(
        &mut store.builder("actor", &mut rng),
        &SPACES,
        &params,
        stochastic,
    );
    let f = SPACES.force_steps * SPACES.force_channels;
    let motion = normals(&mut rng, b * SPACES.motion_dim);
    let forces: Vec<f32> = normals(&mut rng, b * f).iter().map(|v| 3.0 * v).collect();
    let eps = normals(&mut rng, b * SPACES.action_dim);
    let (ca, cl) = (
        normals(&mut rng, b * SPACES.action_dim),
        normals(&mut rng, b),
    );
    let mode = if stochastic {
        ActorMode::Sample(&eps)
    } else {
        ActorMode::Mean
    };
    let mut cache = actor.cache(b);
    let mut forward = |p: &[f32]| {
        actor.forward(p, &motion, &forces, b, mode, &mut cache, Par::SEQ);
        weighted(&ca, &cache.action)
            + if stochastic {
                weighted(&cl, &cache.logp[..b])
            } else {
                0.0
            }
    };
    forward(store.data());
    let mut cache2 = actor.cache(b);
    actor.forward(
        store.data(),
        &motion,
        &forces,
        b,
        mode,
        &mut cache2,
        Par::SEQ,
    );
    let mut g = vec![0.0; store.len()];
    let dlogp = stochastic.then_some(cl.as_slice());
    actor.backward(store.data(), &mut g, &mut cache2, &ca, dlogp, b, Par::SEQ);
    let mut p = store.data().to_vec();
    for (k, info) in store.infos().iter().enumerate() {
        let r = info.slot.offset..info.slot.offset + info.slot.len;
        let what = format!("{algorithm:?}/{encoder:?} {}", info.name);
        best_directional(&what, &mut p, &g, r, &mut forward, 20 + k as u64, NET_TOL);
    }
}

#[test]
fn actor_backward_matches_finite_differences() {
    actor_check(Algorithm::Sac, EncoderKind::Lstm);
    actor_check(Algorithm::Td3, EncoderKind::Lstm);
    actor_check(Algorithm::Sac, EncoderKind::LastSample);
}

/// The actor's update differentiates each critic on a subset of the rows (where it is the
/// smaller): a row's action gradient must be the whole batch's for that row.
#[test]
fn critic_action_gradient_of_some_rows_is_the_whole_batchs_for_those_rows() {
    for encoder in [EncoderKind::Lstm, EncoderKind::LastSample] {
        let params = LearnerParams {
            encoder,
            ..small_params()
        };
        let (b, a) = (16, SPACES.action_dim);
        let mut rng = Rng::seed_from(9);
        let mut store = ParamStore::new();
        let critic = Critic::new(&mut store.builder("critic2", &mut rng), &SPACES, &params);
        let f = SPACES.force_steps * SPACES.force_channels;
        let motion = normals(&mut rng, b * SPACES.motion_dim);
        let forces = normals(&mut rng, b * f);
        let action: Vec<f32> = normals(&mut rng, b * a).iter().map(|v| v.tanh()).collect();
        let dq = normals(&mut rng, b);
        let mut cache = critic.cache(b);
        let p = store.data();
        critic.forward(p, &motion, &forces, &action, b, &mut cache, Par::SEQ);
        critic.backward_action(p, &mut cache, &dq, b, Par::SEQ);
        let whole = cache.daction.clone();

        let rows = [11, 2, 5, 14, 0, 5];
        let dq_rows: Vec<f32> = rows.iter().map(|&r| dq[r]).collect();
        cache.daction.fill(f32::NAN);
        critic.backward_action_rows(p, &mut cache, &rows, &dq_rows, Par::SEQ);
        for (j, &r) in rows.iter().enumerate() {
            let (got, want) = (&cache.daction[j * a..][..a], &whole[r * a..][..a]);
            for (&g, &w) in got.iter().zip(want) {
                assert!(
                    (g - w).abs() <= 1e-6 * w.abs().max(1e-3),
                    "{encoder:?} row {r}: {got:?} against {want:?}"
                );
            }
        }
        assert!(cache.daction[rows.len() * a..].iter().all(|v| v.is_nan()));
        cache.daction.fill(f32::NAN);
        critic.backward_action_rows(p, &mut cache, &[], &[], Par::SEQ);
        assert!(
            cache.daction.iter().all(|v| v.is_nan()),
            "no rows, no writes"
        );
    }
}

#[test]
fn critic_backward_matches_finite_differences() {
    for encoder in [EncoderKind::Lstm, EncoderKind::LastSample] {
        let params = LearnerParams {
            encoder,
            ..small_params()
        };
        let b = 4;
        let mut rng = Rng::seed_from(8);
        let mut store = ParamStore::new();
        let critic = Critic::new(&mut store.builder("critic1", &mut rng), &SPACES, &params);
        let f = SPACES.force_steps * SPACES.force_channels;
        let motion = normals(&mut rng, b * SPACES.motion_dim);
        let forces: Vec<f32> = normals(&mut rng, b * f).iter().map(|v| 3.0 * v).collect();
        let mut action: Vec<f32> = normals(&mut rng, b * SPACES.action_dim)
            .iter()
            .map(|v| v.tanh())
            .collect();
        let c = normals(&mut rng, b);
        let mut cache = critic.cache(b);
        let mut forward = |p: &[f32], a: &[f32]| {
            let q = critic.forward(p, &motion, &forces, a, b, &mut cache, Par::SEQ);
            weighted(&c, q)
        };
        let mut cache2 = critic.cache(b);
        critic.forward(
            store.data(),
            &motion,
            &forces,
            &action,
            b,
            &mut cache2,
            Par::SEQ,
        );
        let mut g = vec![0.0; store.len()];
        critic.backward_params(store.data(), &mut g, &mut cache2, &c, b, Par::SEQ);
        critic.backward_action(store.data(), &mut cache2, &c, b, Par::SEQ);
        let da = cache2.daction.clone();
        let mut p = store.data().to_vec();
        for (k, info) in store.infos().iter().enumerate() {
            let r = info.slot.offset..info.slot.offset + info.slot.len;
            let a = action.clone();
            let what = format!("{encoder:?} {}", info.name);
            best_directional(
                &what,
                &mut p,
                &g,
                r,
                &mut |p| forward(p, &a),
                30 + k as u64,
                NET_TOL,
            );
        }
        let p = store.data().to_vec();
        let n = action.len();
        best_directional(
            "critic action",
            &mut action,
            &da,
            0..n,
            &mut |a| forward(&p, a),
            50,
            NET_TOL,
        );
    }
}
