//! The insertion task's rules, shared by whatever runs it: the planner's staging over the hole,
//! the insertion depth, the safety checks and the motion-state observation. The simulation
//! (`actor::env`) and the robot bridge both call these, so a policy sees the same observation
//! and the same staged targets on the rapier scene and on two real arms; only where the numbers
//! come from differs (the simulation's depth is measured against the real hole, the bridge's
//! against the nominal one, from the arms' kinematics).
//!
//! # Staging
//! [`Insertion::target`] is the planner's target for one high-level step, from the peg's pose by
//! the arms' kinematics: a funnel over the nominal hole, not a gate.
//!
//! - Until the tip has come down to the nominal mouth: the point above the mouth on the hole's
//!   axis, at a height that grows with the peg's distance `e` from that axis, 0 within
//!   `align_tolerance`, `approach_clearance` beyond `align_tolerance + funnel_width`, linear
//!   between; within `align_tolerance`, the fully inserted goal.
//! - From the step the tip is within `commit_height` of the mouth (on the face or in the bore):
//!   the goal, for the rest of the episode, wherever the peg moves across (a search for a hole
//!   that is not where it should be must be free to slide).
//!
//! A gate that latched at 1 mm, as this was first, made a residual's small lateral bias hold the
//! peg 10 mm up for the whole of a deterministic episode while exploration noise crossed it in
//! training; the funnel makes the height, so the progress reward, fall steadily with `e`.
//!
//! # Search (not in the paper)
//! With [`InsertionParams::search`] set, the planner behaves near the mouth as a careful person
//! would with a hole that may not be where it should be:
//!
//! - Through the contact zone, from [`CONTACT_ZONE`] above the nominal mouth to [`STALL_BAND`]
//!   below it, the target leads the peg down by `approach_lead` only, so that the peg reaches
//!   the hole's face slowly (the planner's full speed, 0.1 m/s, ends most such impacts at
//!   `F_max`) and presses on it with no more than the outer stiffness times that lead.
//! - A committed peg that stops descending in that zone has met the face, not the bore: the
//!   target then walks an Archimedean spiral around the nominal axis at the peg's own height
//!   less `press`, as industrial insertions search, until the tip drops again; then the goal
//!   moved across to the peg, following it until the tip is [`STALL_BAND`] deep and kept
//!   there (the hole is where the search found it, not where it should have been: the nominal
//!   goal would hold a peg in the bore against its wall with the outer stiffness times the
//!   hole's error, and a point latched as the tip slips off a rim can jam it on a stiff
//!   mount), and the spiral from where it left off should the peg stall again.
//! - On a step that walks the spiral, the policy's position change acts along the axis only if
//!   [`SearchParams::residual`] says so ([`Insertion::residual_axes`]): its impedance acts as
//!   ever, but the spiral alone moves the peg across the face.
//!
//! With 1 mm of radial clearance a hole 1-5 mm off puts the peg on the face, where the contact
//! force is vertical and says nothing of which way the hole is: the paper's observation
//! (`F_env`, no torque) cannot point a policy at it without such a search.
//!
//! # Observation
//! The motion state, [`MOTION_DIM`] entries, all from the arms' measured joints and sensors:
//!
//! | entries | what |
//! | --- | --- |
//! | 0-5, 6-11 | each tool centre point: position (m), rotation vector from its nominal grasp orientation (rad) |
//! | 12-17, 18-23 | each tool centre point's twist `J(q) q̇`: linear (m/s), angular (rad/s) |
//! | 24-29 | the peg's pose from both arms' kinematics: position, rotation vector from upright |
//! | 30-32 | the fully inserted goal's position minus the peg's (m) |
//! | 33-35 | the environment's force on the peg, `F_env` (N) |
//! | 36 | the insertion depth (m) |
//! | 37 | the time: high-level steps taken over the episode's length (0 to 1) |
//!
//! Each entry is scaled by [`MOTION_SCALE`] so that a policy sees values of order one. The time
//! is there because the reward depends on it (the success bonus shrinks as the episode goes on):
//! without it the task is not Markov, and a critic cannot tell that waiting costs bonus.

use crate::action::ResidualAxes;
use crate::chain::ClosedChain;
use crate::double_loop::Measured;
use crate::grasp::GraspDecomposition;
use crate::se3::Wrench;
use crate::task::Outcome;
use crate::ur::Joints;
use nalgebra::{Isometry3, Vector2, Vector3};

/// Entries of the motion state (see the module docs for the layout).
pub const MOTION_DIM: usize = 38;

/// Force channels per low-level sample: `F_env` along x, y, z.
pub const FORCE_CHANNELS: usize = 3;

/// The factor each motion entry's SI value is multiplied by in the observation, so that every
/// entry a policy sees is of order one: twists in 0.1 m/s, the goal error in 0.1 m, forces in
/// 10 N, the depth in 5 cm; poses as they are.
pub const MOTION_SCALE: [f64; MOTION_DIM] = {
    let mut s = [1.0; MOTION_DIM];
    let mut i = 12;
    while i < 15 {
        s[i] = 10.0;
        s[i + 6] = 10.0;
        i += 1;
    }
    s[30] = 10.0;
    s[31] = 10.0;
    s[32] = 10.0;
    s[33] = 0.1;
    s[34] = 0.1;
    s[35] = 0.1;
    s[36] = 20.0;
    s
};

/// The factor the force history's samples (N) are multiplied by: forces in 10 N.
pub const FORCE_SCALE: f64 = 0.1;

/// The rules of one insertion task.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InsertionParams {
    /// Half the peg's length: its tip is this far below its centroid along its axis, m.
    pub peg_half_length: f64,
    /// High-level steps before truncation.
    pub episode_steps: usize,
    /// Depth that counts as success, m.
    pub insertion_depth: f64,
    /// `|F_env|` above which a step is unsafe, N: checked against the mean force over the last
    /// `f_max_window` low-level samples ([`ForceWindow`]).
    pub f_max: f64,
    /// Low-level samples the force `f_max` judges is averaged over, 1 to [`MAX_FORCE_WINDOW`]
    /// (1: each sample alone, the paper's rule).
    pub f_max_window: usize,
    /// Largest distance between the arms' two estimates of the peg, m.
    pub chain_residual_max: f64,
    /// Largest internal force between the grippers, N.
    pub internal_force_max: f64,
    /// Height of the peg's tip above the mouth at the approach pose, m.
    pub approach_clearance: f64,
    /// Distance from the hole's axis within which the planner heads for the fully inserted goal,
    /// m.
    pub align_tolerance: f64,
    /// Width of the funnel beyond `align_tolerance` over which the planner's height above the
    /// mouth falls from `approach_clearance` to 0, m.
    pub funnel_width: f64,
    /// Height of the tip above the nominal mouth below which the planner commits to the
    /// insertion, m.
    pub commit_height: f64,
    /// The search for a hole that is off its nominal place, or `None` (the paper's planner).
    pub search: Option<SearchParams>,
}

/// How the planner approaches the mouth and searches for a hole the peg has stalled beside
/// (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchParams {
    /// How far below the peg's present height the target is through the contact zone, m.
    pub approach_lead: f64,
    /// Radial distance between the spiral's turns, m. At most the diametral clearance: a turn
    /// then passes within half of it of any point between it and the next.
    pub pitch: f64,
    /// Distance along the spiral per high-level step, m.
    pub step: f64,
    /// How far below the peg's present height the target is while searching, m: the press on
    /// the face, the outer stiffness times the planner's share of it.
    pub press: f64,
    /// The spiral's largest radius, m; past it the spiral starts again from the axis.
    pub radius: f64,
    /// High-level steps in which the tip descends less than [`STALL_DROP`] that make a stall.
    pub stall_steps: usize,
    /// Which entries of the policy's position change act on a step that walks the spiral
    /// ([`Insertion::residual_axes`]). With [`ResidualAxes::Full`] a policy's lateral action
    /// can outpace the spiral (2 mm per step against its 0.5 mm) and drag the peg past the hole.
    pub residual: ResidualAxes,
}

/// A tip that has descended this much since the last mark is moving, not stalled, m.
pub const STALL_DROP: f64 = 0.0005;

/// Height above the nominal mouth from which the tip comes down slowly, m.
pub const CONTACT_ZONE: f64 = 0.01;

/// Depth below the nominal mouth beyond which the tip is in a bore, m: the goal at the
/// planner's speed from there, and no search, which would only press the peg on the wall. A
/// face on the softest mount the config ships (5e3 N/m) sinks about 1 mm under the press.
pub const STALL_BAND: f64 = 0.005;

/// The search's progress through one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Search {
    /// The tip's height when it last descended by [`STALL_DROP`], m.
    mark: f64,
    /// High-level steps since then.
    since: usize,
    /// The spiral's angle so far, rad (its radius is `pitch θ / 2π`).
    theta: f64,
    /// High-level steps spent searching.
    steps: usize,
    /// The last step walked the spiral, and the tip has not dropped since.
    walking: bool,
    /// The tip has dropped off the spiral and is not yet in the bore.
    entering: bool,
    /// Where the search found the hole: the peg's offset across the goal's axis, followed from
    /// when its tip drops off the spiral until it is in the bore, then kept, m; zero until the
    /// spiral has been walked.
    found: Vector2<f64>,
}

/// One episode's staging: the goal the agent knows, the approach over the nominal mouth, and
/// whether the insertion has begun.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Insertion {
    goal: Isometry3<f64>,
    approach: Isometry3<f64>,
    descending: bool,
    search: Search,
    /// The last target was a point of the spiral.
    spiralling: bool,
}

impl Insertion {
    /// An episode towards `goal` (the peg's pose fully inserted in the nominal hole) through
    /// the nominal mouth at `mouth` (world, m).
    pub fn new(p: &InsertionParams, goal: Isometry3<f64>, mouth: &Vector3<f64>) -> Self {
        let approach = Isometry3::translation(
            mouth.x,
            mouth.y,
            mouth.z + p.peg_half_length + p.approach_clearance,
        );
        Self {
            goal,
            approach,
            descending: false,
            search: Search {
                mark: f64::INFINITY,
                since: 0,
                theta: 0.0,
                steps: 0,
                walking: false,
                entering: false,
                found: Vector2::zeros(),
            },
            spiralling: false,
        }
    }

    /// The fully inserted goal.
    pub fn goal(&self) -> &Isometry3<f64> {
        &self.goal
    }

    /// Whether the tip has come down to the mouth: the planner heads for the goal from here on.
    pub fn descending(&self) -> bool {
        self.descending
    }

    /// High-level steps the planner has spent searching for the hole this episode.
    pub fn search_steps(&self) -> usize {
        self.search.steps
    }

    /// Which entries of the policy's position change act with the last [`Insertion::target`]:
    /// the search's [`SearchParams::residual`] on a step that walks the spiral, else all.
    pub fn residual_axes(&self, p: &InsertionParams) -> ResidualAxes {
        match p.search {
            Some(s) if self.spiralling => s.residual,
            _ => ResidualAxes::Full,
        }
    }

    /// The planner's target this step, from the peg's pose by the arms' kinematics (see the
    /// module docs).
    pub fn target(&mut self, p: &InsertionParams, object: &Isometry3<f64>) -> Isometry3<f64> {
        self.spiralling = false;
        let half = p.peg_half_length;
        let mouth_z = self.approach.translation.z - half - p.approach_clearance;
        let tip_z = object.translation.z - half;
        self.descending |= tip_z - mouth_z < p.commit_height;
        let e = (self.goal.translation.vector - object.translation.vector)
            .xy()
            .norm();
        if self.descending || e < p.align_tolerance {
            return match p.search {
                Some(search) => self.near_mouth(&search, object, tip_z, mouth_z),
                None => self.goal,
            };
        }
        let share = ((e - p.align_tolerance) / p.funnel_width).clamp(0.0, 1.0);
        let mut target = self.approach;
        target.translation.z = mouth_z + half + share * p.approach_clearance;
        target
    }

    /// The target of a step that heads for the goal with the search on, the goal moved across
    /// to where the search found the hole once it has: that goal itself above the contact zone
    /// and in the bore; within the zone, its axis a lead below the peg, or the spiral's next
    /// point once a committed peg has stalled.
    fn near_mouth(
        &mut self,
        s: &SearchParams,
        object: &Isometry3<f64>,
        tip_z: f64,
        mouth_z: f64,
    ) -> Isometry3<f64> {
        let st = &mut self.search;
        if self.descending {
            if tip_z < st.mark - STALL_DROP {
                st.mark = tip_z;
                st.since = 0;
                if st.walking {
                    st.walking = false;
                    st.entering = true;
                }
            } else {
                st.since += 1;
            }
        }
        if st.entering {
            st.found = (object.translation.vector - self.goal.translation.vector).xy();
            st.entering = tip_z >= mouth_z - STALL_BAND;
        }
        // The goal, moved across to where the search found the hole.
        let mut found = self.goal;
        found.translation.x += st.found.x;
        found.translation.y += st.found.y;
        if tip_z > mouth_z + CONTACT_ZONE || tip_z < mouth_z - STALL_BAND {
            return found;
        }
        if !self.descending || st.since < s.stall_steps {
            let mut target = found;
            target.translation.z = target
                .translation
                .z
                .max(object.translation.z - s.approach_lead);
            return target;
        }
        st.steps += 1;
        st.walking = true;
        st.entering = false;
        self.spiralling = true;
        // The spiral is around the nominal axis, from where it left off.
        let mut target = self.goal;
        let b = s.pitch / std::f64::consts::TAU;
        st.theta += s.step / (b * st.theta).hypot(b);
        if b * st.theta > s.radius {
            st.theta = 0.0;
        }
        let r = b * st.theta;
        target.translation.x += r * st.theta.cos();
        target.translation.y += r * st.theta.sin();
        target.translation.z = object.translation.z - s.press;
        target
    }

    /// The distance from the peg (its pose by kinematics) to the goal, m.
    pub fn distance(&self, object: &Isometry3<f64>) -> f64 {
        (self.goal.translation.vector - object.translation.vector).norm()
    }
}

/// How deep the point `tip` is in a bore of radius `bore_radius` whose mouth is at `mouth` (its
/// z the bore's axis, pointing out): the distance below the mouth along the axis, 0 above it or
/// further than `bore_radius` from the axis, m.
pub fn depth_in_bore(mouth: &Isometry3<f64>, tip: &Vector3<f64>, bore_radius: f64) -> f64 {
    let axis = mouth.rotation * Vector3::z();
    let below = mouth.translation.vector - tip;
    let along = below.dot(&axis);
    let across = (below - axis * along).norm();
    if across > bore_radius {
        0.0
    } else {
        along.max(0.0)
    }
}

/// The most samples a [`ForceWindow`] averages over.
pub const MAX_FORCE_WINDOW: usize = 64;

/// The mean of the last `len` contact-force samples, the force `F_max` judges
/// ([`InsertionParams::f_max_window`]): fixed capacity, no allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceWindow {
    samples: [Vector3<f64>; MAX_FORCE_WINDOW],
    len: usize,
    filled: usize,
    next: usize,
}

impl ForceWindow {
    /// An empty window over `len` samples, clamped to `1..=MAX_FORCE_WINDOW`.
    pub fn new(len: usize) -> Self {
        Self {
            samples: [Vector3::zeros(); MAX_FORCE_WINDOW],
            len: len.clamp(1, MAX_FORCE_WINDOW),
            filled: 0,
            next: 0,
        }
    }

    /// Adds `force`; the mean of the last `len` samples (of all of them, while fewer).
    pub fn push(&mut self, force: &Vector3<f64>) -> Vector3<f64> {
        self.samples[self.next] = *force;
        self.next = (self.next + 1) % self.len;
        self.filled = (self.filled + 1).min(self.len);
        self.mean()
    }

    /// The mean of the samples held; zero before the first.
    pub fn mean(&self) -> Vector3<f64> {
        if self.filled == 0 {
            return Vector3::zeros();
        }
        let sum: Vector3<f64> = self.samples[..self.filled].iter().sum();
        sum / self.filled as f64
    }

    /// Empties the window.
    pub fn clear(&mut self) {
        *self = Self::new(self.len);
    }
}

/// Why a low-level sample is unsafe, if it is: `|contact_force|` (the [`ForceWindow`]'s mean)
/// above `f_max`, the arms' two estimates of the peg `residual` m apart (beyond
/// `chain_residual_max`), or the internal force between the grippers, `squeeze` N
/// ([`internal_force`]), above `internal_force_max`.
pub fn unsafe_outcome(
    p: &InsertionParams,
    contact_force: &Vector3<f64>,
    residual: f64,
    squeeze: f64,
) -> Option<Outcome> {
    if contact_force.norm() > p.f_max {
        return Some(Outcome::ForceLimit);
    }
    (residual > p.chain_residual_max || squeeze > p.internal_force_max)
        .then_some(Outcome::ChainViolated)
}

/// The larger of the two grippers' internal (squeezing) force magnitudes in the wrenches
/// `wrist`, N, for the object's grasp decomposition `grasp`.
pub fn internal_force(grasp: &GraspDecomposition, wrist: &[Wrench; 2]) -> f64 {
    let internal = grasp.internal(wrist);
    internal[0].force.norm().max(internal[1].force.norm())
}

/// What the motion state is computed from, besides the chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionInput<'a> {
    /// The last measurement.
    pub measured: &'a Measured,
    /// Both arms' joint velocities, rad/s.
    pub qd: &'a [Joints; 2],
    /// The fully inserted goal.
    pub goal: &'a Isometry3<f64>,
    /// The insertion depth, m.
    pub depth: f64,
    /// High-level steps taken.
    pub t: usize,
    /// The episode's length in high-level steps.
    pub episode_steps: usize,
}

/// Writes the scaled motion state (see the module docs) into `out`, replacing what it held.
pub fn motion_state(chain: &ClosedChain, input: &MotionInput<'_>, out: &mut Vec<f64>) {
    let m = input.measured;
    out.clear();
    for arm in 0..2 {
        let ee = chain.arms[arm].forward(&m.q[arm]);
        let nominal = chain.grasp[arm].rotation;
        out.extend_from_slice(ee.translation.vector.as_slice());
        out.extend_from_slice((ee.rotation * nominal.inverse()).scaled_axis().as_slice());
    }
    for ((arm, q), qd) in chain.arms.iter().zip(&m.q).zip(input.qd) {
        out.extend_from_slice((arm.jacobian(q) * qd).as_slice());
    }
    let object = chain.object_from_joints(&m.q).pose;
    out.extend_from_slice(object.translation.vector.as_slice());
    out.extend_from_slice(object.rotation.scaled_axis().as_slice());
    let error = input.goal.translation.vector - object.translation.vector;
    out.extend_from_slice(error.as_slice());
    out.extend_from_slice(m.env.force.as_slice());
    out.push(input.depth);
    out.push(input.t as f64 / input.episode_steps as f64);
    debug_assert_eq!(out.len(), MOTION_DIM);
    for (x, scale) in out.iter_mut().zip(MOTION_SCALE) {
        *x *= scale;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> InsertionParams {
        InsertionParams {
            peg_half_length: 0.05,
            episode_steps: 200,
            insertion_depth: 0.03,
            f_max: 50.0,
            f_max_window: 1,
            chain_residual_max: 0.005,
            internal_force_max: 200.0,
            approach_clearance: 0.01,
            align_tolerance: 0.001,
            funnel_width: 0.002,
            commit_height: 0.001,
            search: None,
        }
    }

    /// An episode over a mouth at (0.5, 0, 0.1) with a 50 mm peg half-length: the staging and
    /// its fully inserted goal.
    fn over_the_hole(p: &InsertionParams) -> (Insertion, Isometry3<f64>) {
        let mouth = Vector3::new(0.5, 0.0, 0.1);
        let goal = Isometry3::translation(0.5, 0.0, 0.1 - 0.03 + 0.05 - 0.03);
        (Insertion::new(p, goal, &mouth), goal)
    }

    #[test]
    fn a_force_window_is_the_mean_of_its_last_samples() {
        let f = |x: f64| Vector3::new(x, 0.0, -x);
        let mut w = ForceWindow::new(3);
        assert_eq!(w.mean(), Vector3::zeros());
        assert_eq!(w.push(&f(3.0)), f(3.0), "one sample: itself");
        assert_eq!(w.push(&f(6.0)), f(4.5));
        assert_eq!(w.push(&f(9.0)), f(6.0));
        assert_eq!(w.push(&f(60.0)), f(25.0), "the oldest sample leaves");
        w.clear();
        assert_eq!(w.push(&f(1.0)), f(1.0));
        // A window of 1 passes each sample through; lengths outside 1..=64 are clamped.
        let mut one = ForceWindow::new(0);
        for x in [5.0, -2.0, 70.0] {
            assert_eq!(one.push(&f(x)), f(x));
        }
        let mut long = ForceWindow::new(1000);
        for _ in 0..MAX_FORCE_WINDOW {
            long.push(&f(0.0));
        }
        assert_eq!(long.push(&f(64.0)), f(1.0));
    }

    #[test]
    fn a_single_spike_trips_f_max_only_in_a_window_of_one() {
        let p = params();
        let spike = Vector3::new(0.0, 0.0, -60.0);
        assert_eq!(
            unsafe_outcome(&p, &spike, 0.0, 0.0),
            Some(Outcome::ForceLimit)
        );
        let mut w = ForceWindow::new(5);
        for _ in 0..4 {
            w.push(&Vector3::new(0.0, 0.0, -2.0));
        }
        let mean = w.push(&spike);
        assert_eq!(unsafe_outcome(&p, &mean, 0.0, 0.0), None, "{mean:?}");
        // A sustained push trips it once the window fills.
        let tripped = (0..5)
            .map(|_| w.push(&spike))
            .any(|m| unsafe_outcome(&p, &m, 0.0, 0.0).is_some());
        assert!(tripped);
    }

    #[test]
    fn the_funnel_falls_with_the_distance_from_the_axis_then_commits() {
        let p = params();
        let (mut stage, goal) = over_the_hole(&p);
        let above = |e: f64, z: f64| Isometry3::translation(0.5 + e, 0.0, z);
        let high = 0.1 + 0.05 + 0.02;
        // Far off the axis: the full clearance over the mouth.
        let far = stage.target(&p, &above(0.01, high));
        assert!((far.translation.z - (0.1 + 0.05 + 0.01)).abs() < 1e-12);
        // Half-way across the funnel: half the clearance.
        let mid = stage.target(&p, &above(0.002, high));
        assert!((mid.translation.z - (0.1 + 0.05 + 0.005)).abs() < 1e-12);
        // Within the tolerance: the goal, without committing.
        assert_eq!(stage.target(&p, &above(0.0005, high)), goal);
        assert!(!stage.descending());
        assert!(stage.target(&p, &above(0.01, high)).translation.z > mid.translation.z);
        // The tip at the mouth commits, and the goal stays wherever the peg slides.
        assert_eq!(stage.target(&p, &above(0.004, 0.1 + 0.05 + 0.0005)), goal);
        assert!(stage.descending());
        assert_eq!(stage.target(&p, &above(0.01, high)), goal);
    }

    fn searching() -> (InsertionParams, SearchParams) {
        let search = SearchParams {
            approach_lead: 0.001,
            pitch: 0.0015,
            step: 0.0005,
            press: 0.002,
            radius: 0.007,
            stall_steps: 3,
            residual: ResidualAxes::Axial,
        };
        (
            InsertionParams {
                search: Some(search),
                ..params()
            },
            search,
        )
    }

    #[test]
    fn the_search_slows_the_descent_through_the_contact_zone_only() {
        let (p, s) = searching();
        let (mut stage, goal) = over_the_hole(&p);
        let at = |tip_above: f64| Isometry3::translation(0.5, 0.0, 0.1 + 0.05 + tip_above);
        // Aligned, above the zone: the goal at the planner's speed.
        assert_eq!(stage.target(&p, &at(0.02)), goal);
        // Within the zone, above the mouth and below it: a lead under the peg, on the axis.
        for tip in [0.005, 0.0005, -0.001, -0.0045] {
            let t = stage.target(&p, &at(tip));
            assert_eq!(t.translation.vector.xy(), goal.translation.vector.xy());
            assert!((t.translation.z - (at(tip).translation.z - s.approach_lead)).abs() < 1e-12);
            assert_eq!(stage.search_steps(), 0);
        }
        // In the bore: the goal again.
        assert_eq!(stage.target(&p, &at(-0.006)), goal);
    }

    #[test]
    fn a_peg_stalled_on_the_face_spirals_out_at_the_pitch_and_stops_when_it_drops() {
        let (p, s) = searching();
        let (mut stage, goal) = over_the_hole(&p);
        let face = Isometry3::translation(0.5, 0.0, 0.1 + 0.05);
        // Committed on the face, not descending: the first step marks the height; the spiral
        // begins `stall_steps` steps after it.
        for _ in 0..s.stall_steps {
            let t = stage.target(&p, &face);
            assert_eq!(t.translation.vector.xy(), goal.translation.vector.xy());
        }
        let mut prev = goal.translation.vector;
        let mut turns = 0.0;
        let mut last_angle = 0.0f64;
        for k in 1..=200 {
            let t = stage.target(&p, &face);
            assert_eq!(stage.search_steps(), k);
            let off = t.translation.vector - goal.translation.vector;
            // Pressing a fixed depth below the peg, stepping `step` along the spiral.
            assert!((t.translation.z - (face.translation.z - s.press)).abs() < 1e-12);
            assert!(
                (t.translation.vector - prev).xy().norm() < 1.5 * s.step,
                "step {k}"
            );
            prev = t.translation.vector;
            // Radius = pitch × turns: one pitch further out per revolution.
            let angle = off.y.atan2(off.x);
            if last_angle < 0.0 && angle >= 0.0 {
                turns += 1.0;
            }
            last_angle = angle;
            let r = off.xy().norm();
            assert!(r <= s.radius + 1e-12);
            if turns >= 1.0 {
                assert!(
                    r > s.pitch * (turns - 0.5) - 1e-9,
                    "step {k}: r {r} after {turns} turns"
                );
            }
        }
        assert!(turns >= 3.0, "{turns} turns");
        // The tip drops into the hole: the goal, and no more search steps.
        let dropped = Isometry3::translation(0.5, 0.0, 0.1 + 0.05 - 0.002);
        assert_eq!(stage.target(&p, &dropped), {
            let mut t = goal;
            t.translation.z = dropped.translation.z - s.approach_lead;
            t
        });
        assert_eq!(stage.search_steps(), 200);
    }

    #[test]
    fn the_goal_moves_across_to_where_the_spiral_found_the_hole() {
        let (p, s) = searching();
        let (mut stage, goal) = over_the_hole(&p);
        let across = |t: &Isometry3<f64>| (t.translation.vector - goal.translation.vector).xy();
        let face = Isometry3::translation(0.5, 0.0, 0.1 + 0.05);
        for _ in 0..s.stall_steps + 30 {
            stage.target(&p, &face);
        }
        let walked = stage.search_steps();
        assert!(walked > 0);
        // The peg, carried 3 mm across by the spiral, drops 2 mm into a hole that is there: the
        // lead below it, on the axis where it dropped.
        let dropped = Isometry3::translation(0.502, -0.00224, 0.1 + 0.05 - 0.002);
        let found = Vector2::new(0.002, -0.00224);
        let t = stage.target(&p, &dropped);
        assert!((across(&t) - found).norm() < 1e-12, "{:?}", across(&t));
        assert!((t.translation.z - (dropped.translation.z - s.approach_lead)).abs() < 1e-12);
        // It stalls there again (a hole's chamfer, say): the spiral goes on around the nominal
        // axis from where it left off, and the next drop moves the goal again.
        for _ in 0..s.stall_steps + 5 {
            stage.target(&p, &dropped);
        }
        assert!(stage.search_steps() > walked);
        let again = Isometry3::translation(0.499, 0.001, 0.1 + 0.05 - 0.0045);
        let found = Vector2::new(-0.001, 0.001);
        assert!((across(&stage.target(&p, &again)) - found).norm() < 1e-12);
        // Until the tip is in the bore the goal follows the peg across (a tip slipping off a
        // rim is not yet where the hole is); in the bore the hole is where the peg is, and the
        // goal stays there wherever the peg leans within its clearance: not the nominal goal,
        // which would press the peg on the bore's wall.
        let deep = Isometry3::translation(0.4995, 0.0012, 0.1 + 0.05 - 0.02);
        let t = stage.target(&p, &deep);
        let in_bore = Vector2::new(-0.0005, 0.0012);
        assert!((across(&t) - in_bore).norm() < 1e-12);
        assert_eq!(t.translation.z, goal.translation.z);
        let deeper = Isometry3::translation(0.5004, 0.0003, 0.1 + 0.05 - 0.03);
        assert!((across(&stage.target(&p, &deeper)) - in_bore).norm() < 1e-12);
        // A search that never walked the spiral keeps the nominal goal.
        let (mut straight, goal) = over_the_hole(&p);
        assert_eq!(straight.target(&p, &deep), goal);
    }

    #[test]
    fn only_a_step_on_the_spiral_takes_the_searchs_residual_axes() {
        let (p, s) = searching();
        let (mut stage, _) = over_the_hole(&p);
        assert_eq!(stage.residual_axes(&p), ResidualAxes::Full);
        let face = Isometry3::translation(0.5, 0.0, 0.1 + 0.05);
        // Committed and stalling, not yet spiralling: the whole residual acts.
        for _ in 0..s.stall_steps {
            stage.target(&p, &face);
            assert_eq!(stage.search_steps(), 0);
            assert_eq!(stage.residual_axes(&p), ResidualAxes::Full);
        }
        for _ in 0..5 {
            stage.target(&p, &face);
            assert_eq!(stage.residual_axes(&p), ResidualAxes::Axial);
        }
        // The same peg under a search whose residual stays full.
        let full = InsertionParams {
            search: Some(SearchParams {
                residual: ResidualAxes::Full,
                ..s
            }),
            ..p
        };
        assert_eq!(stage.residual_axes(&full), ResidualAxes::Full);
        // The tip drops into the hole: the goal, and the whole residual again.
        stage.target(&p, &Isometry3::translation(0.5, 0.0, 0.1 + 0.05 - 0.002));
        assert_eq!(stage.residual_axes(&p), ResidualAxes::Full);
        // The paper's planner never searches.
        let (mut plain, _) = over_the_hole(&params());
        for _ in 0..20 {
            plain.target(&params(), &face);
            assert_eq!(plain.residual_axes(&params()), ResidualAxes::Full);
        }
    }

    #[test]
    fn the_spiral_starts_again_from_the_axis_past_its_radius() {
        let (p, s) = searching();
        let (mut stage, goal) = over_the_hole(&p);
        let face = Isometry3::translation(0.5, 0.0, 0.1 + 0.05);
        let mut radii = Vec::new();
        for _ in 0..2000 {
            let t = stage.target(&p, &face);
            radii.push((t.translation.vector - goal.translation.vector).xy().norm());
        }
        let max = radii.iter().copied().fold(0.0, f64::max);
        assert!(
            max <= s.radius && max > s.radius - s.pitch,
            "max radius {max}"
        );
        let restarts = radii
            .windows(2)
            .filter(|w| w[1] < w[0] - s.radius / 2.0)
            .count();
        assert!(restarts >= 1, "the spiral never restarted");
    }

    #[test]
    fn depth_counts_only_inside_the_bore() {
        let mouth = Isometry3::translation(0.0, 0.0, 0.1);
        let r = 0.011;
        assert_eq!(depth_in_bore(&mouth, &Vector3::new(0.0, 0.0, 0.12), r), 0.0);
        assert!((depth_in_bore(&mouth, &Vector3::new(0.005, 0.0, 0.08), r) - 0.02).abs() < 1e-12);
        assert_eq!(
            depth_in_bore(&mouth, &Vector3::new(0.02, 0.0, 0.08), r),
            0.0
        );
    }
}
