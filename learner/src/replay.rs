//! The replay buffer: transitions with their whole force histories, in preallocated contiguous
//! memory, sampled uniformly with a seeded generator.
//!
//! Each field is one `Vec<f32>` of `capacity × width`, allocated zeroed at construction (the
//! pages are only touched as transitions arrive); a push copies into the next row and never
//! allocates. At the paper's sizes (capacity 1e6, motion 37, history 25 × 3, action 9) a full
//! buffer holds 235 floats per transition, about 0.94 GB.

use controller::task::Spaces;

use crate::rng::Rng;

/// One transition, borrowed from the environment's observations (f64) to be stored as f32.
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    /// Motion state `m_t`.
    pub motion: &'a [f64],
    /// Force history `f_t`, `[steps, channels]`.
    pub forces: &'a [f64],
    /// Action `a_t`, each entry in [-1, 1].
    pub action: &'a [f64],
    /// Reward `r_t`.
    pub reward: f64,
    /// Motion state `m_{t+1}`.
    pub next_motion: &'a [f64],
    /// Force history `f_{t+1}`.
    pub next_forces: &'a [f64],
    /// Whether `s_{t+1}` is terminal (success or a safety stop: no bootstrapping past it).
    pub terminated: bool,
}

/// A minibatch: row-major arrays, one row per sampled transition.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    len: usize,
    /// `[len, motion_dim]`.
    pub motion: Vec<f32>,
    /// `[len, steps · channels]`.
    pub forces: Vec<f32>,
    /// `[len, action_dim]`.
    pub action: Vec<f32>,
    /// `[len]`.
    pub reward: Vec<f32>,
    /// `[len]`: 1 where the next state is terminal, else 0.
    pub done: Vec<f32>,
    /// `[len, motion_dim]`.
    pub next_motion: Vec<f32>,
    /// `[len, steps · channels]`.
    pub next_forces: Vec<f32>,
}

impl Batch {
    /// A zeroed batch of `len` rows for `spaces`.
    pub fn zeros(len: usize, spaces: &Spaces) -> Self {
        let f = spaces.force_steps * spaces.force_channels;
        Self {
            len,
            motion: vec![0.0; len * spaces.motion_dim],
            forces: vec![0.0; len * f],
            action: vec![0.0; len * spaces.action_dim],
            reward: vec![0.0; len],
            done: vec![0.0; len],
            next_motion: vec![0.0; len * spaces.motion_dim],
            next_forces: vec![0.0; len * f],
        }
    }

    /// Rows.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the batch has no rows.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// A ring buffer of transitions; the oldest is overwritten once full.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayBuffer {
    capacity: usize,
    spaces: Spaces,
    len: usize,
    next: usize,
    motion: Vec<f32>,
    forces: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    done: Vec<f32>,
    next_motion: Vec<f32>,
    next_forces: Vec<f32>,
}

fn store(dst: &mut [f32], src: &[f64]) {
    for (d, &s) in dst.iter_mut().zip(src) {
        *d = s as f32;
    }
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` transitions for `spaces`, all memory allocated up front.
    ///
    /// # Panics
    /// If `capacity` is zero.
    pub fn new(capacity: usize, spaces: Spaces) -> Self {
        assert!(
            capacity > 0,
            "a replay buffer needs room for one transition"
        );
        let f = spaces.force_steps * spaces.force_channels;
        Self {
            capacity,
            spaces,
            len: 0,
            next: 0,
            motion: vec![0.0; capacity * spaces.motion_dim],
            forces: vec![0.0; capacity * f],
            action: vec![0.0; capacity * spaces.action_dim],
            reward: vec![0.0; capacity],
            done: vec![0.0; capacity],
            next_motion: vec![0.0; capacity * spaces.motion_dim],
            next_forces: vec![0.0; capacity * f],
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no transition is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Transitions it can hold.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The shapes it stores.
    pub fn spaces(&self) -> Spaces {
        self.spaces
    }

    /// Row the next push writes.
    pub fn write_index(&self) -> usize {
        self.next
    }

    /// Stores `t`, overwriting the oldest transition when full.
    ///
    /// # Panics
    /// If a field's length does not match the buffer's spaces.
    pub fn push(&mut self, t: &Transition<'_>) {
        let s = &self.spaces;
        let (m, f, a) = (s.motion_dim, s.force_steps * s.force_channels, s.action_dim);
        assert!(
            t.motion.len() == m && t.next_motion.len() == m,
            "motion length {} / {}, expected {m}",
            t.motion.len(),
            t.next_motion.len()
        );
        assert!(
            t.forces.len() == f && t.next_forces.len() == f,
            "force history length {} / {}, expected {f}",
            t.forces.len(),
            t.next_forces.len()
        );
        assert_eq!(t.action.len(), a, "action length");
        let i = self.next;
        store(&mut self.motion[i * m..(i + 1) * m], t.motion);
        store(&mut self.forces[i * f..(i + 1) * f], t.forces);
        store(&mut self.action[i * a..(i + 1) * a], t.action);
        self.reward[i] = t.reward as f32;
        self.done[i] = if t.terminated { 1.0 } else { 0.0 };
        store(&mut self.next_motion[i * m..(i + 1) * m], t.next_motion);
        store(&mut self.next_forces[i * f..(i + 1) * f], t.next_forces);
        self.next = (i + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Fills `batch` with `batch.len()` transitions drawn uniformly, with replacement, using
    /// `rng`.
    ///
    /// # Panics
    /// If the buffer is empty or the batch was made for other spaces.
    pub fn sample(&self, rng: &mut Rng, batch: &mut Batch) {
        assert!(!self.is_empty(), "sampling an empty replay buffer");
        for row in 0..batch.len {
            let i = rng.below(self.len);
            self.copy_row(i, row, batch);
        }
    }

    /// Copies transition `i` into row `row` of `batch`.
    pub fn copy_row(&self, i: usize, row: usize, batch: &mut Batch) {
        let s = &self.spaces;
        let (m, f, a) = (s.motion_dim, s.force_steps * s.force_channels, s.action_dim);
        batch.motion[row * m..(row + 1) * m].copy_from_slice(&self.motion[i * m..(i + 1) * m]);
        batch.forces[row * f..(row + 1) * f].copy_from_slice(&self.forces[i * f..(i + 1) * f]);
        batch.action[row * a..(row + 1) * a].copy_from_slice(&self.action[i * a..(i + 1) * a]);
        batch.reward[row] = self.reward[i];
        batch.done[row] = self.done[i];
        batch.next_motion[row * m..(row + 1) * m]
            .copy_from_slice(&self.next_motion[i * m..(i + 1) * m]);
        batch.next_forces[row * f..(row + 1) * f]
            .copy_from_slice(&self.next_forces[i * f..(i + 1) * f]);
    }

    /// The stored fields as `(name, values, width)`, only the filled rows, for checkpoints.
    pub(crate) fn fields(&self) -> [(&'static str, &[f32], usize); 7] {
        let s = &self.spaces;
        let (m, f, a) = (s.motion_dim, s.force_steps * s.force_channels, s.action_dim);
        let n = self.len;
        [
            ("motion", &self.motion[..n * m], m),
            ("forces", &self.forces[..n * f], f),
            ("action", &self.action[..n * a], a),
            ("reward", &self.reward[..n], 1),
            ("done", &self.done[..n], 1),
            ("next_motion", &self.next_motion[..n * m], m),
            ("next_forces", &self.next_forces[..n * f], f),
        ]
    }

    /// Restores the filled rows and the write position (the inverse of [`fields`](Self::fields)):
    /// `field(name, width, rows)` fills each field's first `len` rows.
    pub(crate) fn restore(
        &mut self,
        len: usize,
        next: usize,
        field: &mut dyn FnMut(&str, usize, &mut [f32]),
    ) {
        let s = self.spaces;
        let (m, f, a) = (s.motion_dim, s.force_steps * s.force_channels, s.action_dim);
        self.len = len;
        self.next = next;
        field("motion", m, &mut self.motion[..len * m]);
        field("forces", f, &mut self.forces[..len * f]);
        field("action", a, &mut self.action[..len * a]);
        field("reward", 1, &mut self.reward[..len]);
        field("done", 1, &mut self.done[..len]);
        field("next_motion", m, &mut self.next_motion[..len * m]);
        field("next_forces", f, &mut self.next_forces[..len * f]);
    }
}
