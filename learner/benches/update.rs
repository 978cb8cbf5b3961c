//! Criterion bench of one LAC update (SAC, LSTM encoder, paper shapes, batch 128, one thread).

use criterion::{Criterion, criterion_group, criterion_main};
use learner::bench::{LAC_SPACES, random_replay};
use learner::{Batch, Learner, LearnerParams, Rng};

fn update(c: &mut Criterion) {
    let params = LearnerParams::paper();
    let mut learner = Learner::new(&params, LAC_SPACES, 1).expect("paper parameters are valid");
    let replay = random_replay(LAC_SPACES, 4096, 2);
    let mut batch = Batch::zeros(params.batch_size, &LAC_SPACES);
    let mut rng = Rng::seed_from(3);
    c.bench_function("lac_update_batch128", |b| {
        b.iter(|| {
            replay.sample(&mut rng, &mut batch);
            learner.update(&batch).expect("finite update")
        })
    });
}

criterion_group!(benches, update);
criterion_main!(benches);
