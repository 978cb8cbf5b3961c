//! The controller's test binary: property tests and analytic checks of the pure math.

mod common;



mod kinematics;
