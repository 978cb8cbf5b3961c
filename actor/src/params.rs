//! The scene's parameters as plain numbers: read once from the validated config
//! ([`SceneParams::from_config`]) or set by hand in tests.
//!
//! What the config does not hold (the arms' servo gains, the hole's wall, segment count and
//! mass, the mount's rotational stiffness) has documented defaults here.

use controller::grasp::ObjectModel;
use controller::layout::DualArmLayout;
use lac_wire::config::Config;
use nalgebra::Vector3;

/// The joint servos standing in for a UR5e's own position control: a spring-damper on each joint
/// towards its target, solved implicitly by rapier (`MotorModel::ForceBased`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoParams {
    /// Joint stiffness, N·m/rad.
    pub stiffness: f64,
    /// Joint damping, N·m·s/rad.
    pub damping: f64,
}

impl Default for ServoParams {
    /// 1e4 N·m/rad and 200 N·m·s/rad: about 16 Hz, critically damped on the shoulder's inertia,
    /// like a UR servo tracking `servoj` targets.
    fn default() -> Self {
        Self {
            stiffness: 1.0e4,
            damping: 200.0,
        }
    }
}

/// The peg: a solid cylinder whose axis is the object frame's z, its centroid the frame origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PegParams {
    /// Mass, kg.
    pub mass: f64,
    /// Radius, m.
    pub radius: f64,
    /// Length, m.
    pub length: f64,
}

impl PegParams {
    /// The peg's tip (the centre of its lower face) in the object frame.
    pub fn tip(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, -0.5 * self.length)
    }

    /// The peg's mass properties for the controller, under gravity `g` along world z.
    pub fn object_model(&self, g: f64) -> ObjectModel {
        ObjectModel::cylinder(
            self.mass,
            self.radius,
            self.length,
            Vector3::new(0.0, 0.0, g),
        )
    }
}

/// The hole: a blind bore in a block, built as a ring of cuboid wall segments around a regular
/// polygon whose inscribed circle is the bore, over a closed bottom.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoleParams {
    /// Diametral clearance between peg and bore, m.
    pub clearance: f64,
    /// Depth of the bore from its mouth to its bottom, m.
    pub depth: f64,
    /// Thickness of the wall segments, m.
    pub wall: f64,
    /// Thickness of the bottom plate, m.
    pub bottom: f64,
    /// Half-width of the square face around the mouth, m: the workpiece's top surface, a
    /// 10 mm plate level with the mouth, out from the wall to this distance from the axis.
    /// Without it a policy learned to lower the peg beside the block, where nothing stopped it
    /// and the distance to the goal still shrank. (Thickening the wall instead changes the rim
    /// contact: the 36 cuboids grow wider and a 1 mm-off landing on the rim reached 120 N.)
    pub face: f64,
    /// Wall segments around the bore.
    pub segments: usize,
    /// Mass of the block, kg (its weight is carried by the mount and not simulated).
    pub mass: f64,
}

impl HoleParams {
    /// Wall 10 mm, bottom 10 mm, 36 segments (clearance true to 0.08 mm for a 21 mm bore), a
    /// face 100 mm out from the axis, 1 kg, with the given clearance and depth.
    pub fn new(clearance: f64, depth: f64) -> Self {
        Self {
            clearance,
            depth,
            wall: 0.01,
            face: 0.1,
            bottom: 0.01,
            segments: 36,
            mass: 1.0,
        }
    }

    /// The bore's radius for a peg of `peg_radius`: the inscribed radius of the wall polygon.
    pub fn bore_radius(&self, peg_radius: f64) -> f64 {
        peg_radius + 0.5 * self.clearance
    }

    /// How much wider than the bore the polygon is at its corners, m: the largest error of the
    /// clearance the segments model.
    pub fn polygon_error(&self, peg_radius: f64) -> f64 {
        let r = self.bore_radius(peg_radius);
        r / (std::f64::consts::PI / self.segments as f64).cos() - r
    }
}

/// How the hole's block is mounted: a spring-damper on each of its six degrees of freedom
/// towards its nominal pose (the environment's stiffness and damping).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MountParams {
    /// Translational stiffness, N/m.
    pub stiffness: f64,
    /// Translational damping, N·s/m.
    pub damping: f64,
    /// Rotational stiffness, N·m/rad.
    pub angular_stiffness: f64,
    /// Rotational damping, N·m·s/rad.
    pub angular_damping: f64,
}

impl MountParams {
    /// A mount with the given translational stiffness and damping, stiff in rotation
    /// (1e4 N·m/rad, 100 N·m·s/rad).
    pub fn new(stiffness: f64, damping: f64) -> Self {
        Self {
            stiffness,
            damping,
            angular_stiffness: 1.0e4,
            angular_damping: 100.0,
        }
    }
}

/// Imperfections of the force sensors (wrist F/T sensors and the environment force).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorParams {
    /// Standard deviation of the Gaussian noise on each force component, N.
    pub force_noise_std: f64,
    /// Constant bias on the force along world x, y, z, N.
    pub force_bias: Vector3<f64>,
}

/// Everything fixed about one scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneParams {
    /// Physics time step, s.
    pub dt: f64,
    /// Substeps per physics step: rapier steps of `dt / substeps`, each re-detecting contacts,
    /// re-linearising the constraints and rebuilding the arms' mass matrices. The force sensors
    /// average over them.
    pub substeps: usize,
    /// Constraint-solver (PGS) iterations in each substep (rapier's
    /// `num_internal_pgs_iterations`). Keep it at 1: with more, rapier's force-based motors
    /// converge to a softer spring than their stiffness (the hole's mount read 16 % soft at
    /// 1e5 N/m, 2000 N·s/m with 4).
    pub pgs_iterations: usize,
    /// Gravity along world z, m/s².
    pub gravity: f64,
    /// Where the arms stand and how they hold the peg.
    pub layout: DualArmLayout,
    /// The arms' joint servos.
    pub servo: ServoParams,
    /// The peg.
    pub peg: PegParams,
    /// The hole.
    pub hole: HoleParams,
    /// Coulomb friction coefficient between peg and hole.
    pub friction: f64,
    /// Distance within which contacts are predicted before they touch, m (rapier's
    /// `normalized_prediction_distance`; default 5 mm, the peg moving under 0.1 mm a substep).
    /// Measured: rapier's 2 cm let spurious rim contacts kick the peg in 5 of 12 hole-error
    /// episodes, 3 mm in 2 of 12, 5 mm and 1 mm in none of 52; at 1-2 mm the stiff, damped
    /// mount (1e5 N/m, 2000 N·s/m) read 7 % below K·dz under a 50 N press, at 5 mm 0.04 %.
    pub contact_prediction: f64,
    /// The hole's mount.
    pub mount: MountParams,
    /// The force sensors' imperfections.
    pub sensors: SensorParams,
}

impl SceneParams {
    /// The scene the config describes, with the default environment's mount
    /// (`sim.mount_stiffness`, `sim.mount_damping`), `sim.substeps` substeps of one solver
    /// iteration each.
    pub fn from_config(cfg: &Config) -> Self {
        let s = &cfg.sim;
        Self {
            dt: s.dt,
            substeps: s.substeps as usize,
            pgs_iterations: 1,
            gravity: s.gravity,
            layout: lac_wire::setup::layout(cfg),
            servo: ServoParams::default(),
            peg: PegParams {
                mass: s.peg_mass,
                radius: s.peg_radius,
                length: s.peg_length,
            },
            hole: HoleParams::new(s.hole_clearance, s.hole_depth),
            friction: s.friction,
            contact_prediction: 0.005,
            mount: MountParams::new(s.mount_stiffness, s.mount_damping),
            sensors: SensorParams {
                force_noise_std: s.force_noise_std,
                force_bias: Vector3::from(s.force_bias),
            },
        }
    }
}
