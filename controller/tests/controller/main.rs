//! The controller's test binary: property tests and analytic checks of the pure math.

mod alloc;
mod common;
mod double_loop;
mod grasp;
mod impedance;

mod kinematics;
