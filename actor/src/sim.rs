//! The dual-arm peg-in-hole scene in rapier: two UR5e arms as multibodies, the peg they hold
//! through two fixed joints (a closed chain), and the hole on a spring-damper mount; stepping,
//! joint targets and the sensors.
//!
//! Kinematics stay in nalgebra f64 (the controller's types); rapier runs in f32 and the
//! conversion happens only here.
//!
//! # What is modelled
//! - Each arm: a fixed root at DH frame 0 and six dynamic links whose body frames are the DH
//!   frames 1-6, joined by revolute multibody joints about the DH z axes. Every joint has a
//!   force-based position servo ([`ServoParams`]); links feel no
//!   gravity (the UR's own gravity compensation) and have no colliders. Each link's mass sits at
//!   the middle of the segment between its two DH origins, with an isotropic inertia of a 45 mm
//!   rod along it.
//! - The peg: a dynamic cylinder along the object frame's z, under gravity, fixed to each
//!   flange at the tool centre point by a `FixedJoint` built from the actual poses after the
//!   arms are placed.
//! - The hole: a dynamic block (no gravity; the mount carries it) on a 6-DoF `GenericJoint` to a
//!   fixed ground body whose motors are springs and dampers on every axis
//!   ([`MountParams`](crate::params::MountParams)); the bore is a ring of cuboids over a closed
//!   bottom (see [`HoleParams`](crate::params::HoleParams)).
//! - Contact: `contact_recycling` off (stale normals jam a 2 mm clearance), contact softness
//!   1000 Hz, ζ = 1 (the default lets the peg sink 1 mm at 18 N), and a short prediction
//!   distance ([`SceneParams::contact_prediction`]): with rapier's default 2 cm, parry's
//!   cylinder-cuboid manifolds (which approximate the peg's end faces by squares) gave the peg,
//!   hovering 6 mm above the rim, a 3 mm deep contact with a sideways normal and a 100 N kick
//!   in 5 of 12 hole-error episodes.
//! - Contact depth bound: a peg resting on the face of a hole off by more than the clearance
//!   (its bottom overhanging a wall cuboid by about 2 mm) was now and then given, within one
//!   substep, a contact with the overhung cuboid as deep as the overhang (2.15 mm) along the
//!   wall's inner normal, the class of parry's cylinder-cuboid EPA normals in f32
//!   (dimforge/rapier#305). The solver pushed that out in a substep or two: the 1 kg block
//!   jumped to about 0.5 m/s and the mount's damping read 50-120 N sideways, past F_max, which
//!   ended most hole-error episodes whatever the policy. Softer contacts, a heavier or
//!   rotation-locked block, wedge, chamfered or rounded wall pieces, a rounded peg and a mesh
//!   face did not remove it; rapier in f64 mostly did, at 1.6x the cost. What does: each
//!   piece of the hole is a cuboid, and the peg cannot be deeper in it than the least move
//!   along one of the cuboid's face normals that clears the peg of that face (the
//!   separating-axis test on the cuboid's axes), so a physics hook (`DepthBound`) drops every
//!   peg-hole solver contact deeper than that where that move is zero (the two are apart). On
//!   the face the bound is how far the peg's lowest point is below the mouth, about zero;
//!   beside a wall inside the bore it is the peg's reach past the wall's inner face, which
//!   also bounds a kick the same pair gave a peg entering the mouth (51 N sideways 0.9 mm
//!   down, the peg touching nothing a step before).
//! - Contact re-aim: the same pair, for a peg touching the rim lightly up to about 2.5 mm off
//!   the bore's axis, also gave the wall pieces under its bottom sideways normals with a
//!   positive distance, so nothing held the peg: it sank up to 1.15 mm below the mouth and
//!   popped into the bore, with a single-sample force peak (153.8 N in one `lac eval`
//!   episode) and a capture radius 2.5 times the clearance. Where the peg is in a piece (the
//!   least move is positive) and the manifold's normal is more than 25 degrees off that
//!   move's face normal, or its contacts are deeper than the move, `DepthBound` re-aims it:
//!   the face normal, one contact at the point of the peg's end facing the piece nearest its
//!   centre, as deep as that point is past the face.
//! - Solver: a physics step is [`SceneParams::substeps`] rapier steps of `dt / substeps`, each
//!   one rapier substep of [`SceneParams::pgs_iterations`] iterations. Substepping here rather
//!   than with rapier's `num_solver_iterations` lets the force sensors average every substep's
//!   impulses: rapier keeps only the last substep's, which with two substeps left the peg's
//!   measured wrenches 6 % out of balance. The arms' mass matrices are rebuilt and factored
//!   every substep, which dominates the cost of a step.
//!
//! # Sensors, all read from the physics
//! - Joint angles and velocities: the multibody coordinates.
//! - Wrist wrenches: the grasp joints' constraint impulses. rapier writes each locked row's
//!   last-substep impulse; linear rows push along joint frame 1's axes at its origin (the tool
//!   centre point), angular rows turn about the columns of `½ R(q₁, q₂)` (rapier's
//!   `diff_conj1_2_tr`, half of frame 1's axes when the frames agree), all on body 1 (the
//!   flange). Force = impulse / substep length; the wrench on the peg is its negative.
//! - Environment wrench: the mount's motor impulses, the full wrench (normal and friction) the
//!   mount applies to the block. The block is light and slow, so that equals, to its inertia,
//!   the wrench the peg exerts on it, i.e. minus the wrench on the peg; it is reported on the
//!   peg at the peg's tip.
//! - Insertion depth: the peg's tip below the hole's mouth along the bore's axis.

use crate::convert::{to_isometry, to_pose, to_vector};
use crate::error::SimError;
use crate::hole;
use crate::params::{PegParams, SceneParams, ServoParams};
use crate::sensors::ForceNoise;
use controller::Wrench;
use controller::chain::ClosedChain;
use controller::double_loop::Measured;
use controller::layout::ELBOW_UP_SEED;
use controller::ur::{Joints, Ur5e};
use nalgebra::{Isometry3, Matrix3, Point3, UnitQuaternion, Vector3};
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::{
    ActiveHooks, ColliderBuilder, ContactModificationContext, FixedJointBuilder,
    GenericJointBuilder, Group, ImpulseJointHandle, InteractionGroups, InteractionTestMode,
    JointAxesMask, JointAxis, MassProperties, MotorModel, MultibodyJointHandle, PhysicsHooks,
    PhysicsWorld, RigidBodyBuilder, RigidBodyHandle, SharedShape, SpringCoefficients,
};
use std::f64::consts::FRAC_PI_2;

/// Contact softness that holds a 2 mm clearance: 1000 Hz, damping ratio 1.
const CONTACT_SOFTNESS: (f32, f32) = (1000.0, 1.0);

/// Radius of the rod whose inertia each arm link gets, m.
const LINK_RADIUS: f64 = 0.045;

/// One arm's handles.
#[derive(Debug, Clone, Copy)]
struct Arm {
    /// The six revolute joints, shoulder pan first.
    joints: [MultibodyJointHandle; 6],
    /// Link 6, whose body frame is the flange (DH frame 6).
    flange: RigidBodyHandle,
}

/// The simulated scene: the physics world, its handles and the sensor noise.
pub struct Scene {
    world: PhysicsWorld,
    params: SceneParams,
    chain: ClosedChain,
    arms: [Arm; 2],
    peg: RigidBodyHandle,
    grasps: [ImpulseJointHandle; 2],
    hole: RigidBodyHandle,
    depth_bound: DepthBound,
    mount: ImpulseJointHandle,
    hole_nominal: Isometry3<f64>,
    targets: [Joints; 2],
    noise: ForceNoise,
    steps: u64,
    /// The wrist wrenches averaged over the last step's substeps.
    wrist: [Wrench; 2],
    /// The environment wrench averaged over the last step's substeps.
    env: Wrench,
}

impl Scene {
    /// A scene at rest: the peg at `object` (world pose of its centroid frame), held by both
    /// arms on the layout's elbow-up branch with their servos targeting the initial joints, and
    /// the hole's mouth at `hole` (its z axis the bore's axis, pointing out). `seed` seeds the
    /// force-sensor noise.
    pub fn new(
        params: &SceneParams,
        object: &Isometry3<f64>,
        hole: &Isometry3<f64>,
        seed: u64,
    ) -> Result<Self, SimError> {
        let chain = params.layout.chain();
        let q0 = initial_joints(&chain, object)?;

        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, params.gravity as f32);
        let ip = &mut world.integration_parameters;
        ip.dt = (params.dt / params.substeps as f64) as f32;
        ip.num_solver_iterations = 1;
        ip.num_internal_pgs_iterations = params.pgs_iterations;
        ip.contact_recycling = false;
        ip.normalized_prediction_distance = params.contact_prediction as f32;
        let softness = SpringCoefficients::new(CONTACT_SOFTNESS.0, CONTACT_SOFTNESS.1);
        ip.contact_softness = softness;
        ip.static_contact_softness = softness;

        let arms = [
            build_arm(&mut world, &chain.arms[0], &params.servo, &q0[0]),
            build_arm(&mut world, &chain.arms[1], &params.servo, &q0[1]),
        ];
        let peg = build_peg(&mut world, params, object);
        let grasps = [
            close_grasp(&mut world, &chain.arms[0], arms[0].flange, peg),
            close_grasp(&mut world, &chain.arms[1], arms[1].flange, peg),
        ];
        let pieces = hole::shapes(params.peg.radius, &params.hole);
        let bound = PenetrationBound::new(&params.peg, &pieces);
        let (hole_body, mount) = build_hole(&mut world, params, hole, pieces);

        Ok(Self {
            world,
            params: *params,
            chain,
            arms,
            peg,
            grasps,
            hole: hole_body,
            depth_bound: DepthBound {
                peg,
                hole: hole_body,
                bound,
            },
            mount,
            hole_nominal: *hole,
            targets: q0,
            noise: ForceNoise::new(&params.sensors, seed),
            steps: 0,
            wrist: [Wrench::zero(); 2],
            env: Wrench::zero(),
        })
    }

    /// The parameters the scene was built with.
    pub fn params(&self) -> &SceneParams {
        &self.params
    }

    /// The closed chain the arms form (their kinematics and grasp transforms).
    pub fn chain(&self) -> &ClosedChain {
        &self.chain
    }

    /// Simulated time since the scene was built, s.
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.params.dt
    }

    /// Sets both arms' servo targets, rad. A non-finite target is an error and changes nothing.
    pub fn set_joint_targets(&mut self, q: &[Joints; 2]) -> Result<(), SimError> {
        for (arm, qa) in q.iter().enumerate() {
            if let Some(joint) = qa.iter().position(|x| !x.is_finite()) {
                return Err(SimError::NonFiniteTarget { arm, joint });
            }
        }
        let ServoParams { stiffness, damping } = self.params.servo;
        for (arm, qa) in self.arms.iter().zip(q) {
            for (handle, &target) in arm.joints.iter().zip(qa.iter()) {
                let (mb, id) = self
                    .world
                    .multibody_joints
                    .get_mut(*handle)
                    .expect("arm joints live as long as the scene");
                mb.link_mut(id)
                    .expect("the handle's link")
                    .joint
                    .data
                    .set_motor_position(
                        JointAxis::AngX,
                        target as f32,
                        stiffness as f32,
                        damping as f32,
                    );
            }
        }
        self.targets = *q;
        Ok(())
    }

    /// The servo targets in force, rad.
    pub fn joint_targets(&self) -> [Joints; 2] {
        self.targets
    }

    /// One physics step of `dt`: [`SceneParams::substeps`] rapier steps, the force sensors
    /// averaging their readings over them. Fails if the physics diverged (rapier quarantined a
    /// body).
    pub fn step(&mut self) -> Result<(), SimError> {
        let n = self.params.substeps;
        let (mut wrist, mut env) = ([Wrench::zero(); 2], Wrench::zero());
        for _ in 0..n {
            self.world.step_with_events(&self.depth_bound, &());
            if !self.world.quarantine().is_empty() {
                return Err(SimError::Diverged { what: "a body" });
            }
            wrist = [0, 1].map(|arm| wrist[arm] + self.read_wrist(arm));
            env = env + self.read_env();
        }
        let mean = 1.0 / n as f64;
        self.wrist = wrist.map(|w| Wrench::new(w.force * mean, w.torque * mean));
        self.env = Wrench::new(env.force * mean, env.torque * mean);
        self.steps += 1;
        Ok(())
    }

    /// Both arms' joint angles, rad.
    pub fn joints(&self) -> [Joints; 2] {
        [0, 1].map(|arm| self.joint_state(arm).0)
    }

    /// Both arms' joint velocities, rad/s.
    pub fn joint_velocities(&self) -> [Joints; 2] {
        [0, 1].map(|arm| self.joint_state(arm).1)
    }

    fn joint_state(&self, arm: usize) -> (Joints, Joints) {
        let mut q = Joints::zeros();
        let mut qd = Joints::zeros();
        for (j, handle) in self.arms[arm].joints.iter().enumerate() {
            let (mb, id) = self
                .world
                .multibody_joints
                .get(*handle)
                .expect("arm joints live as long as the scene");
            let link = mb.link(id).expect("the handle's link");
            q[j] = f64::from(link.joint.coords()[3]);
            qd[j] = f64::from(mb.joint_velocity(link)[0]);
        }
        (q, qd)
    }

    /// The wrench each end-effector applies to the peg, world frame, torque about its tool
    /// centre point: exact, from the grasp joints' impulses, averaged over the last step (zero
    /// before the first).
    pub fn wrist_wrenches(&self) -> [Wrench; 2] {
        self.wrist
    }

    /// One grasp joint's wrench on the peg over the last rapier step.
    fn read_wrist(&self, arm: usize) -> Wrench {
        let joint = self
            .world
            .impulse_joints
            .get(self.grasps[arm])
            .expect("grasp joints live as long as the scene");
        let frame1 = *self.world.bodies[self.arms[arm].flange].position() * joint.data.local_frame1;
        let frame2 = *self.world.bodies[self.peg].position() * joint.data.local_frame2;
        let q1 = to_isometry(&frame1).rotation;
        let q2 = to_isometry(&frame2).rotation;
        let scale = self.impulse_to_force();
        let imp = joint.impulses.map(f64::from);
        let on_flange_force = q1 * Vector3::new(imp[0], imp[1], imp[2]) * scale;
        let on_flange_torque =
            angular_lock_basis(&q1, &q2) * Vector3::new(imp[3], imp[4], imp[5]) * scale;
        Wrench::new(-on_flange_force, -on_flange_torque)
    }

    /// The wrench the environment (the hole) applies to the peg, world frame, torque about the
    /// peg's tip: exact, from the mount's motor impulses, averaged over the last step (zero
    /// before the first).
    pub fn env_wrench(&self) -> Wrench {
        self.env
    }

    /// The mount's wrench on the peg over the last rapier step.
    fn read_env(&self) -> Wrench {
        let joint = self
            .world
            .impulse_joints
            .get(self.mount)
            .expect("the mount lives as long as the scene");
        let frame1 = to_isometry(&joint.data.local_frame1); // The ground body sits at the world origin.
        let frame2 = self.hole_pose() * to_isometry(&joint.data.local_frame2);
        let scale = self.impulse_to_force();
        let m = &joint.data.motors;
        let lin = Vector3::new(m[0].impulse, m[1].impulse, m[2].impulse).map(f64::from);
        let ang = Vector3::new(m[3].impulse, m[4].impulse, m[5].impulse).map(f64::from);
        // The impulses act on the ground (body 1), linear ones at frame 2's origin (the mouth);
        // the block gets the opposite, which (quasi-statically) balances what the peg exerts on
        // it, and the peg gets the opposite of that: the opposite of the ground's share.
        let force = -(frame1.rotation * lin * scale);
        let torque_at_mouth = -(frame1.rotation * ang * scale);
        let mouth = frame2.translation.vector;
        let tip = self.tip_position();
        Wrench::new(force, torque_at_mouth + (mouth - tip).cross(&force))
    }

    /// A constraint's impulse over the last rapier step to its force: substeps / dt.
    fn impulse_to_force(&self) -> f64 {
        self.params.substeps as f64 / self.params.dt
    }

    /// What the arms' sensors report at this instant: joints, and the wrist and environment
    /// wrenches with the configured noise and bias.
    pub fn measure(&mut self) -> Measured {
        let q = self.joints();
        let wrist = self.wrist_wrenches();
        let env = self.env_wrench();
        Measured {
            q,
            wrist: [self.noise.apply(&wrist[0]), self.noise.apply(&wrist[1])],
            env: self.noise.apply(&env),
        }
    }

    /// The peg's pose (its centroid frame), world.
    pub fn peg_pose(&self) -> Isometry3<f64> {
        to_isometry(self.world.bodies[self.peg].position())
    }

    /// The centre of the peg's tip, world.
    pub fn tip_position(&self) -> Vector3<f64> {
        (self.peg_pose() * Point3::from(self.params.peg.tip())).coords
    }

    /// The hole's pose now (its mouth frame), world.
    pub fn hole_pose(&self) -> Isometry3<f64> {
        to_isometry(self.world.bodies[self.hole].position())
    }

    /// The hole's pose at rest on its mount.
    pub fn hole_nominal(&self) -> &Isometry3<f64> {
        &self.hole_nominal
    }

    /// How far the peg's tip is below the hole's mouth along the bore's axis, m; 0 above it,
    /// and 0 when the tip's centre is farther from the axis than the bore's radius (beside the
    /// bore, not in it).
    pub fn depth(&self) -> f64 {
        controller::insertion::depth_in_bore(
            &self.hole_pose(),
            &self.tip_position(),
            self.params.hole.bore_radius(self.params.peg.radius),
        )
    }

    /// How far the lowest point of the peg's lower face is below the bore's bottom, m
    /// (negative when above it): the contact penetration when the peg rests on the bottom.
    pub fn bottom_penetration(&self) -> f64 {
        let hole = self.hole_pose();
        let axis = hole.rotation * Vector3::z();
        let bottom = hole.translation.vector - axis * self.params.hole.depth;
        let peg_axis = self.peg_pose().rotation * Vector3::z();
        // The face's lowest point sits r·sin(tilt) below its centre.
        let tilt_sin = peg_axis.cross(&axis).norm();
        (bottom - self.tip_position()).dot(&axis) + self.params.peg.radius * tilt_sin
    }

    /// Both tool centre points as the physics has them (flange body pose × tool), world.
    pub fn tcp_poses(&self) -> [Isometry3<f64>; 2] {
        [0, 1].map(|arm| {
            to_isometry(self.world.bodies[self.arms[arm].flange].position())
                * self.chain.arms[arm].tool
        })
    }

    /// How far each grasp joint has stretched: the distance between its two frames' origins, m.
    pub fn grasp_stretch(&self) -> [f64; 2] {
        [0, 1].map(|arm| {
            let joint = self
                .world
                .impulse_joints
                .get(self.grasps[arm])
                .expect("grasp joints live as long as the scene");
            let a = *self.world.bodies[self.arms[arm].flange].position() * joint.data.local_frame1;
            let b = *self.world.bodies[self.peg].position() * joint.data.local_frame2;
            f64::from((a.translation - b.translation).length())
        })
    }

    /// Every body's pose and velocity as raw f32 values, in insertion order: two scenes with
    /// equal snapshots are in bitwise the same state.
    pub fn snapshot(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.world.bodies.len() * 13);
        for (_, body) in self.world.bodies.iter() {
            let p = body.position();
            out.extend_from_slice(&p.translation.to_array());
            out.extend_from_slice(&p.rotation.to_array());
            out.extend_from_slice(&body.linvel().to_array());
            out.extend_from_slice(&body.angvel().to_array());
        }
        out
    }
}

/// Corrects parry's peg-hole contact manifolds by how deep the peg can be in the piece they
/// touch ([`PenetrationBound`]): parry's cylinder-cuboid normals are now and then wrong on a
/// peg resting over the rim or entering the mouth (see the module docs). On a piece the peg is
/// clear of, a manifold with a contact deeper than the slack is dropped (it would kick the
/// block). On a piece the peg is in, a manifold aimed more than 25 degrees off the piece's
/// least separating face normal, or deeper than that move, is re-aimed along it with one
/// contact where the peg is in the piece, no deeper than the move (otherwise the rim lets a
/// peg sink through it).
#[derive(Debug, Clone)]
struct DepthBound {
    peg: RigidBodyHandle,
    hole: RigidBodyHandle,
    bound: PenetrationBound,
}

/// Slack on [`PenetrationBound`] for f32 rounding, m: far above the rounding of poses a metre
/// from the origin (0.1 µm) and far below the artefacts (0.5-2 mm).
const DEPTH_BOUND_SLACK: f32 = 1e-4;

/// A manifold on a piece the peg is in whose normal is more than 25 degrees off the piece's
/// least separating face normal is misaimed (parry's sideways normals on a peg sunk into the
/// rim are 60-90 degrees off).
const MISAIMED_COS: f32 = 0.9;

impl PhysicsHooks for DepthBound {
    fn modify_solver_contacts(&self, context: &mut ContactModificationContext) {
        let hole_first = context.rigid_body1 == Some(self.hole);
        let (hole, peg) = if hole_first {
            (context.rigid_body1, context.rigid_body2)
        } else {
            (context.rigid_body2, context.rigid_body1)
        };
        if hole != Some(self.hole) || peg != Some(self.peg) {
            return;
        }
        let block = *context.bodies[self.hole].position();
        let peg = block.inverse() * *context.bodies[self.peg].position();
        let Some(manifold) = context.rigid_mut() else {
            return;
        };
        let piece = if hole_first {
            manifold.manifold.subshape1
        } else {
            manifold.manifold.subshape2
        };
        let Some(exit) = self.bound.least_exit(&peg, piece as usize) else {
            return;
        };
        let floor = -(exit.depth + DEPTH_BOUND_SLACK);
        let deep = manifold.solver_contacts.iter().any(|c| c.dist < floor);
        if exit.depth <= 0.0 {
            // Apart, yet in: the manifold's normal is wrong, so are all its distances.
            if deep {
                manifold.solver_contacts.clear();
            }
            return;
        }
        // The normal points from collider 1 to collider 2, in the world frame.
        let out = block.rotation * exit.normal;
        let normal = if hole_first { out } else { -out };
        let misaimed = manifold.normal.dot(normal) < MISAIMED_COS;
        if !(deep || misaimed) || manifold.solver_contacts.is_empty() {
            return;
        }
        *manifold.normal = normal;
        manifold.solver_contacts.truncate(1);
        let on_peg = self.bound.contact_point(&peg, piece as usize, &exit);
        let dist = (exit.normal.dot(on_peg) - exit.face).max(-exit.depth);
        let on_peg = block.transform_point(on_peg);
        let on_hole = on_peg - out * dist;
        let contact = &mut manifold.solver_contacts[0];
        (contact.anchor1, contact.anchor2) = if hole_first {
            (on_hole, on_peg)
        } else {
            (on_peg, on_hole)
        };
        contact.dist = dist;
    }
}

/// The least move that takes the peg out of one piece of the hole ([`PenetrationBound`]).
#[derive(Debug, Clone, Copy)]
struct Exit {
    /// How far the peg must move, m (0 when they are apart): no true penetration is deeper.
    depth: f32,
    /// The piece's face normal to move along, out of the piece, in the block's frame.
    normal: Vector,
    /// The face's plane, `normal · x = face` in the block's frame.
    face: f32,
}

/// How deep the peg can be in each piece of the hole.
///
/// Every piece is a cuboid, the set of points between its three pairs of opposite faces.
/// Moving the peg along a face normal until the peg's extent along it clears that face
/// separates the two, so no true penetration is deeper than the least such move over the six
/// faces (the separating-axis test on the cuboid's axes).
#[derive(Debug, Clone)]
struct PenetrationBound {
    half_length: f32,
    radius: f32,
    /// Each sub-shape of the hole's compound, in its order: pose in the block's frame and
    /// half extents.
    pieces: Vec<(Pose, Vector)>,
}

impl PenetrationBound {
    /// The bound for `peg` in a hole made of `pieces` ([`hole::shapes`], in its order).
    fn new(peg: &PegParams, pieces: &[(Pose, SharedShape)]) -> Self {
        let pieces = pieces
            .iter()
            .map(|(pose, shape)| {
                let cuboid = shape.as_cuboid().expect("the hole is made of cuboids");
                (*pose, cuboid.half_extents)
            })
            .collect();
        Self {
            half_length: (0.5 * peg.length) as f32,
            radius: peg.radius as f32,
            pieces,
        }
    }

    /// The least move out of piece `index` for the peg at `peg` in the hole block's frame;
    /// `None` for an index the hole does not have.
    ///
    /// Along each of the piece's axes only the part of the peg level with the piece across the
    /// other two can be in it, and a move along that axis leaves the part as it is; so the
    /// peg's extent along the axis is taken over that part. Over the whole peg, a 300 mm peg
    /// tilted 0.3 degrees in the bore reaches 0.8 mm farther across than its tip does, which
    /// made "up out of the wall's top face" the least exit of a tip 1.7 mm down the bore and
    /// pressed on the wall, and the re-aimed contact kicked the peg out of the bore (130-475 N).
    fn least_exit(&self, peg: &Pose, index: usize) -> Option<Exit> {
        let (piece, half) = self.pieces.get(index)?;
        let axis = peg.rotation * Vector::Z;
        let w = [Vector::X, Vector::Y, Vector::Z].map(|v| piece.rotation * v);
        let along = w.map(|w| w.dot(axis).clamp(-1.0, 1.0));
        // A cross-section's (a disc's) half extent along each axis, and the peg's centre on it.
        let disc = along.map(|a| self.radius * (1.0 - a * a).sqrt());
        let offset = w.map(|w| w.dot(peg.translation - piece.translation));
        let mut least = Exit {
            depth: f32::INFINITY,
            normal: Vector::Z,
            face: 0.0,
        };
        for k in 0..3 {
            // The stretch [lo, hi] of the peg's axis whose discs reach into the piece's slabs
            // across w[k].
            let (mut lo, mut hi) = (-self.half_length, self.half_length);
            for j in (0..3).filter(|&j| j != k) {
                let reach = half[j] + disc[j];
                if along[j].abs() < 1e-6 {
                    if offset[j].abs() > reach {
                        (lo, hi) = (1.0, -1.0);
                    }
                    continue;
                }
                let (a, b) = (
                    (-reach - offset[j]) / along[j],
                    (reach - offset[j]) / along[j],
                );
                lo = lo.max(a.min(b));
                hi = hi.min(a.max(b));
            }
            if lo > hi {
                // No part of the peg is level with the piece: they are apart.
                least = Exit {
                    depth: 0.0,
                    normal: w[k],
                    face: w[k].dot(piece.translation) + half[k],
                };
                break;
            }
            let (near, far) = (along[k] * lo, along[k] * hi);
            let lowest = offset[k] + near.min(far) - disc[k];
            let highest = offset[k] + near.max(far) + disc[k];
            // Out through the +w face, or through the -w face.
            for (normal, depth) in [(w[k], half[k] - lowest), (-w[k], half[k] + highest)] {
                if depth < least.depth {
                    least = Exit {
                        depth,
                        normal,
                        face: normal.dot(piece.translation) + half[k],
                    };
                }
            }
        }
        least.depth = least.depth.max(0.0);
        Some(least)
    }

    /// Where the peg at `peg` touches piece `index` when it must leave by `exit`, in the
    /// block's frame: the point of the peg's end facing the piece nearest the piece's centre.
    /// On the rim that is a point of the peg's bottom disc over the wall piece; beside a wall
    /// in the bore, the bottom rim's point facing the wall.
    fn contact_point(&self, peg: &Pose, index: usize, exit: &Exit) -> Vector {
        let centre = self.pieces[index].0.translation;
        let axis = peg.rotation * Vector::Z;
        let into = -exit.normal.dot(axis);
        let toward = if into.abs() > 1e-3 {
            into
        } else {
            axis.dot(centre - peg.translation)
        };
        let end = peg.translation + axis * (self.half_length * toward.signum());
        let across = (centre - end) - axis * axis.dot(centre - end);
        end + across.clamp_length_max(self.radius)
    }
}

/// The columns of rapier's angular lock rows for joint frames with world rotations `q1`, `q2`:
/// the transposed differential of `q1⁻¹ q2` (`diff_conj1_2_tr`), sign-aligned as rapier does.
fn angular_lock_basis(q1: &UnitQuaternion<f64>, q2: &UnitQuaternion<f64>) -> Matrix3<f64> {
    let (v1, v2) = (q1.imag(), q2.imag());
    let (w1, w2) = (q1.w, q2.w);
    let skew = controller::se3::skew;
    let diff = (v1 * v2.transpose() + Matrix3::from_diagonal_element(w1 * w2)
        - skew(&(v1 * w2 + v2 * w1))
        + skew(&v1) * skew(&v2))
        * 0.5;
    diff.transpose() * q1.coords.dot(&q2.coords).signum()
}

/// Both arms' joints holding the object at `object`, on the elbow-up branch.
fn initial_joints(chain: &ClosedChain, object: &Isometry3<f64>) -> Result<[Joints; 2], SimError> {
    let ee = chain.ee_poses(object);
    let seed = Joints::from_row_slice(&ELBOW_UP_SEED);
    let mut q = [Joints::zeros(); 2];
    for arm in 0..2 {
        q[arm] = chain.arms[arm]
            .inverse_nearest(&ee[arm], &seed)
            .map_err(|source| SimError::Unreachable { arm, source })?;
    }
    Ok(q)
}

/// Builds one arm at joints `q0`, its servos targeting `q0`.
fn build_arm(world: &mut PhysicsWorld, arm: &Ur5e, servo: &ServoParams, q0: &Joints) -> Arm {
    let frames = arm.frames(q0);
    let zero = arm.frames(&Joints::zeros());
    // A revolute joint turns about its frame's x axis: turn x onto the DH z axis.
    let x_to_z = Isometry3::from_parts(
        Default::default(),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -FRAC_PI_2),
    );
    let base = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(&arm.base)));
    let mut parent = base;
    let mut joints = Vec::with_capacity(6);
    for j in 0..6 {
        // Link j+1 relative to link j at zero angle; the parent's origin lies on the joint axis,
        // so it is a point of this link too.
        let rel = zero[j].inverse() * zero[j + 1];
        let parent_origin = rel.inverse().translation.vector;
        let length = parent_origin.norm();
        let mass = controller::ur::UR5E_LINK_MASSES[j];
        let inertia = mass * (length * length / 12.0 + LINK_RADIUS * LINK_RADIUS / 2.0);
        let link = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(to_pose(&frames[j + 1]))
                .gravity_scale(0.0)
                .can_sleep(false)
                .additional_mass_properties(MassProperties::new(
                    to_vector(&(parent_origin * 0.5)),
                    mass as f32,
                    Vector::splat(inertia as f32),
                )),
        );
        let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
            .local_frame1(to_pose(&x_to_z))
            .local_frame2(to_pose(&(rel.inverse() * x_to_z)))
            .motor_model(JointAxis::AngX, MotorModel::ForceBased)
            .motor_position(
                JointAxis::AngX,
                q0[j] as f32,
                servo.stiffness as f32,
                servo.damping as f32,
            )
            .contacts_enabled(false)
            .build();
        let handle = world
            .multibody_joints
            .insert(parent, link, joint, true)
            .expect("a new link on a chain is a valid multibody joint");
        joints.push(handle);
        parent = link;
    }
    let joints: [MultibodyJointHandle; 6] = joints.try_into().expect("six joints");
    place_arm(world, &joints, q0);
    Arm {
        joints,
        flange: parent,
    }
}

/// Sets an arm's joint coordinates to `q` (multibody coordinates start at zero and override
/// the bodies' build poses) and moves its links there.
fn place_arm(world: &mut PhysicsWorld, joints: &[MultibodyJointHandle; 6], q: &Joints) {
    let ids = joints.map(|h| world.multibody_joints.get(h).expect("inserted").1);
    let (mb, _) = world.multibody_joints.get_mut(joints[0]).expect("inserted");
    // The first forward kinematics refreshes the root's type; displacing before it panics.
    mb.forward_kinematics(&world.bodies, true);
    let mut disp = vec![0.0f32; mb.ndofs()];
    for (j, id) in ids.iter().enumerate() {
        disp[mb.link(*id).expect("inserted").assembly_id()] = q[j] as f32;
    }
    mb.apply_displacements(&disp);
    mb.forward_kinematics(&world.bodies, true);
    mb.update_rigid_bodies(&mut world.bodies, true);
}

/// Interaction groups: the peg touches the hole and nothing else.
fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

/// The peg: a dynamic cylinder along the object frame's z (rapier's cylinders run along y).
fn build_peg(
    world: &mut PhysicsWorld,
    params: &SceneParams,
    object: &Isometry3<f64>,
) -> RigidBodyHandle {
    let peg = &params.peg;
    let collider = ColliderBuilder::cylinder((0.5 * peg.length) as f32, peg.radius as f32)
        .position(Pose::from_rotation(Rotation::from_rotation_x(
            std::f32::consts::FRAC_PI_2,
        )))
        .mass(peg.mass as f32)
        .friction(params.friction as f32)
        .collision_groups(groups(Group::GROUP_1, Group::GROUP_2));
    let (handle, _) = world.insert(
        RigidBodyBuilder::dynamic()
            .pose(to_pose(object))
            .can_sleep(false),
        collider,
    );
    handle
}

/// Fixes the peg to a flange at the arm's tool centre point, from the poses as they are.
fn close_grasp(
    world: &mut PhysicsWorld,
    arm: &Ur5e,
    flange: RigidBodyHandle,
    peg: RigidBodyHandle,
) -> ImpulseJointHandle {
    let tcp = to_isometry(world.bodies[flange].position()) * arm.tool;
    let in_peg = to_isometry(world.bodies[peg].position()).inverse() * tcp;
    let joint = FixedJointBuilder::new()
        .local_frame1(to_pose(&arm.tool))
        .local_frame2(to_pose(&in_peg))
        .contacts_enabled(false);
    world.insert_impulse_joint(flange, peg, joint)
}

/// The hole's block at `mouth`, a compound of `pieces`, on its spring-damper mount to a fixed
/// ground body.
fn build_hole(
    world: &mut PhysicsWorld,
    params: &SceneParams,
    mouth: &Isometry3<f64>,
    pieces: Vec<(Pose, SharedShape)>,
) -> (RigidBodyHandle, ImpulseJointHandle) {
    let h = &params.hole;
    let size = h.bore_radius(params.peg.radius) + h.wall;
    let inertia = h.mass * (size * size / 2.0 + h.depth * h.depth / 12.0);
    let (block, _) = world.insert(
        RigidBodyBuilder::dynamic()
            .pose(to_pose(mouth))
            .gravity_scale(0.0)
            .can_sleep(false)
            .additional_mass_properties(MassProperties::new(
                Vector::new(0.0, 0.0, (-0.5 * h.depth) as f32),
                h.mass as f32,
                Vector::splat(inertia as f32),
            )),
        ColliderBuilder::compound(pieces)
            .density(0.0)
            .active_hooks(ActiveHooks::MODIFY_SOLVER_CONTACTS)
            .friction(params.friction as f32)
            .collision_groups(groups(Group::GROUP_2, Group::GROUP_1)),
    );
    let ground = world.insert_body(RigidBodyBuilder::fixed());
    let m = &params.mount;
    let mut mount = GenericJointBuilder::new(JointAxesMask::empty())
        .local_frame1(to_pose(mouth))
        .contacts_enabled(false);
    for (axis, k, b) in [
        (JointAxis::LinX, m.stiffness, m.damping),
        (JointAxis::LinY, m.stiffness, m.damping),
        (JointAxis::LinZ, m.stiffness, m.damping),
        (JointAxis::AngX, m.angular_stiffness, m.angular_damping),
        (JointAxis::AngY, m.angular_stiffness, m.angular_damping),
        (JointAxis::AngZ, m.angular_stiffness, m.angular_damping),
    ] {
        mount = mount
            .motor_model(axis, MotorModel::ForceBased)
            .motor_position(axis, 0.0, k as f32, b as f32);
    }
    let mount = world.insert_impulse_joint(ground, block, mount.build());
    (block, mount)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::HoleParams;

    /// A 20 mm peg, 100 mm long, over the shipped 2 mm-clearance hole 20 mm deep.
    fn bound() -> (PenetrationBound, HoleParams, f64) {
        let peg = PegParams {
            mass: 0.2,
            radius: 0.01,
            length: 0.1,
        };
        let hole = HoleParams::new(0.002, 0.02);
        let pieces = hole::shapes(peg.radius, &hole);
        (PenetrationBound::new(&peg, &pieces), hole, peg.radius)
    }

    /// The peg upright with its tip's centre at (x, 0, z) in the hole frame.
    fn upright(x: f32, z: f32) -> Pose {
        Pose::from_translation(Vector::new(x, 0.0, z + 0.05))
    }

    /// How deep the peg at `peg` can be in piece `index`, m.
    fn depth(b: &PenetrationBound, peg: &Pose, index: usize) -> Option<f32> {
        b.least_exit(peg, index).map(|exit| exit.depth)
    }

    /// Deepest over every piece, m.
    fn deepest(b: &PenetrationBound, peg: &Pose) -> f32 {
        (0..b.pieces.len())
            .map(|i| depth(b, peg, i).expect("a piece"))
            .fold(0.0, f32::max)
    }

    #[test]
    fn a_peg_above_the_mouth_or_centred_in_the_bore_can_touch_nothing() {
        let (b, hole, _) = bound();
        assert_eq!(deepest(&b, &upright(0.003, 0.001)), 0.0);
        assert_eq!(deepest(&b, &upright(0.0, -0.01)), 0.0);
        assert_eq!(depth(&b, &upright(0.0, 0.0), hole.segments + 5), None);
    }

    #[test]
    fn a_peg_on_the_rim_over_the_bore_is_bounded_by_its_sink_not_its_overhang() {
        // 3 mm off: the peg's tip overhangs wall 0's inner face by 2 mm, sunk 10 µm into it.
        let (b, _, _) = bound();
        let d = depth(&b, &upright(0.003, -1e-5), 0).expect("wall 0");
        assert!((d - 1e-5).abs() < 1e-6, "{d}");
        // Tilted 5 degrees toward wall 0, its tip's centre on the mouth plane and its low edge
        // 2 mm over the bore's edge: as deep as that edge is below the plane, r sin(5°).
        let (b, hole, r) = bound();
        let (tilt, r32) = (5f32.to_radians(), r as f32);
        let rotation = Rotation::from_rotation_y(tilt);
        let tip = Vector::new(
            hole.bore_radius(r) as f32 + 0.002 - r32 * tilt.cos(),
            0.0,
            0.0,
        );
        let peg = Pose::from_parts(tip + rotation * Vector::new(0.0, 0.0, 0.05), rotation);
        let d = depth(&b, &peg, 0).expect("wall 0");
        let low = r32 * tilt.sin();
        assert!((d - low).abs() < 1e-6, "{d} against {low}");
    }

    #[test]
    fn a_peg_in_the_bore_is_bounded_by_its_reach_past_a_wall() {
        // 5 mm down the bore, pressed 0.2 mm into wall 0 (at +x) and clear of wall 18 (-x).
        let (b, hole, r) = bound();
        let bore = hole.bore_radius(r) as f32;
        let x = bore - r as f32 + 2e-4;
        let peg = upright(x, -0.005);
        let d = depth(&b, &peg, 0).expect("wall 0");
        assert!((d - 2e-4).abs() < 1e-6, "{d}");
        assert_eq!(depth(&b, &peg, hole.segments / 2).expect("wall 18"), 0.0);
        // The bottom plate bounds a peg pressed into it by how far it is in.
        let d = depth(
            &b,
            &upright(0.0, -hole.depth as f32 - 3e-4),
            hole.segments + 4,
        )
        .expect("the bottom");
        assert!((d - 3e-4).abs() < 1e-6, "{d}");
    }

    #[test]
    fn the_least_exit_is_up_off_the_face_or_back_off_the_wall() {
        let (b, hole, r) = bound();
        // On the rim, 3 mm off and sunk 10 µm: up, out of the face at the mouth plane; a point
        // of the peg's tip 10 µm under that plane is 10 µm past the face.
        let exit = b.least_exit(&upright(0.003, -1e-5), 0).expect("wall 0");
        assert!(
            (exit.normal - Vector::Z).length() < 1e-6,
            "{:?}",
            exit.normal
        );
        assert!(exit.face.abs() < 1e-6, "{}", exit.face);
        let tip = Vector::new(0.0125, 0.0, -1e-5);
        assert!((exit.normal.dot(tip) - exit.face + 1e-5).abs() < 1e-6);
        // In the bore pressed 0.2 mm into wall 0 at +x: back toward the axis, out of the wall's
        // inner face at the bore's radius.
        let bore = hole.bore_radius(r) as f32;
        let exit = b
            .least_exit(&upright(bore - r as f32 + 2e-4, -0.005), 0)
            .expect("wall 0");
        assert!(
            (exit.normal + Vector::X).length() < 1e-5,
            "{:?}",
            exit.normal
        );
        assert!(
            (exit.face + bore).abs() < 1e-5,
            "{} against {}",
            exit.face,
            -bore
        );
    }

    #[test]
    fn a_long_tilted_peg_pressed_on_the_wall_in_the_bore_exits_back_off_the_wall() {
        // The shipped 300 mm peg, its tip 1.7 mm down the bore, tilted 0.33 degrees with its
        // top toward wall 0 and its tip's edge pressed 20 µm into the wall: back off the wall
        // by some 30 µm, not up and out of the wall's top face by 1.7 mm (over the whole peg,
        // the top's lean reaches 0.86 mm farther across than the tip).
        let (_, hole, r) = bound();
        let peg = PegParams {
            mass: 0.2,
            radius: r,
            length: 0.3,
        };
        let b = PenetrationBound::new(&peg, &hole::shapes(peg.radius, &hole));
        let (tilt, r32) = (0.33f32.to_radians(), r as f32);
        let rotation = Rotation::from_rotation_y(tilt);
        // The tip's disc leans back from the wall by r (1 - cos): its low edge at x + r cos.
        let bore = hole.bore_radius(r) as f32;
        let tip = Vector::new(bore + 2e-5 - r32 * tilt.cos(), 0.0, -0.0017);
        let pose = Pose::from_parts(tip + rotation * Vector::new(0.0, 0.0, 0.15), rotation);
        let exit = b.least_exit(&pose, 0).expect("wall 0");
        assert!(
            (exit.normal + Vector::X).length() < 1e-5,
            "{:?}, {} deep",
            exit.normal,
            exit.depth
        );
        // The peg is deepest in the wall where its side, leaning in, passes the wall's top
        // face: the tip's 20 µm plus the lean over the 1.7 mm up to the mouth plane (10 µm).
        let deepest_in = 2e-5 + 0.0017 * tilt.tan();
        assert!(
            (exit.depth - deepest_in).abs() < 1e-6,
            "{} against {deepest_in}",
            exit.depth
        );
        // Its tip 10 mm above the mouth, no part of it is level with any piece: in none.
        let away = Pose::from_parts(Vector::new(0.0, 0.0, 0.16), rotation);
        assert_eq!(deepest(&b, &away), 0.0);
    }

    #[test]
    fn a_re_aimed_contact_sits_where_the_peg_is_in_the_piece() {
        let (b, hole, r) = bound();
        let r32 = r as f32;
        // On the rim 3 mm off toward wall 0 and sunk 10 µm: a point of the bottom disc over
        // the wall, 10 µm under the mouth plane.
        let peg = upright(0.003, -1e-5);
        let exit = b.least_exit(&peg, 0).expect("wall 0");
        let point = b.contact_point(&peg, 0, &exit);
        let bore = hole.bore_radius(r) as f32;
        assert!(point.x > bore && point.x <= 0.003 + r32 + 1e-6, "{point:?}");
        assert!(point.y.abs() < 1e-6, "{point:?}");
        assert!(
            (exit.normal.dot(point) - exit.face + 1e-5).abs() < 1e-6,
            "{point:?}"
        );
        // In the bore 0.2 mm into wall 0: the bottom rim's point facing the wall, 0.2 mm past
        // its inner face.
        let peg = upright(bore - r32 + 2e-4, -0.005);
        let exit = b.least_exit(&peg, 0).expect("wall 0");
        let point = b.contact_point(&peg, 0, &exit);
        assert!(
            (point - Vector::new(bore + 2e-4, 0.0, -0.005)).length() < 1e-6,
            "{point:?}"
        );
        assert!((exit.normal.dot(point) - exit.face + 2e-4).abs() < 1e-6);
    }
}
