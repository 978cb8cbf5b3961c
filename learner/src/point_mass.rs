//! A small continuous-control task for tests and smoke runs: drive a point in the plane to a
//! goal that it can only sense through a force history, as the peg senses the hole.
//!
//! The point starts at rest somewhere in [-1, 1]², the goal is elsewhere in that square. The
//! motion state is the position and velocity (4 values); the action (2 values in [-1, 1]) is
//! the velocity command, scaled by `max_speed`. Each step is `substeps` integration sub-steps,
//! and the force history holds, for each sub-step, the pull `goal - position` of a unit spring
//! attached to the goal (2 channels). The goal's position is in no other observation, so a
//! policy must read it from the force history. Reward: `-distance` per step, `success_bonus` on
//! reaching the goal radius (terminated); the episode is truncated after `episode_steps`.

use std::convert::Infallible;

use controller::task::{Env, Observation, Outcome, Spaces, StepInfo};

use crate::rng::Rng;

/// The task's constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointMassParams {
    /// Steps before truncation.
    pub episode_steps: u32,
    /// Duration of a step, s.
    pub dt: f64,
    /// Speed at an action of ±1, per axis, units/s.
    pub max_speed: f64,
    /// Distance to the goal that counts as reached.
    pub goal_radius: f64,
    /// Integration sub-steps per step, one force sample each.
    pub substeps: usize,
    /// Reward on reaching the goal.
    pub success_bonus: f64,
}

impl Default for PointMassParams {
    fn default() -> Self {
        Self {
            episode_steps: 50,
            dt: 0.1,
            max_speed: 1.0,
            goal_radius: 0.1,
            substeps: 4,
            success_bonus: 10.0,
        }
    }
}

/// The point-mass environment.
#[derive(Debug, Clone)]
pub struct PointMass {
    p: PointMassParams,
    pos: [f64; 2],
    vel: [f64; 2],
    goal: [f64; 2],
    t: u32,
}

impl PointMass {
    /// A new environment (call [`Env::reset`] before stepping).
    pub fn new(p: PointMassParams) -> Self {
        Self {
            p,
            pos: [0.0; 2],
            vel: [0.0; 2],
            goal: [0.5, 0.5],
            t: 0,
        }
    }

    /// Distance from the point to the goal.
    pub fn distance(&self) -> f64 {
        (self.goal[0] - self.pos[0]).hypot(self.goal[1] - self.pos[1])
    }

    fn observe(&self, forces: Vec<f64>) -> Observation {
        Observation {
            motion: vec![self.pos[0], self.pos[1], self.vel[0], self.vel[1]],
            forces,
        }
    }

    fn pull(&self) -> [f64; 2] {
        [self.goal[0] - self.pos[0], self.goal[1] - self.pos[1]]
    }
}

impl Env for PointMass {
    type Error = Infallible;

    fn spaces(&self) -> Spaces {
        Spaces {
            motion_dim: 4,
            force_steps: self.p.substeps,
            force_channels: 2,
            action_dim: 2,
        }
    }

    fn reset(&mut self, seed: u64) -> Result<Observation, Infallible> {
        let mut rng = Rng::seed_from(seed);
        self.pos = [rng.uniform_in(-1.0, 1.0), rng.uniform_in(-1.0, 1.0)];
        loop {
            self.goal = [rng.uniform_in(-1.0, 1.0), rng.uniform_in(-1.0, 1.0)];
            if self.distance() > 2.0 * self.p.goal_radius {
                break;
            }
        }
        self.vel = [0.0; 2];
        self.t = 0;
        let pull = self.pull();
        let forces = (0..self.p.substeps).flat_map(|_| pull).collect();
        Ok(self.observe(forces))
    }

    fn step(&mut self, action: &[f64]) -> Result<(Observation, StepInfo), Infallible> {
        let mut clipped = 0;
        for (v, &a) in self.vel.iter_mut().zip(action) {
            let c = a.clamp(-1.0, 1.0);
            clipped += usize::from(c != a);
            *v = c * self.p.max_speed;
        }
        let h = self.p.dt / self.p.substeps as f64;
        let mut forces = Vec::with_capacity(2 * self.p.substeps);
        let mut max_force = 0.0f64;
        for _ in 0..self.p.substeps {
            for (x, v) in self.pos.iter_mut().zip(self.vel) {
                *x = (*x + v * h).clamp(-1.5, 1.5);
            }
            let pull = self.pull();
            max_force = max_force.max(pull[0].hypot(pull[1]));
            forces.extend(pull);
        }
        self.t += 1;
        let d = self.distance();
        let (reward, terminated, truncated, outcome) = if d < self.p.goal_radius {
            (self.p.success_bonus, true, false, Outcome::Success)
        } else if self.t >= self.p.episode_steps {
            (-d, false, true, Outcome::TimeLimit)
        } else {
            (-d, false, false, Outcome::Running)
        };
        let info = StepInfo {
            reward,
            terminated,
            truncated,
            outcome,
            max_force,
            depth: 0.0,
            clipped,
        };
        Ok((self.observe(forces), info))
    }
}
